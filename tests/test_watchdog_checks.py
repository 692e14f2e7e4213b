"""The event loop's watchdogs as pure decisions: readings in, verdicts out, no clock read."""

from __future__ import annotations

import dataclasses

import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from dipd.config import WatchdogConfig
from dipd.runtime.watchdogs import Reading, Watchdogs

CFG = WatchdogConfig()  # frame_timeout_ms 400, frozen_frame_ms 1500, stream_timeout_ms 250


def fine(now: float) -> Reading:
    """Every part turned just now."""
    return Reading(frame_wall=now, capture_beat=now, frozen_s=0.0, processed=now,
                   stream_alive=True, stream_tick=now)


def test_the_frame_watchdog_trips_once_and_recovers_once() -> None:
    w = Watchdogs(CFG, 20.0, None)
    assert w.check(fine(10.0), 10.0) == w.check(fine(10.02), 10.02)  # nothing to say
    lost = [w.check(dataclasses.replace(fine(t), frame_wall=10.0), t) for t in (10.39, 10.41, 11)]
    assert [v.frames_lost for v in lost] == [None, pytest.approx(0.41), None]
    assert w.frames_tripped
    back = [w.check(fine(t), t) for t in (11.02, 11.04)]
    assert [v.frames_back for v in back] == [True, False] and not w.frames_tripped


def test_a_frozen_picture_trips_once_and_ends_when_it_changes() -> None:
    w = Watchdogs(CFG, 20.0, None)
    frozen = [w.check(dataclasses.replace(fine(0), frozen_s=s), 0) for s in (1.5, 1.6, 9)]
    assert [v.frozen for v in frozen] == [None, 1.6, None] and w.frozen_tripped
    assert not w.check(dataclasses.replace(fine(0), frozen_s=0.1), 0).frozen_over  # not yet
    assert w.check(fine(0), 0).frozen_over and not w.frozen_tripped


def test_the_frozen_watchdog_off_never_trips() -> None:
    w = Watchdogs(dataclasses.replace(CFG, frozen_frame_ms=0), 20.0, None)
    assert w.check(dataclasses.replace(fine(0), frozen_s=1e6), 0).frozen is None


def test_a_dead_or_late_stream_is_a_fault_unless_stopping() -> None:
    w = Watchdogs(CFG, 20.0, None)
    assert w.check(dataclasses.replace(fine(5), stream_alive=False), 5).stream_fault == \
        "the setpoint stream thread is gone"
    late = dataclasses.replace(fine(5), stream_tick=4.7)
    assert w.check(late, 5).stream_fault == ("the setpoint stream has not ticked for 300 ms "
                                             "(watchdog.stream_timeout_ms 250)")
    assert w.check(dataclasses.replace(fine(5), stream_tick=4.76), 5).stream_fault == ""
    assert w.check(dataclasses.replace(late, running=False), 5).stream_fault == ""


def test_pings_every_half_interval_while_each_loop_turns() -> None:
    w = Watchdogs(CFG, 20.0, 0.5)
    pings = [t for t in (i * 0.02 for i in range(100)) if w.check(fine(t), t).ping]
    assert pings == pytest.approx([0.5, 1.0, 1.5])  # the first after half the interval


@pytest.mark.parametrize("stuck", ["capture_beat", "processed", "stream_tick"])
def test_a_stuck_loop_stops_the_pings(stuck: str) -> None:
    w = Watchdogs(CFG, 20.0, 0.5)
    assert w.check(fine(1.0), 1.0).ping
    r = dataclasses.replace(fine(2.0), **{stuck: 1.0})
    if stuck == "stream_tick":
        r = dataclasses.replace(r, running=False)  # a stopping daemon: no fault, no ping
    assert not w.check(r, 2.0).ping and w.check(fine(2.02), 2.02).ping


def test_a_lost_camera_is_a_wait_not_a_hang() -> None:
    """While the frame watchdog is tripped no result comes, yet systemd is pinged."""
    w = Watchdogs(CFG, 20.0, 0.5)
    r = dataclasses.replace(fine(3.0), frame_wall=1.0, processed=1.0)
    assert w.check(r, 3.0).ping and w.frames_tripped


@given(st.floats(0, 2), st.floats(0, 2))
@example(0.0, 0.4)  # a beat 0.4 s old by the test's arithmetic, a hair older by the clock's
def test_a_fault_never_pings(tick_age: float, beat_age: float) -> None:
    w = Watchdogs(CFG, 20.0, 0.5)
    r = dataclasses.replace(fine(10.0), stream_tick=10.0 - tick_age, capture_beat=10 - beat_age)
    v = w.check(r, 10.0)
    assert not (v.stream_fault and v.ping)
    # The ages the watchdog sees are the clock's differences (10 − (10 − 0.4) is 0.4 + 4e-16).
    seen_tick, seen_beat = 10.0 - r.stream_tick, 10.0 - r.capture_beat
    assert v.ping == (seen_tick <= 0.25 and seen_beat <= 0.4)
