"""The capture and perception loops on their own: scripted cameras and workers, a fake clock."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from dipd.config import Config
from dipd.runtime.capture import Capture, CaptureHooks, LatestSlot
from dipd.runtime.mission import Percept, State
from dipd.runtime.perception import WorkResult
from dipd.runtime.perception_thread import PerceptionHooks, PerceptionThread
from dipd.runtime.stats import Stats
from dipd.sources.camera import CameraError, CameraFrame, CameraSource, EndOfStream

pytestmark = pytest.mark.timeout(20)

CFG = Config()  # camera.reopen_backoff_s 0.5 (max 5), watchdog.frame_timeout_ms 400


class Clock:
    """Advances by ``step`` on every reading, so a loop that only waits still moves time on."""

    def __init__(self, step: float = 0.001) -> None:
        self.t, self.step = 100.0, step

    def __call__(self) -> float:
        self.t += self.step
        return self.t

    def sleep(self, s: float) -> None:
        self.t += s


class Scripted(CameraSource):
    """Each open and read does the next thing on its list; the run ends when a list runs out."""

    name = "scripted"

    def __init__(self, clock: Clock, running: threading.Event, opens: list[Any],
                 reads: list[Any]) -> None:
        super().__init__()
        self.clock, self.running = clock, running
        self.opens, self.reads = opens, reads
        self.open_times: list[float] = []
        self.closes = 0

    @property
    def is_open(self) -> bool:
        return True

    def open(self) -> None:
        self.open_times.append(self.clock.t)
        self._next(self.opens)

    def read(self, timeout: float) -> CameraFrame | None:
        what = self._next(self.reads)
        if what == "frame":
            self._index += 1
            return CameraFrame(self._index, self.clock.t, np.full((48, 64, 3), self._index,
                                                                   np.uint8), "scripted")
        if isinstance(what, float):  # a read that waited this long for nothing
            self.clock.t += what
        return None

    def close(self) -> None:
        self.closes += 1

    def _next(self, script: list[Any]) -> Any:
        if not script:
            self.running.clear()
            return None
        what = script.pop(0)
        if isinstance(what, BaseException):
            raise what
        return what


def capture(opens: list[Any], reads: list[Any], step: float = 0.001):
    clock, running = Clock(step), threading.Event()
    cam = Scripted(clock, running, opens, reads)
    calls: dict[str, list[Any]] = {"end": [], "fault": []}
    hooks = CaptureHooks(end_of_stream=calls["end"].append, fault=calls["fault"].append)
    cap = Capture(CFG, cam, LatestSlot(), hooks, Stats(), clock=clock, sleep=clock.sleep)
    running.set()
    return cap, cam, calls, running


def test_slot_keeps_the_newest_and_counts_the_replaced() -> None:
    slot = LatestSlot()
    assert slot.take(0.0) is None
    slot.put(1)
    slot.put(2)
    assert (slot.take(0.0), slot.dropped, slot.put_count) == (2, 1, 2)
    assert slot.take(0.0) is None


def test_frames_reach_the_slot_and_the_watchdog_bookkeeping() -> None:
    cap, cam, calls, running = capture([None], ["frame", "frame", "frame"])
    start = cap.last_frame_wall
    cap.run(running)
    assert cap.stats.frames == 3 and cap.slot.dropped == 2  # nobody took the first two
    frame = cap.slot.take(0.0)
    assert frame.index == 3 and cap.last_frame_t == frame.t
    assert cap.last_frame_wall > start and cap.beat >= cap.last_frame_wall
    assert cap.frozen.frozen_for(cam.clock.t) == 0.0  # the pictures differ
    assert calls == {"end": [], "fault": []} and cap.stats.camera_reopens == 0


def test_a_lost_camera_is_reopened_with_backoff() -> None:
    lost = CameraError("scripted: unplugged")
    cap, cam, calls, running = capture(
        [None, CameraError("scripted: no device"), CameraError("scripted: no device"), None],
        ["frame", lost, "frame"])
    cap.run(running)
    gaps = np.diff(cam.open_times)
    assert gaps[0] == pytest.approx(0.5, abs=0.01)  # the initial backoff after the loss
    assert gaps[1] == pytest.approx(1.0, abs=0.01)  # then doubled after each failed try
    assert gaps[2] == pytest.approx(2.0, abs=0.01)
    assert cap.stats.camera_reopens == 1 and cap.stats.frames == 2
    assert cam.closes == 3  # the lost device and each failed open are closed
    assert calls == {"end": [], "fault": []}


def test_a_device_that_delivers_nothing_is_closed_and_reopened() -> None:
    cap, cam, calls, running = capture([None, None], [0.2, 0.25, "frame"])
    cap.run(running)
    assert cam.closes == 1 and len(cam.open_times) == 2  # 0.45 s > frame_timeout_ms 400
    assert cap.stats.camera_reopens == 1 and cap.stats.frames == 1
    assert calls == {"end": [], "fault": []}


def test_the_end_of_the_input_is_reported_and_ends_the_loop() -> None:
    cap, cam, calls, running = capture([None], ["frame", EndOfStream("done"), "frame"])
    cap.run(running)
    assert calls["end"] == ["end of the input stream"] and cap.end_of_stream
    assert cam.reads == ["frame"] and running.is_set()  # it returned without reading on


def test_a_bug_is_a_fault_not_a_camera_loss() -> None:
    bug = ValueError("a bug")
    cap, cam, calls, running = capture([None], [bug, "frame"])
    cap.run(running)
    assert calls["fault"] == [bug] and cam.closes == 0 and cam.reads == ["frame"]


class Worker:
    def __init__(self, fail_on: int = 0, done: Callable[[], None] = lambda: None) -> None:
        self.seen: list[tuple[int, State, Any]] = []
        self.fail_on, self.done = fail_on, done

    def process(self, frame: CameraFrame, state: State, box: Any) -> WorkResult:
        self.seen.append((frame.index, state, box))
        if len(self.seen) == self.fail_on:
            raise RuntimeError("inference failed")
        self.done()
        return WorkResult(Percept(t=frame.t, frame=frame.index), state)


def frame(i: int) -> CameraFrame:
    return CameraFrame(i, float(i), np.zeros((2, 2, 3), np.uint8), "test")


def perception(worker: Worker, job: Callable[[], tuple[State, Any]]):
    results: list[WorkResult] = []
    faults: list[BaseException] = []
    slot = LatestSlot()
    part = PerceptionThread(worker, slot, PerceptionHooks(  # type: ignore[arg-type]
        job=job, result=results.append, fault=faults.append), Stats())
    return part, slot, results, faults


def test_each_frame_is_processed_for_the_state_when_it_is_taken() -> None:
    running = threading.Event()
    running.set()
    states = iter([(State.IDLE, None), (State.APPROACH, (1, 2, 3, 4))])
    worker = Worker()
    part, slot, results, faults = perception(worker, lambda: next(states))

    def next_frame() -> None:
        if len(worker.seen) == 1:
            slot.put(frame(2))
        else:
            running.clear()

    worker.done = next_frame
    slot.put(frame(1))
    part.run(running)
    assert worker.seen == [(1, State.IDLE, None), (2, State.APPROACH, (1, 2, 3, 4))]
    assert [r.state for r in results] == [State.IDLE, State.APPROACH]
    assert part.stats.processed == 2 and faults == []


def test_a_failing_worker_is_a_fault_and_ends_the_loop() -> None:
    running = threading.Event()
    running.set()
    part, slot, results, faults = perception(Worker(fail_on=1), lambda: (State.POSE, None))
    slot.put(frame(1))
    part.run(running)
    assert [str(f) for f in faults] == ["inference failed"] and results == []
    assert part.stats.processed == 0 and running.is_set()
