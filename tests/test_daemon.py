"""The daemon in-process: a whole simulated mission, and every fault path ending in neutral."""

from __future__ import annotations

import asyncio
import dataclasses
import os
import signal
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dipd.cli import main
from dipd.config import Config, load_config
from dipd.control.setpoint import NEUTRAL
from dipd.links.base import LinkError, LinkStatus
from dipd.links.fake import FakeLink
from dipd.recording.jsonl import read_telemetry
from dipd.recording.telemetry import Telemetry
from dipd.runtime import factory
from dipd.runtime.daemon import Daemon
from dipd.runtime.mission import State
from dipd.runtime.perception import PerceptionWorker
from dipd.sources.camera import CameraFrame, CameraSource
from dipd.sources.factory import make_camera
from dipd.sources.sim import SimCamera, SimParams

ROOT = Path(__file__).resolve().parents[1]
SIM = load_config(ROOT / "config" / "sim.yaml")


def sim_config(missions: int = 1) -> Config:
    m = dataclasses.replace(SIM.mission, missions=missions)
    return dataclasses.replace(SIM, mission=m, telemetry=dataclasses.replace(SIM.telemetry,
                                                                             path=""))


@pytest.fixture(scope="module")
def worker_factory(blazepose):
    """Perception workers that share the session's loaded models."""
    return lambda cfg: PerceptionWorker(cfg, pose=blazepose)


def make_daemon(cfg: Config, worker_factory, tmp_path: Path, camera: CameraSource | None = None,
                link: FakeLink | None = None):
    link = link or FakeLink(cfg.link)
    cam = camera or make_camera(cfg.camera, thrust=link.current_setpoint)
    tel = Telemetry(tmp_path / "telemetry.jsonl")
    return Daemon(cfg, cam, link, worker=worker_factory(cfg), telemetry=tel), link


def run(daemon: Daemon, stop_after: float | None = None) -> int:
    async def go() -> int:
        if stop_after is not None:
            asyncio.get_running_loop().call_later(stop_after, daemon.request_stop, "test")
        return await daemon.run()

    return asyncio.run(go())


def assert_ends_neutral_then_disarm(link: FakeLink) -> None:
    cmds = link.commands
    assert cmds[-1].event == "disarm"
    last_sp = [e for e in cmds if e.event == "setpoint"][-1]
    assert last_sp.requested == (0, 0, 0)
    assert link.board.outputs == (0, 0, 0) and not link.board.armed


def near_buoy(cfg: Config, link) -> SimCamera:
    """The simulated scene with its buoy at 2.5 m instead of 5 m: the same whole mission in
    real time (gate, pose, target, approach, arrival), in 8 s instead of 15 s, because the
    approach's surge is capped at 0.3 (control.surge.output_limit)."""
    return SimCamera(cfg.camera, thrust=link.current_setpoint,
                     params=SimParams(object_distance_m=2.5))


def setpoint_events(link: FakeLink) -> list:
    return [e for e in link.commands if e.event.startswith("setpoint")]


@pytest.mark.timeout(120)
def test_simulated_mission_arrives_and_ends_neutral(worker_factory, tmp_path) -> None:
    cfg = sim_config()
    link = FakeLink(cfg.link)
    daemon, link = make_daemon(cfg, worker_factory, tmp_path, camera=near_buoy(cfg, link),
                               link=link)
    assert run(daemon, stop_after=90) == 0
    states = [daemon.stats.transitions[0].src] + [t.dst for t in daemon.stats.transitions]
    assert states == [State.IDLE, State.POINTING, State.POSE, State.TARGET, State.APPROACH,
                      State.IDLE]
    assert daemon.stats.outcomes == ["arrived"]
    # Streamed at the configured rate the whole time (±15 % on a loaded machine), plus the
    # early sends of new observations: at most one per frame on top of the rate.
    sends = list(daemon.stats.send_times)
    assert (len(sends) - 1) / (sends[-1] - sends[0]) == pytest.approx(cfg.link.rate_hz,
                                                                      rel=0.15)
    sps = setpoint_events(link)
    span = sps[-1].t - sps[0].t
    assert cfg.link.rate_hz * 0.85 < len(sps) / span <= cfg.link.rate_hz + cfg.camera.fps
    assert daemon.stats.early_setpoints > 0  # observations did not wait for the tick
    # Ends in neutral, then disarm: the last setpoint before the final disarm asked for zero.
    assert_ends_neutral_then_disarm(link)
    # Yaw turns toward the target: while approaching, target right of centre → yaw > 0.
    rec = read_telemetry(tmp_path / "telemetry.jsonl")
    ctl = [r for r in rec if r["kind"] == "control"]
    assert ctl, "no control records"
    signs = [(r["errors"][0], r["setpoint"]["yaw"]) for r in ctl if abs(r["errors"][0]) > 0.05]
    assert signs and all(np.sign(e) == np.sign(y) or y == 0 for e, y in signs)
    assert ctl[-1]["setpoint"]["surge"] == 0.0  # arrived: surge at zero
    assert any(r["setpoint"]["surge"] > 0 for r in ctl)


class _Stalling(CameraSource):
    """A camera that hangs (read times out) after ``stall_after`` frames, until reopened."""

    def __init__(self, inner: CameraSource, stall_after: int) -> None:
        super().__init__()
        self.inner = inner
        self.name = "stalling"
        self.stall_after = stall_after
        self.stalled = threading.Event()
        self.opens = 0

    @property
    def is_open(self) -> bool:
        return self.inner.is_open

    def open(self) -> None:
        self.opens += 1
        self.inner.open()

    def read(self, timeout: float) -> CameraFrame | None:
        frame = self.inner.read(timeout)
        if frame is not None and frame.index >= self.stall_after and self.opens == 1:
            self.stalled.set()
            threading.Event().wait(timeout)
            return None
        return frame

    def close(self) -> None:
        self.inner.close()


@pytest.mark.timeout(120)
def test_camera_stall_mid_approach_goes_neutral_and_reopens(worker_factory, tmp_path) -> None:
    cfg = sim_config(missions=0)  # a fault ends the mission; keep running to see the reopen
    link = FakeLink(cfg.link)
    cam = _Stalling(make_camera(cfg.camera, thrust=link.current_setpoint), stall_after=60)
    daemon = Daemon(cfg, cam, link, worker=worker_factory(cfg),
                    telemetry=Telemetry(tmp_path / "t.jsonl"))
    code = run(daemon, stop_after=8)
    assert code == 0
    assert cam.stalled.is_set() and cam.opens >= 2 and daemon.stats.camera_reopens >= 1
    assert daemon.stats.frame_watchdog_trips >= 1
    tr = [t for t in daemon.stats.transitions if "frame watchdog" in t.reason]
    assert tr and tr[0].src is State.APPROACH and tr[0].dst is State.IDLE
    # Neutral reached the board within the frame timeout plus one setpoint period (+ margin).
    last_frame_t = max(r["t"] for r in read_telemetry(tmp_path / "t.jsonl")
                       if r["kind"] == "observation" and r["frame"] < 60)
    neutral_after = [e.t for e in link.events if e.t > last_frame_t and e.outputs == (0, 0, 0)]
    bound = cfg.watchdog.frame_timeout_ms / 1e3 + 1 / cfg.link.rate_hz + 0.25
    assert neutral_after and neutral_after[0] - last_frame_t <= bound


class _Exploding(PerceptionWorker):
    def process(self, frame, state, target_box):  # type: ignore[override]
        if frame.index >= 20:
            raise RuntimeError("boom in perception")
        return super().process(frame, state, target_box)


@pytest.mark.timeout(60)
def test_a_fault_ends_in_neutral_and_a_nonzero_exit(blazepose, tmp_path) -> None:
    cfg = sim_config()
    link = FakeLink(cfg.link)
    cam = make_camera(cfg.camera, thrust=link.current_setpoint)
    daemon = Daemon(cfg, cam, link, worker=_Exploding(cfg, pose=blazepose),
                    telemetry=Telemetry(None))
    assert run(daemon, stop_after=30) == 1
    assert "boom in perception" in daemon.stop_reason
    assert daemon.stats.outcomes == ["fault"]
    assert_ends_neutral_then_disarm(link)


@pytest.mark.timeout(60)
def test_sigterm_brings_neutral_and_exit_zero(worker_factory, tmp_path) -> None:
    cfg = sim_config()
    daemon, link = make_daemon(cfg, worker_factory, tmp_path)

    async def go() -> int:
        loop = asyncio.get_running_loop()
        loop.call_later(3.0, os.kill, os.getpid(), signal.SIGTERM)
        return await daemon.run()

    assert asyncio.run(go()) == 0
    assert daemon.stop_reason == "SIGTERM"
    assert_ends_neutral_then_disarm(link)


def test_stale_observation_is_never_used(worker_factory, tmp_path) -> None:
    cfg = sim_config()
    daemon, _link = make_daemon(cfg, worker_factory, tmp_path)
    daemon.mission.state = State.APPROACH
    daemon.supervisor.ok = True
    daemon._setpoint = dataclasses.replace(NEUTRAL, surge=0.3)  # type: ignore[misc]
    daemon._setpoint_frame_t = 100.0
    deadline = cfg.watchdog.perception_deadline_ms / 1e3
    assert daemon._current_setpoint(100.0 + deadline * 0.5).surge == 0.3
    assert daemon._current_setpoint(100.0 + deadline * 1.5) == NEUTRAL
    daemon.mission.state = State.POSE
    assert daemon._current_setpoint(100.0) == NEUTRAL  # thrust only in APPROACH


def test_bad_config_exits_2_and_touches_nothing(tmp_path, monkeypatch, capsys) -> None:
    built = []
    monkeypatch.setattr(factory, "make_link", lambda cfg: built.append(cfg))
    bad = tmp_path / "bad.yaml"
    bad.write_text("link:\n  type: fake\n  rate_hz: 0.5\ncontrol:\n  yaw:\n    kp: -1\n")
    assert main(["run", "--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert f"{bad}:3: link.rate_hz" in err and f"{bad}:6: control.yaw.kp" in err
    assert built == []


def test_corrupt_model_exits_1_before_any_link_exists(tmp_path, monkeypatch, capsys) -> None:
    import shutil

    from dipd.perception.models import default_models_dir

    models = tmp_path / "models"
    shutil.copytree(default_models_dir(), models)
    (models / "pose_landmark_full.onnx").write_bytes(b"\0" * 100)
    built = []
    monkeypatch.setattr(factory, "make_link", lambda cfg: built.append(cfg))
    conf = tmp_path / "c.yaml"
    conf.write_text(f"camera:\n  source: sim\nlink:\n  type: fake\npose:\n  models_dir: {models}\n")
    assert main(["run", "--config", str(conf)]) == 1
    assert "pose_landmark_full.onnx: sha256" in capsys.readouterr().err
    assert built == []


class _BrokenCamera(CameraSource):
    """A camera whose driver raises something that is not a CameraError (a bug)."""

    name = "broken"

    @property
    def is_open(self) -> bool:
        return True

    def open(self) -> None:
        pass

    def read(self, timeout: float) -> CameraFrame | None:
        raise ZeroDivisionError("driver bug")

    def close(self) -> None:
        pass


@pytest.mark.timeout(60)
def test_a_bug_in_a_thread_is_a_fault_not_a_silent_stall(worker_factory, tmp_path) -> None:
    cfg = sim_config()
    link = FakeLink(cfg.link)
    daemon = Daemon(cfg, _BrokenCamera(), link, worker=worker_factory(cfg),
                    telemetry=Telemetry(None))
    assert run(daemon, stop_after=20) == 1
    assert "driver bug" in daemon.stop_reason
    assert link.board.outputs == (0, 0, 0)


def _approach_started(daemon: Daemon) -> bool:
    return any(t.dst is State.APPROACH for t in daemon.stats.transitions)


@pytest.mark.timeout(90)
def test_unplugged_board_mid_approach_reconnects_instead_of_crashing(worker_factory,
                                                                       tmp_path) -> None:
    cfg = sim_config(missions=0)
    daemon, link = make_daemon(cfg, worker_factory, tmp_path)

    async def go() -> int:
        loop = asyncio.get_running_loop()

        async def script() -> None:
            while not _approach_started(daemon):
                await asyncio.sleep(0.05)
            await asyncio.sleep(0.5)
            link.unplug()
            await asyncio.sleep(2.0)
            link.plug()
            while daemon.stats.link_reconnects == 0 or not daemon.supervisor.ok:
                await asyncio.sleep(0.05)
            await asyncio.sleep(0.5)
            daemon.request_stop("test done")

        task = loop.create_task(script())
        code = await daemon.run()
        task.cancel()
        return code

    assert asyncio.run(go()) == 0
    reasons = [t.reason for t in daemon.stats.transitions]
    assert "link silent" in reasons
    assert daemon.stats.link_reconnects >= 1 and daemon.stop_reason == "test done"
    assert_ends_neutral_then_disarm(link)


@pytest.mark.timeout(60)
def test_a_board_that_never_answers_gets_no_mission_and_no_thrust(worker_factory,
                                                                   tmp_path) -> None:
    cfg = sim_config(missions=0)
    daemon, link = make_daemon(cfg, worker_factory, tmp_path)
    link.silent = True  # it hears us, its replies never arrive
    assert run(daemon, stop_after=4.0) == 0
    assert daemon.mission.state is State.IDLE and not daemon.stats.transitions
    assert link.commands, "the board heard nothing: the test proves nothing"
    assert all(e.requested in (None, (0, 0, 0)) for e in link.commands)
    assert not any(e.event == "arm" for e in link.commands)


class _RecordingLink(FakeLink):
    """A fake autopilot link: streams only while in control, counts arm requests, and reports
    the board's armed state as an autopilot's heartbeat would (MANUAL mode)."""

    streams_when_idle = False
    pilot_arms = True

    def __init__(self, cfg, heard: bool = True) -> None:
        super().__init__(cfg)
        self.arms = 0
        self.sends_by_state: list[str] = []
        self.heard = heard
        self.daemon: Daemon | None = None

    def arm(self) -> None:
        self.arms += 1
        super().arm()

    def open(self) -> None:
        super().open()  # a new connection starts disarmed ...
        FakeLink.arm(self)  # ... and the pilot arms the vehicle, not dipd

    def send(self, setpoint) -> None:
        if self.daemon is not None:
            self.sends_by_state.append(self.daemon.mission.state.value)
        super().send(setpoint)

    def poll(self, now: float):
        st = super().poll(now)
        st.vehicle_armed, st.mode = st.armed, 19
        if not self.heard:
            st.last_rx_age_s = None
            st.detail.pop("heard", None)
        return st


@pytest.mark.timeout(90)
def test_autopilot_link_without_arming_streams_only_while_in_control(worker_factory,
                                                                      tmp_path) -> None:
    base = sim_config()
    cfg = dataclasses.replace(base, link=dataclasses.replace(
        base.link, mavlink=dataclasses.replace(base.link.mavlink, arm=False)))
    cfg = dataclasses.replace(cfg, link=dataclasses.replace(cfg.link, type="mavlink"))
    link = _RecordingLink(cfg.link)
    daemon = Daemon(cfg, near_buoy(cfg, link), link, worker=worker_factory(cfg),
                    telemetry=Telemetry(None))
    link.daemon = daemon
    assert run(daemon, stop_after=90) == 0
    assert daemon.stats.outcomes == ["arrived"]
    assert link.arms == 0  # arming was left to the pilot
    assert link.sends_by_state and set(link.sends_by_state) <= {"APPROACH", "IDLE"}
    # Before APPROACH nothing was streamed; after it only the short neutral tail.
    first = link.sends_by_state.index("APPROACH")
    assert first == 0
    # The only disarm is the new connection's hello (before the pilot's arm): none from dipd.
    events = [e.event for e in link.commands]
    assert events.count("disarm") == 1 and events.index("disarm") < events.index("arm")


class _ReleaseFailsOnceLink(_RecordingLink):
    """An autopilot link whose first hand-back to the pilot fails (a cable pulled then)."""

    def __init__(self, cfg) -> None:
        super().__init__(cfg)
        self.releases: list[bool] = []  # went out
        self.outputs_at_release: list[tuple[float, float, float]] = []

    def release(self) -> None:
        if not self.releases:
            self.releases.append(False)
            raise LinkError("fake link: write failed: cable pulled during the release")
        self.releases.append(True)
        self.outputs_at_release.append(self.current_outputs())


def _autopilot_daemon(link_cls: type, worker_factory) -> tuple[Daemon, Any, Config]:
    """A daemon (not run) on an open fake autopilot link of ``link_cls``, ticked by hand."""
    cfg = sim_config()
    cfg = dataclasses.replace(cfg, link=dataclasses.replace(cfg.link, type="mavlink"))
    link = link_cls(cfg.link)
    link.open()
    daemon = Daemon(cfg, make_camera(cfg.camera), link, worker=worker_factory(cfg),
                    telemetry=Telemetry(None))
    return daemon, link, cfg


def test_a_failed_hand_back_to_the_pilot_is_tried_again(worker_factory) -> None:
    """Neutral and the release that end dipd's control are retried on the next tick when the
    link fails under them: an autopilot link sends nothing else while idle."""
    daemon, link, cfg = _autopilot_daemon(_ReleaseFailsOnceLink, worker_factory)
    daemon.stream.in_control = True  # an approach has just ended and its neutral tail is over
    daemon._control_until = 0.0
    period = 1.0 / cfg.link.rate_hz
    for k in range(3):
        daemon.stream.tick(100.0 + k * period, 100.0 + k * period)
    assert link.releases == [False, True]  # tried again on the next tick, then never again
    assert link.outputs_at_release == [(0, 0, 0)]  # neutral went out before the release


@pytest.mark.timeout(60)
def test_a_link_never_heard_from_is_silent_after_its_timeout(worker_factory, tmp_path,
                                                             caplog) -> None:
    cfg = sim_config(missions=0)
    link = _RecordingLink(cfg.link, heard=False)
    link.streams_when_idle = True
    cam = make_camera(cfg.camera, thrust=link.current_setpoint)
    daemon = Daemon(cfg, cam, link, worker=worker_factory(cfg), telemetry=Telemetry(None))
    with caplog.at_level("WARNING"):
        assert run(daemon, stop_after=cfg.link.health_timeout_ms / 1e3 + 1.5) == 0
    assert "nothing heard since it opened" in caplog.text
    assert not daemon.stats.transitions


class _SlowOpenLink(FakeLink):
    def open(self) -> None:
        threading.Event().wait(1.5)
        super().open()


@pytest.mark.timeout(60)
def test_sigterm_during_start_up_sends_no_setpoint_and_no_ready(worker_factory, tmp_path) -> None:
    cfg = sim_config()
    link = _SlowOpenLink(cfg.link)
    cam = make_camera(cfg.camera, thrust=link.current_setpoint)

    class _Notes:
        watchdog_s = None

        def __init__(self) -> None:
            self.sent: list[str] = []

        def ready(self, s: str) -> bool:
            self.sent.append("READY")
            return True

        def status(self, s: str) -> bool:
            return True

        def watchdog(self) -> bool:
            return True

        def stopping(self, s: str) -> bool:
            self.sent.append("STOPPING")
            return True

        def close(self) -> None:
            pass

    notes = _Notes()
    daemon = Daemon(cfg, cam, link, worker=worker_factory(cfg), notifier=notes,  # type: ignore
                    telemetry=Telemetry(None))
    assert run(daemon, stop_after=0.3) == 0
    assert "READY" not in notes.sent and "STOPPING" in notes.sent
    assert daemon.stats.setpoints == 0  # the stream never started
    # Only the safe stop's last words: neutral, then disarm.
    assert [e.event for e in link.commands if e.event in ("setpoint", "arm", "disarm")][-2:] \
        == ["setpoint", "disarm"]
    assert all(e.requested == (0, 0, 0) for e in link.commands if e.event == "setpoint")


# ---------------------------------------------------------------- exit paths and watchdogs


class _ExplodingStreamLink(FakeLink):
    """A link whose poll raises a bug (not a LinkError) once the approach has begun."""

    daemon: Daemon | None = None

    def poll(self, now: float):
        if self.daemon is not None and self.daemon.mission.state is State.APPROACH:
            raise ZeroDivisionError("a bug in the stream's status handling")
        return super().poll(now)


def _daemon_watched_by(link: FakeLink, worker_factory) -> Daemon:
    """A simulated mission on ``link``, which gets to see the daemon's state."""
    cfg = sim_config()
    cam = make_camera(cfg.camera, thrust=link.current_setpoint)
    daemon = Daemon(cfg, cam, link, worker=worker_factory(cfg), telemetry=Telemetry(None))
    link.daemon = daemon  # type: ignore[attr-defined]
    return daemon


@pytest.mark.timeout(90)
def test_an_error_anywhere_in_the_stream_thread_is_a_fault(worker_factory, tmp_path) -> None:
    link = _ExplodingStreamLink(sim_config().link)
    daemon = _daemon_watched_by(link, worker_factory)
    assert run(daemon, stop_after=60) == 1
    assert "a bug in the stream's status handling" in daemon.stop_reason
    assert_ends_neutral_then_disarm(link)


class _StallingSendLink(FakeLink):
    """A send that hangs for a while in APPROACH: the stream stops ticking."""

    daemon: Daemon | None = None
    stalled = False

    def send(self, setpoint) -> None:
        if not self.stalled and self.daemon is not None and \
                self.daemon.mission.state is State.APPROACH:
            self.stalled = True
            threading.Event().wait(0.45)  # longer than stream_timeout_ms (250), not the board's
        super().send(setpoint)


@pytest.mark.timeout(90)
def test_a_stream_that_stops_ticking_faults_the_daemon(worker_factory, tmp_path) -> None:
    link = _StallingSendLink(sim_config().link)
    daemon = _daemon_watched_by(link, worker_factory)
    assert run(daemon, stop_after=60) == 1
    assert "the setpoint stream has not ticked" in daemon.stop_reason
    assert link.stalled and link.board.outputs == (0, 0, 0) and not link.board.armed


@pytest.mark.timeout(90)
def test_the_final_neutral_needs_no_new_thread(worker_factory, tmp_path, monkeypatch) -> None:
    """Was: the last neutral waited for run_in_executor to start a thread; if that failed
    nothing was sent."""
    cfg = sim_config()
    daemon, link = make_daemon(cfg, worker_factory, tmp_path)

    async def go() -> int:
        loop = asyncio.get_running_loop()

        async def script() -> None:
            while not _approach_started(daemon):
                await asyncio.sleep(0.05)
            await asyncio.sleep(0.5)

            def no_thread(*_a: object, **_k: object) -> None:
                raise RuntimeError("can't start new thread")

            monkeypatch.setattr(loop, "run_in_executor", no_thread)
            daemon.request_stop("test")

        task = loop.create_task(script())
        code = await daemon.run()
        task.cancel()
        return code

    assert asyncio.run(go()) == 0
    assert_ends_neutral_then_disarm(link)


class _FrozenCamera(CameraSource):
    """A camera that repeats its first picture for ever, on time (a stuck driver)."""

    name = "frozen"

    def __init__(self, inner: CameraSource, freeze_after: int) -> None:
        super().__init__()
        self.inner = inner
        self.freeze_after = freeze_after
        self.frozen: CameraFrame | None = None
        self.n = 0

    @property
    def is_open(self) -> bool:
        return self.inner.is_open

    def open(self) -> None:
        self.inner.open()

    def read(self, timeout: float):
        frame = self.inner.read(timeout)
        if frame is None:
            return None
        self.n += 1
        if self.n == self.freeze_after:
            self.frozen = frame
        if self.frozen is not None:
            return dataclasses.replace(frame, image=self.frozen.image.copy())
        return frame

    def close(self) -> None:
        self.inner.close()


@pytest.mark.timeout(90)
def test_a_frozen_camera_ends_the_approach_and_blocks_new_missions(worker_factory,
                                                                  tmp_path) -> None:
    cfg = sim_config(missions=0)
    link = FakeLink(cfg.link)
    inner = make_camera(cfg.camera, thrust=link.current_setpoint)
    cam = _FrozenCamera(inner, freeze_after=60)  # 2 s in: mid-approach in the simulation
    daemon = Daemon(cfg, cam, link, worker=worker_factory(cfg), telemetry=Telemetry(None))
    assert run(daemon, stop_after=8.0) == 0
    ends = [t for t in daemon.stats.transitions if t.src is State.APPROACH]
    assert ends and "camera frozen" in ends[0].reason, daemon.stats.transitions
    assert daemon.stats.frozen_trips == 1
    assert daemon.stats.transitions[-1].dst is State.IDLE  # no new mission on a frozen picture
    assert link.board.outputs == (0, 0, 0) and not link.board.armed


class _HungCamera(CameraSource):
    """A driver call that never returns (it ignores its timeout): the capture loop is stuck."""

    name = "hung"

    def __init__(self, inner: CameraSource, hang_after: int) -> None:
        super().__init__()
        self.inner, self.hang_after, self.n = inner, hang_after, 0
        self.release = threading.Event()
        self.hung_at: float | None = None  # when the capture loop really got stuck

    @property
    def is_open(self) -> bool:
        return self.inner.is_open

    def open(self) -> None:
        self.inner.open()

    def read(self, timeout: float):
        self.n += 1
        if self.n > self.hang_after:
            if self.hung_at is None:
                self.hung_at = time.monotonic()
            self.release.wait()  # until the test ends
            return None
        return self.inner.read(timeout)

    def close(self) -> None:
        self.inner.close()


class _Pings:
    watchdog_s = 1.0

    def __init__(self) -> None:
        self.times: list[float] = []
        self.statuses: list[str] = []

    def ready(self, s: str) -> bool:
        return True

    def status(self, s: str) -> bool:
        self.statuses.append(s)
        return True

    def watchdog(self) -> bool:
        self.times.append(time.monotonic())
        return True

    def stopping(self, s: str) -> bool:
        return True

    def close(self) -> None:
        pass


@pytest.mark.timeout(60)
def test_systemd_pings_stop_when_the_capture_loop_really_hangs(worker_factory,
                                                               tmp_path) -> None:
    cfg = sim_config(missions=0)
    link = FakeLink(cfg.link)
    cam = _HungCamera(make_camera(cfg.camera, thrust=link.current_setpoint), hang_after=30)
    pings = _Pings()
    daemon = Daemon(cfg, cam, link, worker=worker_factory(cfg), notifier=pings,  # type: ignore
                    telemetry=Telemetry(None))
    frame_timeout = cfg.watchdog.frame_timeout_ms / 1e3
    watched = frame_timeout + 1.0 + 2.0  # after the hang: two ping periods past the bound

    async def go() -> int:
        async def script() -> None:
            give_up = time.monotonic() + 30.0  # never hung: stopped, and the assert says so
            while cam.hung_at is None and time.monotonic() < give_up:
                await asyncio.sleep(0.02)
            await asyncio.sleep(max(0.0, (cam.hung_at or 0.0) + watched - time.monotonic()))
            daemon.request_stop("test done")

        task = asyncio.get_running_loop().create_task(script())
        code = await daemon.run()
        task.cancel()
        return code

    try:
        assert asyncio.run(go()) == 0
    finally:
        cam.release.set()
    assert daemon.stop_reason == "test done"
    assert cam.hung_at is not None, "the camera never hung: the test proves nothing"
    assert [t for t in pings.times if t < cam.hung_at], "no ping while frames came"
    # Measured, not assumed (30 frames at 30 fps is 1 s only on an idle machine: a loaded one
    # reaches the hang later, and a ping before it is no fault).
    hung_at = cam.hung_at
    late = [round(t - hung_at, 2) for t in pings.times if t > hung_at + frame_timeout + 1.0]
    assert not late, f"pinged {late} s after the capture loop hung"


class _SlowToOpen(FakeLink):
    """A board whose reopen blocks (a TCP peer that drops the SYN, a USB adapter re-enumerating)."""

    open_delay_s = 0.0
    opening = False

    def open(self) -> None:
        self.opening = True
        try:
            time.sleep(self.open_delay_s)
            super().open()
        finally:
            self.opening = False


@pytest.mark.timeout(60)
def test_a_reconnect_that_blocks_in_open_never_stalls_the_stream(worker_factory,
                                                                  tmp_path) -> None:
    """Was: the reconnect held the link lock across ``open()`` (about 5 s for a ``tcp:``
    autopilot), the stream waited on it and the systemd watchdog pings stopped."""
    cfg = sim_config(missions=0)
    link = _SlowToOpen(cfg.link)
    cam = make_camera(cfg.camera, thrust=link.current_setpoint)
    daemon = Daemon(cfg, cam, link, worker=worker_factory(cfg), telemetry=Telemetry(None))
    stale: list[float] = []

    async def go() -> int:
        async def script() -> None:
            while not daemon.supervisor.ok:
                await asyncio.sleep(0.02)
            link.open_delay_s = 1.5
            link.silent = True  # the board goes quiet: the daemon reconnects
            while not link.opening:
                await asyncio.sleep(0.01)
            link.silent = False
            while link.opening:
                stale.append(time.monotonic() - daemon.stream.last_tick)
                await asyncio.sleep(0.02)
            while not daemon.supervisor.ok:
                await asyncio.sleep(0.02)
            daemon.request_stop("test done")

        task = asyncio.get_running_loop().create_task(script())
        code = await daemon.run()
        task.cancel()
        return code

    assert asyncio.run(go()) == 0
    assert daemon.stop_reason == "test done" and daemon.stats.link_reconnects >= 1
    assert len(stale) > 20 and max(stale) < 0.2, max(stale)  # ticking all through the open
    assert_ends_neutral_then_disarm(link)


class _HandBackLink(_RecordingLink):
    """An autopilot link that records, in order, each override (neutral or not) and release."""

    def __init__(self, cfg) -> None:
        super().__init__(cfg)
        self.calls: list[str] = []

    def send(self, setpoint) -> None:
        self.calls.append("neutral" if setpoint.is_neutral else "thrust")
        super().send(setpoint)

    def release(self) -> None:
        self.calls.append("release")


def _pilot_status(pilot_age: float | None, mode: int = 19) -> LinkStatus:
    return LinkStatus(connected=True, armed=True, last_rx_age_s=0.1, detail={"heard": True},
                      vehicle_armed=True, mode=mode, pilot_input_age_s=pilot_age)


def test_pilot_input_in_the_neutral_tail_or_target_hands_back_without_a_1500(worker_factory
                                                                             ) -> None:
    """Issue 16, defect 6: was a 1 s neutral tail of 1500 overrides under the pilot's sticks,
    and pilot input or a mode change outside APPROACH was not a takeover."""
    daemon, link, cfg = _autopilot_daemon(_HandBackLink, worker_factory)
    period = 1.0 / cfg.link.rate_hz
    daemon._check_link(_pilot_status(None), 100.0)
    daemon.stream.in_control = True  # an approach has just ended: its neutral tail runs
    daemon._control_until = 101.0
    daemon.stream.tick(100.0, 100.0)
    assert link.calls == ["neutral"]  # the tail: neutral while nobody touches the sticks
    daemon._check_link(_pilot_status(0.0), 100.0 + period)  # the pilot takes the sticks
    assert daemon._control_until == 0.0 and daemon._pilot_hands
    daemon.stream.tick(100.0 + 2 * period, 100.0 + 2 * period)
    assert link.calls == ["neutral", "release"]  # the channels back at once, no 1500 first
    assert not daemon.arming.ready_for_mission().ok  # and missions held off

    daemon.mission.state = State.TARGET  # a mission under way, not yet approaching
    daemon._check_link(_pilot_status(None, mode=2), 130.0)  # the pilot changes mode
    assert daemon.mission.state is State.IDLE
    assert daemon.stats.transitions[-1].reason.startswith("pilot: the pilot changed mode")
