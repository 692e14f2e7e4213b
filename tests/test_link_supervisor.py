"""Link health and reconnects as pure decisions (dipd.runtime.link_supervisor)."""

from __future__ import annotations

import itertools
import threading

import pytest

from dipd.config import LinkConfig
from dipd.control.setpoint import NEUTRAL, Setpoint
from dipd.links.base import LinkStatus
from dipd.links.fake import FakeLink
from dipd.runtime.link_supervisor import RECONNECT_MAX_S, LinkSupervisor
from dipd.runtime.setpoint_stream import Command, SetpointStream, StreamHooks
from dipd.runtime.stats import Stats

CFG = LinkConfig(type="fake", health_timeout_ms=1000, reconnect_backoff_s=0.5)


def answering(age: float = 0.1) -> LinkStatus:
    return LinkStatus(connected=True, last_rx_age_s=age, detail={"heard": True})


SILENT = LinkStatus(connected=True, last_rx_age_s=5.0, detail={"heard": True})
GONE = LinkStatus(connected=False)


def test_healthy_then_lost_then_reconnects_on_a_doubling_backoff() -> None:
    s = LinkSupervisor(CFG, 0.0)
    first = s.observe(answering(), 0.1)
    assert first.answering and not first.resolved and s.ok
    assert s.observe(answering(), 0.2) == first.__class__(True)  # nothing new
    lost = s.observe(SILENT, 1.0)
    assert lost.lost and lost.alarm == "last reply 5.00 s ago" and not lost.reconnect
    assert not s.observe(SILENT, 1.4).reconnect  # the first wait is the backoff (0.5 s)
    attempts = []
    t = 1.4
    while t < 30.0:
        t += 0.05
        v = s.observe(SILENT if s.reconnecting is False else GONE, t)
        assert not v.alarm and not v.lost  # declared once per episode
        if v.reconnect:
            attempts.append(round(t, 2))
            s.reconnected(t, ok=True)
    gaps = [b - a for a, b in itertools.pairwise(attempts)]
    assert attempts[0] == pytest.approx(1.5, abs=0.06)
    want = [1.0, 2.0, 4.0] + [RECONNECT_MAX_S] * (len(gaps) - 3)
    assert gaps == pytest.approx(want, abs=0.06)
    back = s.observe(answering(), 31.0)
    assert back.answering and back.resolved and not s.alarm


def test_one_reconnect_at_a_time_and_a_fresh_link_gets_its_grace() -> None:
    s = LinkSupervisor(CFG, 0.0)
    quiet = LinkStatus(connected=True, last_rx_age_s=None, detail={"heard": False})
    assert not s.observe(quiet, 0.5).alarm  # within health_timeout of the open: no alarm yet
    assert s.observe(quiet, 1.1).alarm == "nothing heard since it opened"
    assert s.observe(quiet, 1.7).reconnect
    assert not s.observe(quiet, 5.0).reconnect  # the first is still running
    assert s.reconnected(5.0, ok=False) == 0.0  # the next was due at 1.7 + 1.0 already
    assert s.observe(GONE, 5.1).reconnect  # its successor was due meanwhile


def test_the_stream_sends_a_new_observation_before_the_tick_rate_bounded() -> None:
    """Was: a new observation waited for the next tick (up to a period, 50 ms at 20 Hz)."""
    link = FakeLink(CFG)
    link.open()
    link.arm()
    stats = Stats()
    state = {"cmd": Command(NEUTRAL, None, in_control=True)}
    stream = SetpointStream(link, threading.Lock(), 2.0, StreamHooks(  # 2 Hz: 500 ms ticks
        command=lambda now: state["cmd"], status=lambda st, t: None,
        link_error=lambda exc: None, fault=lambda exc: None, control=lambda on: None,
        sent=lambda sp, t: None), stats, overrun_ms=50.0)
    stream.start()
    try:
        threading.Event().wait(0.3)  # the first tick went out at start, 300 ms ago
        assert stats.setpoints == 1
        for k in range(3):  # three observations 30 ms apart: each goes out at once
            state["cmd"] = Command(Setpoint(surge=0.1 * (k + 1)), 100.0 + k, in_control=True)
            stream.nudge()
            threading.Event().wait(0.03)
        assert stats.early_setpoints == 3 and stats.setpoints == 4
        assert len(stats.frame_to_setpoint_ms) == 3  # measured from the early sends
        # A burst (three within a millisecond) never floods the link: the stream thread takes
        # the newest when it wakes, and what came after waits MIN_GAP_S and goes out as one.
        for k in range(3):
            state["cmd"] = Command(Setpoint(surge=0.2 + 0.1 * k), 200.0 + k, in_control=True)
            stream.nudge()
        threading.Event().wait(0.03)
        assert stats.early_setpoints in (4, 5) and stats.setpoints == stats.early_setpoints + 1
        assert link.current_setpoint() == Setpoint(surge=0.4)
    finally:
        stream.stop(2.0)
    assert not stream.alive() and len(stats.send_times) >= 1
