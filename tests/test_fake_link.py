"""The fake link: an in-process board behind the real protocol, driven by a fake clock."""

from __future__ import annotations

import dataclasses

import pytest

from dipd.config import LinkConfig, SerialLinkConfig
from dipd.control.setpoint import NEUTRAL, Setpoint
from dipd.links.base import FarEnd, LinkError, ThrusterLink
from dipd.links.fake import FakeLink
from dipd.runtime.stop_path import StopPlan, stop_link

pytestmark = pytest.mark.timeout(30)


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t

    def advance(self, dt: float) -> float:
        self.t += dt
        return self.t


@pytest.fixture
def clock() -> Clock:
    return Clock()


def _link(clock: Clock, timeout_ms: int = 500, health_ms: int = 1000) -> FakeLink:
    cfg = LinkConfig(health_timeout_ms=health_ms,
                     serial=SerialLinkConfig(board_timeout_ms=timeout_ms))
    link = FakeLink(cfg, clock=clock)
    link.open()
    return link


def _stream(link: FakeLink, clock: Clock, sp: Setpoint, seconds: float, hz: float = 20.0) -> None:
    for _ in range(round(seconds * hz)):
        link.send(sp)
        link.poll(clock.advance(1.0 / hz))


def test_is_a_thruster_link(clock: Clock) -> None:
    assert isinstance(_link(clock), ThrusterLink)


def test_armed_setpoint_reaches_the_thrusters(clock: Clock) -> None:
    link = _link(clock)
    link.arm()
    st = link.poll(clock())
    assert st.armed and st.connected and st.detail["healthy"]
    sp = Setpoint(surge=0.2, yaw=0.1, heave=-0.3)
    link.send(sp)
    assert link.current_setpoint() == sp
    left, right, vertical = link.current_outputs()
    assert left == pytest.approx(0.3) and right == pytest.approx(0.1)
    assert vertical == pytest.approx(-0.3)
    st = link.poll(clock.advance(0.01))
    assert st.sent == 1 and st.received >= 2 and st.dropped == 0
    assert st.detail["ack_ok"] >= 2 and st.detail["rtt_ms"] is not None


def test_every_command_is_recorded_with_its_time(clock: Clock) -> None:
    link = _link(clock)
    t0 = clock()
    link.arm()
    link.send(Setpoint(surge=0.1))
    clock.advance(0.05)
    link.send(Setpoint(surge=0.2))
    cmds = link.commands
    # open() says hello with a DISARM, then the caller's ARM and two setpoints
    assert [c.event for c in cmds] == ["disarm", "arm", "setpoint", "setpoint"]
    assert [c.t for c in cmds] == [t0, t0, t0, t0 + 0.05]
    assert cmds[-1].outputs == (200, 200, 0) and cmds[-1].result == "ok"
    assert cmds[1].timeout_ms == 500


def test_disarmed_board_stays_neutral_but_answers(clock: Clock) -> None:
    link = _link(clock)
    _stream(link, clock, Setpoint(surge=0.5), 0.5)
    assert link.current_outputs() == (0.0, 0.0, 0.0)
    assert link.current_setpoint() == NEUTRAL
    st = link.poll(clock())
    assert not st.armed and st.detail["healthy"] and st.detail["ack_not_armed"] == 10


def test_board_timeout_to_neutral(clock: Clock) -> None:
    link = _link(clock, timeout_ms=300)
    link.arm()
    link.send(Setpoint(surge=0.4))
    clock.advance(0.299)
    assert link.current_setpoint() == Setpoint(surge=0.4)
    clock.advance(0.001)
    assert link.current_setpoint() == NEUTRAL
    assert link.current_outputs() == (0.0, 0.0, 0.0)
    st = link.poll(clock())
    assert not st.armed
    assert st.detail["board"]["timeouts"] == 1 and st.detail["board"]["timed_out"]
    (timeout,) = [e for e in link.events if e.event == "timeout"]
    assert timeout.t == clock() and timeout.outputs == (0, 0, 0)


def test_a_board_that_timed_out_stays_disarmed_until_an_explicit_arm(clock: Clock) -> None:
    """A loop that stalled past the board's timeout resumes streaming, but never re-arms it."""
    link = _link(clock, timeout_ms=200)
    link.arm()
    _stream(link, clock, Setpoint(yaw=0.2), 0.5)
    assert link.current_setpoint() == Setpoint(yaw=0.2)
    clock.advance(0.5)  # the control loop stalls
    assert link.current_setpoint() == NEUTRAL
    _stream(link, clock, Setpoint(yaw=0.2), 0.5)
    assert link.current_setpoint() == NEUTRAL  # the board's failsafe holds
    st = link.poll(clock())
    assert not st.armed and st.detail["arm_resends"] == 0 and st.detail["board_disarms"] == 1
    assert st.detail["board"]["timeouts"] == 1
    assert not [e for e in link.events if e.event == "arm"][1:]  # one ARM only: the first
    link.arm()  # the daemon decides a new approach: an explicit arm
    _stream(link, clock, Setpoint(yaw=0.2), 0.3)
    assert link.current_setpoint() == Setpoint(yaw=0.2)


def test_stop_sends_neutral_then_disarm_then_closes(clock: Clock) -> None:
    link = _link(clock)
    link.arm()
    _stream(link, clock, Setpoint(surge=0.3), 0.2)
    report = stop_link(link, StopPlan(disarm=True), clock=clock)
    assert report.ok and report.far_end == FarEnd(heard=True, neutral=True, disarmed=True)
    last_two = link.commands[-2:]
    assert [c.event for c in last_two] == ["setpoint", "disarm"]
    assert last_two[0].outputs == (0, 0, 0) and last_two[0].result == "ok"
    assert not link.board.armed and link.current_outputs() == (0.0, 0.0, 0.0)
    assert not link.poll(clock()).connected
    with pytest.raises(LinkError, match="not open"):
        link.send(NEUTRAL)


def test_silent_board_is_detected(clock: Clock) -> None:
    link = _link(clock, health_ms=400)
    link.arm()
    _stream(link, clock, NEUTRAL, 0.2)
    link.silent = True
    clock.advance(0.2)
    st = link.poll(clock())
    assert st.detail["healthy"]
    _stream(link, clock, NEUTRAL, 0.5)
    st = link.poll(clock())
    assert not st.detail["healthy"]
    assert st.last_rx_age_s is not None and st.last_rx_age_s > 0.4
    link.silent = False
    _stream(link, clock, NEUTRAL, 0.1)
    assert link.poll(clock()).detail["healthy"]


def test_silent_from_the_start_is_detected_too(clock: Clock) -> None:
    link = FakeLink(LinkConfig(health_timeout_ms=200), clock=clock)
    link.silent = True
    link.open()
    st = link.poll(clock.advance(0.3))
    assert st.last_rx_age_s == pytest.approx(0.3)  # age since open when never heard
    assert not st.detail["heard"] and not st.detail["healthy"]


def test_unplug_then_reconnect(clock: Clock) -> None:
    link = _link(clock, timeout_ms=200)
    link.arm()
    _stream(link, clock, Setpoint(surge=0.3), 0.2)
    link.unplug()
    with pytest.raises(LinkError, match="unplugged"):
        link.send(Setpoint(surge=0.3))
    assert not link.poll(clock()).connected
    clock.advance(0.3)
    assert link.current_outputs() == (0.0, 0.0, 0.0)  # the board's own timeout
    with pytest.raises(LinkError):
        link.open()
    link.plug()
    link.close()
    link.open()
    link.neutral()
    st = link.poll(clock.advance(0.01))
    assert st.connected and st.reconnects == 1 and not st.armed
    link.arm()  # a new connection starts disarmed; the caller arms again
    _stream(link, clock, Setpoint(surge=0.3), 0.2)
    assert link.current_setpoint() == Setpoint(surge=0.3)


def test_heartbeats_keep_health_without_setpoints(clock: Clock) -> None:
    link = FakeLink(LinkConfig(health_timeout_ms=400), clock=clock, status_interval_s=None)
    link.open()
    for _ in range(40):
        st = link.poll(clock.advance(0.05))
    assert st.detail["healthy"]
    assert sum(e.event == "heartbeat" for e in link.events) >= 10  # every ~0.1 s for 2 s


def test_default_clock_and_config() -> None:
    link = FakeLink()
    link.open()
    link.arm()
    link.send(Setpoint(heave=0.5))
    assert link.current_setpoint() == Setpoint(heave=0.5)
    assert stop_link(link, StopPlan(disarm=True)).ok


def test_config_is_used(clock: Clock) -> None:
    cfg = dataclasses.replace(LinkConfig(), serial=SerialLinkConfig(board_timeout_ms=1234))
    link = FakeLink(cfg, clock=clock)
    link.open()
    link.arm()
    assert link.board.timeout_ms == 1234
