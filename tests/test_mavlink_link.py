"""MavlinkLink against the ArduSub-like emulator over a pseudo-terminal pair.

The link opens the pty's slave path exactly as it opens /dev/ttyACM0 (mavutil + pyserial); the
test holds the master and runs :class:`AutopilotSim` on it in this thread, with an injected
clock, so every timing (heartbeats, retries, the pilot-input failsafe) is deterministic.  Waits
are bounded loops on conditions; nothing touches the network.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import select
import signal
import subprocess
import sys
import time
import tty
from collections.abc import Callable
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from dipd.config import LinkConfig, MavlinkLinkConfig
from dipd.control.setpoint import Setpoint
from dipd.links import mavlink
from dipd.links.base import LinkError, LinkStatus
from dipd.links.emulators.autopilot import AutopilotSim, AutopilotSimConfig
from dipd.links.mavlink import (
    CHANNEL_IGNORE,
    TCP_CONNECT_S,
    MavlinkLink,
    override_values,
    pwm_for,
)
from dipd.runtime.stop_path import StopPlan, stop_link

pytestmark = pytest.mark.timeout(30)

GCS = 255  # ArduSub's SYSID_MYGCS default


class Rig:
    """A link on a pty slave, the emulator on its master, one fake clock for both."""

    def __init__(self, sim_cfg: AutopilotSimConfig | None = None, *,
                 override_system_id: int | None = GCS, **mav_kw: object) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        self.t = 0.0
        mav = dataclasses.replace(MavlinkLinkConfig(), port=os.ttyname(self.slave), **mav_kw)
        self.cfg = LinkConfig(type="mavlink", mavlink=mav)
        self.sim = AutopilotSim(sim_cfg or AutopilotSimConfig(), now=self.t)
        self.link = MavlinkLink(self.cfg, override_system_id=override_system_id,
                                clock=lambda: self.t)
        self.link.open()

    def pump(self, wait: float = 0.005) -> bytes:
        """Move the link's bytes into the emulator and its answers back, once."""
        ready, _, _ = select.select([self.master], [], [], wait)
        data = b""
        if ready:
            try:
                data = os.read(self.master, 65536)
            except BlockingIOError:
                data = b""
        out = self.sim.receive(data, self.t) if data else self.sim.tick(self.t)
        if out:
            os.write(self.master, out)
        return data

    def until(self, cond: Callable[[LinkStatus], bool], timeout: float = 3.0) -> LinkStatus:
        deadline = time.monotonic() + timeout
        while True:
            self.pump()
            status = self.link.poll(self.t)
            if cond(status):
                return status
            if time.monotonic() > deadline:
                raise AssertionError(f"condition not met within {timeout} s: {status}")

    def sim_until(self, cond: Callable[[], bool], timeout: float = 3.0) -> None:
        deadline = time.monotonic() + timeout
        while not cond():
            self.pump()
            self.link.poll(self.t)
            if time.monotonic() > deadline:
                raise AssertionError(f"emulator condition not met within {timeout} s")

    def close(self) -> None:
        self.link.close()
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)


@pytest.fixture
def rig():
    made: list[Rig] = []

    def _make(*args: object, **kw: object) -> Rig:
        r = Rig(*args, **kw)  # type: ignore[arg-type]
        made.append(r)
        return r

    yield _make
    for r in made:
        r.close()


def last_override(sim: AutopilotSim) -> dict:
    return sim.events("rc_override")[-1]


# ---------------------------------------------------------------------------- pure mapping


def test_pwm_is_symmetric_and_clamped_both_ways() -> None:
    assert pwm_for(0.0, 1500, 400) == 1500
    assert pwm_for(1.0, 1500, 400) == 1900 and pwm_for(-1.0, 1500, 400) == 1100
    assert pwm_for(5.0, 1500, 400) == 1900 and pwm_for(-5.0, 1500, 400) == 1100
    assert pwm_for(math.nan, 1500, 400) == 1500
    for x in (0.1, 0.33, 0.5, 0.77):
        assert pwm_for(x, 1500, 400) - 1500 == 1500 - pwm_for(-x, 1500, 400)
    assert pwm_for(0.5, 1500, 200) == 1600 and pwm_for(-1.0, 1500, 200) == 1300
    # a range past the ESC limits is cut to 1100–1900, on both sides
    assert pwm_for(1.0, 1500, 500) == 1900 and pwm_for(-1.0, 1500, 500) == 1100
    # an off-centre neutral: never outside neutral ± range, never outside 1100–1900
    assert pwm_for(-1.0, 1450, 400) == 1100 and pwm_for(1.0, 1450, 400) == 1850
    assert pwm_for(1.0, 1500, 400, sign=-1) == 1100


def test_override_fields_map_axes_and_ignore_the_rest() -> None:
    m = MavlinkLinkConfig()
    v = override_values(Setpoint(surge=0.5, yaw=-0.25, heave=0.5), m)
    assert len(v) == 18
    assert v[4] == 1700  # ch5 forward
    assert v[3] == 1400  # ch4 yaw: left turn below neutral
    assert v[2] == 1300  # ch3 throttle: heave > 0 is down, ArduSub's throttle up is up
    assert all(v[i] == CHANNEL_IGNORE == 65535 for i in range(18) if i not in (2, 3, 4))
    assert 0 not in v  # 0 would release channels 1–8 to the RC radio


def test_shared_channel_is_refused() -> None:
    cfg = LinkConfig(type="mavlink", mavlink=dataclasses.replace(
        MavlinkLinkConfig(), surge_channel=3))
    with pytest.raises(LinkError, match="share"):
        MavlinkLink(cfg)


# ---------------------------------------------------------------------------- over the pty


def test_channel_mapping_reaches_the_autopilot(rig) -> None:
    r = rig()
    r.link.send(Setpoint(surge=0.5, yaw=0.25, heave=-1.0))
    r.sim_until(lambda: bool(r.sim.events("rc_override")))
    ev = last_override(r.sim)
    assert ev["accepted"] and ev["sysid"] == GCS and ev["compid"] == 191
    assert ev["target"] == [1, 1]
    assert ev["channels"] == {"3": 1900, "4": 1600, "5": 1700}
    assert r.sim.outputs() == {1: 1500, 2: 1500, 3: 1900, 4: 1600, 5: 1700, 6: 1500}
    assert r.sim.overrides[0] is None and r.sim.overrides[5] is None  # ignored, not released


def test_custom_map_with_mavlink2_extension_channels(rig) -> None:
    r = rig(surge_channel=9, yaw_channel=1, heave_channel=12)
    r.link.send(Setpoint(surge=-1.0, yaw=1.0, heave=0.25))
    r.sim_until(lambda: bool(r.sim.events("rc_override")))
    assert last_override(r.sim)["channels"] == {"1": 1900, "9": 1100, "12": 1400}
    assert r.sim.overrides[8] == 1100 and r.sim.overrides[11] == 1400


def test_neutral_sets_driven_channels_only(rig) -> None:
    r = rig()
    r.link.send(Setpoint(surge=0.9, yaw=-0.9, heave=0.9))
    r.link.neutral()
    r.sim_until(lambda: len(r.sim.events("rc_override")) >= 2)
    assert last_override(r.sim)["channels"] == {"3": 1500, "4": 1500, "5": 1500}
    assert r.sim.overrides[:6] == [None, None, 1500, 1500, 1500, None]
    s = r.link.poll(r.t)
    assert s.sent == 2 and s.detail["pwm"] == {3: 1500, 4: 1500, 5: 1500}


def test_heartbeat_is_a_companion_never_a_gcs(rig) -> None:
    r = rig()
    r.sim_until(lambda: (1, 191) in r.sim.peers)
    hb = r.sim.peers[(1, 191)]
    assert hb["type"] == mavlink2.MAV_TYPE_ONBOARD_CONTROLLER != mavlink2.MAV_TYPE_GCS
    assert hb["autopilot"] == mavlink2.MAV_AUTOPILOT_INVALID
    # the heartbeat uses the companion identity, never the overrides' (GCS) system id
    r.link.send(Setpoint())
    r.sim_until(lambda: bool(r.sim.events("rc_override")))
    assert all(e["sysid"] == 1 and e["compid"] == 191 for e in r.sim.events("heartbeat"))


def test_heartbeat_rate_follows_the_clock(rig) -> None:
    r = rig()
    r.sim_until(lambda: len(r.sim.events("heartbeat")) == 1)  # the one sent at open
    for k in range(1, 10):
        r.t = k * 0.25  # 4 Hz of sends over 2.25 s at heartbeat_hz = 1
        r.link.send(Setpoint())
    r.sim_until(lambda: len(r.sim.events("rc_override")) == 9)
    assert len(r.sim.events("heartbeat")) == 3  # t = 0, 1.0, 2.0


def test_autopilot_heartbeat_gives_health_and_armed_state(rig) -> None:
    r = rig()
    s = r.until(lambda s: s.last_rx_age_s is not None)
    assert s.connected and not s.armed and s.detail["alive"]
    assert s.detail["autopilot"]["type"] == mavlink2.MAV_TYPE_SUBMARINE
    assert s.detail["autopilot"]["autopilot"] == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert s.received >= 1 and s.dropped == 0


def test_arm_and_disarm_with_acks(rig) -> None:
    r = rig()
    r.link.arm()
    s = r.until(lambda s: s.detail["command"]["state"] != "pending")
    assert s.detail["command"] == {"arm": True, "state": "accepted", "tries": 1, "result": 0,
                                   "result_name": "MAV_RESULT_ACCEPTED"}
    assert s.armed and r.sim.armed
    cmd = r.sim.events("command_long")[-1]
    assert cmd["command"] == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM and cmd["params"][0] == 1.0
    assert (cmd["sysid"], cmd["compid"]) == (1, 191)
    r.link.disarm()
    s = r.until(lambda s: s.detail["command"]["state"] == "accepted" and not s.armed)
    assert not r.sim.armed
    r.t = 1.0
    s = r.until(lambda s: s.detail["heartbeat_age_s"] == 0.0)  # the next heartbeat agrees
    assert not s.armed


def test_arm_refused(rig) -> None:
    r = rig(AutopilotSimConfig(allow_arm=False))
    r.link.arm()
    s = r.until(lambda s: s.detail["command"]["state"] != "pending")
    assert s.detail["command"]["state"] == "rejected"
    assert s.detail["command"]["result_name"] == "MAV_RESULT_FAILED"
    assert not s.armed and not r.sim.armed


def test_arm_without_answer_retries_then_times_out(rig) -> None:
    r = rig(AutopilotSimConfig(silent=True))
    r.link.arm()
    for k in range(1, 4):
        r.t = 0.6 * k
        r.pump()
        r.link.poll(r.t)
    r.sim_until(lambda: len(r.sim.events("command_long")) == 3)
    assert [e["confirmation"] for e in r.sim.events("command_long")] == [0, 1, 2]
    s = r.link.poll(r.t)
    assert s.detail["command"]["state"] == "timeout" and s.detail["command"]["tries"] == 3


def test_wait_command_is_bounded(rig) -> None:
    r = rig(AutopilotSimConfig(silent=True))
    r.link.arm()
    t0 = time.monotonic()
    c = r.link.wait_command(0.2)
    assert c is not None and c.state == "pending"
    assert time.monotonic() - t0 < 1.0


def test_overrides_from_a_non_gcs_system_id_are_ignored(rig) -> None:
    r = rig(override_system_id=1)  # overrides from system_id 1, ArduSub wants 255
    r.link.send(Setpoint(surge=1.0))
    r.sim_until(lambda: bool(r.sim.events("rc_override")))
    ev = last_override(r.sim)
    assert not ev["accepted"] and "SYSID_MYGCS" in ev["reason"]
    assert r.sim.outputs()[5] == 1500


def test_emulator_pilot_input_failsafe_with_injected_clock(rig) -> None:
    r = rig(AutopilotSimConfig(pilot_timeout_s=3.0))
    r.link.arm()
    r.until(lambda s: s.armed)
    r.t = 0.5
    r.link.send(Setpoint(surge=0.5))
    r.sim_until(lambda: r.sim.thrust_active())
    assert r.sim.outputs()[5] == 1700
    r.t = 3.4  # 2.9 s after the last override: not yet
    r.pump()
    assert r.sim.armed and not r.sim.failsafe
    r.t = 3.6  # 3.1 s: neutral and disarm, once
    r.pump()
    assert r.sim.failsafe and not r.sim.armed and not r.sim.thrust_active()
    assert r.sim.outputs() == {ch: 1500 for ch in range(1, 7)}
    (fs,) = r.sim.events("failsafe")
    assert fs["state"] == "occurred" and fs["action"] == "neutral+disarm"
    s = r.until(lambda s: s.detail["last_statustext"] is not None)
    assert s.detail["last_statustext"] == "Lost manual control"
    r.t = 4.0  # the next 1 Hz heartbeat tells the link
    r.until(lambda s: not s.armed)
    r.t = 4.1
    r.link.send(Setpoint(surge=0.5))
    r.sim_until(lambda: not r.sim.failsafe)
    assert r.sim.events("failsafe")[-1]["state"] == "resolved"
    assert not r.sim.armed  # ArduSub does not re-arm by itself
    assert len(r.sim.events("failsafe")) == 2


def test_health_when_the_autopilot_is_silent(rig) -> None:
    r = rig(AutopilotSimConfig(silent=True))
    r.link.send(Setpoint())
    r.sim_until(lambda: bool(r.sim.events("rc_override")))  # it hears us, says nothing
    s = r.link.poll(r.t)
    assert s.last_rx_age_s is None and not s.detail["alive"] and s.received == 0


def test_health_ages_after_the_autopilot_goes_quiet(rig) -> None:
    r = rig()
    r.until(lambda s: s.last_rx_age_s == 0.0)
    r.sim.config = dataclasses.replace(r.sim.config, silent=True)
    r.t = 0.8
    r.pump()
    s = r.link.poll(r.t)
    assert s.last_rx_age_s == pytest.approx(0.8) and s.detail["alive"]
    r.t = 3.0  # past health_timeout_ms (2500)
    r.pump()
    s = r.link.poll(r.t)
    assert s.last_rx_age_s == pytest.approx(3.0) and not s.detail["alive"]


def test_garbage_on_the_line_is_counted(rig) -> None:
    r = rig()
    r.until(lambda s: s.received >= 1)
    good = r.sim._mav.heartbeat_encode(mavlink2.MAV_TYPE_SUBMARINE,
                                       mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 19, 3)
    frame = bytearray(good.pack(r.sim._mav))
    corrupt = bytearray(frame)
    corrupt[-1] ^= 0xFF  # wrong CRC
    before = r.link.poll(r.t)
    assert before.dropped == 0
    os.write(r.master, b"\x00\x11garbage\x99" + bytes(corrupt) + bytes(frame))
    s = r.until(lambda s: s.received > before.received)
    assert s.dropped == 2  # one run of garbage, one frame with a bad CRC
    assert s.detail["garbage_bytes"] == 10


def test_cable_pulled_raises_link_error_naming_the_port(rig) -> None:
    r = rig()
    port = r.cfg.mavlink.port
    os.close(r.master)
    os.close(r.slave)
    r.master = r.slave = -1
    with pytest.raises(LinkError, match=port):
        for _ in range(50):
            r.link.poll(r.t)
            r.link.send(Setpoint())


def test_open_failures_name_the_port(tmp_path: Path) -> None:
    missing = tmp_path / "ttyNOPE"
    cfg = LinkConfig(type="mavlink", mavlink=dataclasses.replace(MavlinkLinkConfig(),
                                                                 port=str(missing)))
    with pytest.raises(LinkError, match=str(missing)):
        MavlinkLink(cfg).open()
    regular = tmp_path / "capture.tlog"
    regular.write_bytes(b"")
    cfg = LinkConfig(type="mavlink", mavlink=dataclasses.replace(MavlinkLinkConfig(),
                                                                 port=str(regular)))
    with pytest.raises(LinkError, match="regular file"):
        MavlinkLink(cfg).open()
    with pytest.raises(LinkError, match="not open"):
        MavlinkLink(cfg).send(Setpoint())


def test_stop_sends_neutral_then_releases_the_channels_and_disarms(rig) -> None:
    r = rig()
    r.link.arm()
    r.until(lambda s: s.armed)
    r.link.send(Setpoint(surge=0.7))
    # The sim answers in this thread: no wait for its word here (test_stop_path waits).
    stop_link(r.link, StopPlan(neutral=True, release=True, disarm=True), confirm_s=0.0)
    r.sim_until(lambda: not r.sim.armed)
    overrides = [e["channels"] for e in r.sim.events("rc_override")]
    # Neutral first, then 0 = "back to the pilot's RC" on the driven channels 1–8.
    assert overrides[-2:] == [{"3": 1500, "4": 1500, "5": 1500}, {"3": 0, "4": 0, "5": 0}]
    assert not r.sim.thrust_active()


def test_release_uses_the_release_value_of_each_channel_range(rig) -> None:
    r = rig(surge_channel=9)
    r.link.send(Setpoint(surge=0.5))
    r.link.release()
    r.sim_until(lambda: len(r.sim.events("rc_override")) >= 2)
    assert r.sim.events("rc_override")[-1]["channels"] == {"3": 0, "4": 0, "9": 65534}


# ---------------------------------------------------------------------------- the process


def test_emulator_process_serves_a_pty_and_exits_on_sigterm(tmp_path: Path) -> None:
    link_path = tmp_path / "ttyAP"
    log = tmp_path / "ap.jsonl"
    proc = subprocess.Popen(
        [sys.executable, "-m", "dipd.links.emulators.autopilot", "--pty", str(link_path),
         "--log", str(log), "--pilot-timeout", "0.5", "--gcs-sysid", str(GCS)],
        stdout=subprocess.PIPE, text=True,
    )
    link = None
    try:
        assert proc.stdout is not None
        ready = proc.stdout.readline()
        assert ready.startswith("READY /dev/pts/"), ready
        cfg = LinkConfig(type="mavlink",
                         mavlink=dataclasses.replace(MavlinkLinkConfig(), port=str(link_path)))
        link = MavlinkLink(cfg, override_system_id=GCS)
        link.open()
        link.arm()
        c = link.wait_command(5.0)
        assert c is not None and c.state == "accepted"
        link.send(Setpoint(heave=0.5))

        def logged(event: str) -> list[dict]:
            if not log.exists():
                return []
            return [json.loads(x) for x in log.read_text().splitlines()
                    if json.loads(x)["event"] == event]

        deadline = time.monotonic() + 10
        while not logged("failsafe") and time.monotonic() < deadline:
            link.poll(time.monotonic())
            time.sleep(0.02)  # polling cadence of the wait loop, bounded by the deadline
        (fs,) = logged("failsafe")
        assert fs["action"] == "neutral+disarm"
        (ov,) = logged("rc_override")
        assert ov["accepted"] and ov["channels"] == {"3": 1300, "4": 1500, "5": 1500}
        assert fs["t"] - ov["t"] >= 0.5
        link.close()
        link = None
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
        assert logged("exit") and not link_path.exists()
    finally:
        if link is not None:
            link.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)


def test_stream_too_slow_for_the_pilot_timeout_is_refused() -> None:
    mav = dataclasses.replace(MavlinkLinkConfig(), pilot_timeout_s=0.5)
    with pytest.raises(LinkError, match="FS_PILOT_TIMEOUT"):
        MavlinkLink(LinkConfig(type="mavlink", rate_hz=5.0, mavlink=mav))
    MavlinkLink(LinkConfig(type="mavlink", rate_hz=6.0, mavlink=mav))  # 3 per 0.5 s


def test_shared_system_id_is_flagged(rig) -> None:
    r = rig(override_system_id=1)  # the same id as the heartbeat's
    warnings = r.link.poll(r.t).detail["warnings"]
    assert any("SYSID_MYGCS" in w for w in warnings)
    assert not any("SYSID_MYGCS" in w for w in rig().link.poll(0.0).detail["warnings"])


# ---------------------------------------------------------------------------- the pilot's side


def _gcs_bytes(*msgs: str, x: int = 0, z: int = 500, buttons: int = 0) -> bytes:
    """What the ground station (system 255, QGroundControl's component 190) sends."""
    out = bytearray()

    class _W:
        def write(self, b: bytes) -> None:
            out.extend(b)

    gcs = mavlink2.MAVLink(_W(), srcSystem=GCS, srcComponent=190)
    for m in msgs:
        if m == "heartbeat":
            gcs.send(gcs.heartbeat_encode(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID,
                                          0, 0, mavlink2.MAV_STATE_ACTIVE))
        else:
            gcs.send(gcs.manual_control_encode(1, x, 0, z, 0, buttons))
    return bytes(out)


def test_the_ground_station_heartbeat_and_pilot_input_are_tracked(rig) -> None:
    r = rig()
    s = r.until(lambda s: s.vehicle_armed is not None)
    assert s.vehicle_armed is False and s.mode == 19  # ArduSub's own word: MANUAL, disarmed
    assert s.gcs_age_s is None and s.pilot_input_age_s is None
    os.write(r.master, _gcs_bytes("heartbeat", "manual"))  # sticks centred: not pilot input
    s = r.until(lambda s: s.gcs_age_s is not None)
    assert s.gcs_age_s == 0.0 and s.pilot_input_age_s is None
    r.t = 1.0
    os.write(r.master, _gcs_bytes("manual", x=300))  # 30 % forward: the pilot is flying
    s = r.until(lambda s: s.pilot_input_age_s is not None)
    assert s.pilot_input_age_s == 0.0 and s.gcs_age_s == pytest.approx(1.0)
    r.t = 2.0
    os.write(r.master, _gcs_bytes("manual", buttons=1))  # a button press counts too
    s = r.until(lambda s: s.pilot_input_age_s == 0.0)


def test_dipd_s_own_heartbeat_is_never_taken_for_the_ground_station_s(rig) -> None:
    r = rig(override_system_id=GCS)
    out = bytearray()

    class _W:
        def write(self, b: bytes) -> None:
            out.extend(b)

    ours = mavlink2.MAVLink(_W(), srcSystem=GCS, srcComponent=191)  # dipd's component
    ours.send(ours.heartbeat_encode(mavlink2.MAV_TYPE_ONBOARD_CONTROLLER,
                                    mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0))
    os.write(r.master, bytes(out))
    s = r.until(lambda s: s.received >= 2)
    assert s.gcs_age_s is None


def test_a_failed_write_marks_the_link_down_until_it_is_reopened(
        rig, monkeypatch: pytest.MonkeyPatch) -> None:
    r = rig()
    r.until(lambda s: s.connected and s.last_rx_age_s is not None)

    def broken(_ser: object, _buf: bytes, _timeout_s: float) -> None:
        raise OSError("Input/output error")

    monkeypatch.setattr(mavlink, "write_all", broken)  # the USB adapter went away mid-write
    with pytest.raises(LinkError, match="write failed"):
        r.link.send(Setpoint(surge=0.2))
    s = r.link.poll(r.t)
    assert not s.connected, "health must not flap back while the device is broken"
    with pytest.raises(LinkError, match="down after an I/O error"):
        r.link.send(Setpoint())


def test_a_tcp_open_against_a_peer_that_stalls_is_bounded() -> None:
    """Was: pymavlink retried inside ``open()`` (about 5 s against a refusing peer; a peer that
    drops the SYN blocks for the kernel's connect timeout), holding up the reconnect."""
    import socket
    import threading

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(0)
    port = srv.getsockname()[1]
    fill = []
    for _ in range(3):  # a full accept queue: the kernel drops further SYNs, connect() stalls
        c = socket.socket()
        c.setblocking(False)
        with contextlib.suppress(BlockingIOError):
            c.connect(("127.0.0.1", port))
        fill.append(c)
    link = MavlinkLink(LinkConfig(type="mavlink", mavlink=MavlinkLinkConfig(
        port=f"tcp:127.0.0.1:{port}")))
    outcome: list[BaseException | None] = []

    def try_open() -> None:
        try:
            link.open()
            outcome.append(None)
        except BaseException as exc:
            outcome.append(exc)

    t0 = time.monotonic()
    opener = threading.Thread(target=try_open, daemon=True)
    opener.start()
    opener.join(TCP_CONNECT_S + 2.0)
    took = time.monotonic() - t0
    for c in [*fill, srv]:
        c.close()
    assert outcome, f"open() still blocked after {took:.1f} s"
    assert isinstance(outcome[0], LinkError) and "cannot connect" in str(outcome[0])
    assert took < TCP_CONNECT_S + 0.5
