"""The perception thread: the newest frame through what the mission's state needs.

Inference blocks for tens of milliseconds, so it runs in a thread of its own, taking frames from
the capture's one-slot hand-off (:class:`~dipd.runtime.capture.LatestSlot`; a frame that waited
behind a newer one was dropped there).  Each frame is processed for the state and target box the
mission has *when the frame is taken* (:attr:`PerceptionHooks.job`), and the result carries that
state, so the event loop can discard a result computed for a state it already left.  Results
and a failure go out through :class:`PerceptionHooks`; deciding on them is the event loop's.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass

from dipd.runtime.capture import LatestSlot
from dipd.runtime.mission import Box, State
from dipd.runtime.perception import PerceptionWorker, WorkResult
from dipd.runtime.stats import Stats

log = logging.getLogger(__name__)

TAKE_TIMEOUT_S = 0.1  # waiting for a frame, a stop is noticed this soon


@dataclass
class PerceptionHooks:
    """What the perception thread asks and where it reports, from its own thread."""

    job: Callable[[], tuple[State, Box | None]]  # the mission's state and target box now
    result: Callable[[WorkResult], None]  # each processed frame
    fault: Callable[[BaseException], None]  # the worker raised: the run must stop


class PerceptionThread:
    """The perception loop; see the module docstring.  :meth:`run` is the thread's target."""

    name = "dipd-perception"

    def __init__(self, worker: PerceptionWorker, slot: LatestSlot, hooks: PerceptionHooks,
                 stats: Stats) -> None:
        self.worker = worker
        self.slot = slot
        self.hooks = hooks
        self.stats = stats

    def run(self, running: threading.Event) -> None:
        """Process the newest frame until ``running`` clears or the worker fails."""
        while running.is_set():
            frame = self.slot.take(TAKE_TIMEOUT_S)
            if frame is None:
                continue
            state, box = self.hooks.job()
            try:
                res = self.worker.process(frame, state, box)
            except Exception as exc:
                self.hooks.fault(exc)
                return
            self.stats.processed += 1
            self.hooks.result(res)
