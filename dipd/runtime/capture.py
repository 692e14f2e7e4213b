"""The capture thread: the camera's reads, the newest-frame hand-off, the reopen of a lost camera.

Capture blocks (a read waits for the device), so it has a thread of its own; it keeps only the
newest frame in a one-slot hand-off (:class:`LatestSlot`: an older, unprocessed frame is replaced
and counted as dropped), so perception never works on a backlog.  A camera that fails is closed
and reopened with the camera's :class:`~dipd.sources.camera.Reopener` backoff; a device that
stops delivering for ``watchdog.frame_timeout_ms`` counts as failed.  What the watchdogs read is
kept here and written only by this thread: :attr:`Capture.beat` (the loop's last turn, also while
it waits to reopen), :attr:`Capture.last_frame_wall` (the last frame's arrival) and
:attr:`Capture.frozen` (thumbnails of the recent frames).  The end of the stream and a bug are
reported through :class:`CaptureHooks`; the daemon decides what they mean.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from dipd.config import Config
from dipd.runtime.frozen import FrozenFrames
from dipd.runtime.stats import Stats
from dipd.sources.camera import CameraError, CameraSource, EndOfStream, Reopener

log = logging.getLogger(__name__)

READ_TIMEOUT_S = 0.2  # a read waits at most this long, so a stop is noticed soon
REOPEN_POLL_S = 0.05  # while waiting for the next open, the loop still turns this often


class LatestSlot:
    """A one-slot hand-off between threads: ``put`` replaces, ``take`` waits for the newest."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._item: Any = None
        self.dropped = 0  # items replaced before anyone took them
        self.put_count = 0

    def put(self, item: Any) -> None:
        with self._cond:
            if self._item is not None:
                self.dropped += 1
            self._item = item
            self.put_count += 1
            self._cond.notify()

    def take(self, timeout: float) -> Any:
        with self._cond:
            if self._item is None:
                self._cond.wait(timeout)
            item, self._item = self._item, None
            return item

    def wake(self) -> None:
        with self._cond:
            self._cond.notify_all()


@dataclass
class CaptureHooks:
    """Where the capture thread reports, from its own thread."""

    end_of_stream: Callable[[str], None]  # the input ended (a file, a replay): why
    fault: Callable[[BaseException], None]  # a bug, not a camera fault: the run must stop


class Capture:
    """The capture loop; see the module docstring.  :meth:`run` is the thread's target."""

    name = "dipd-capture"

    def __init__(self, cfg: Config, camera: CameraSource, slot: LatestSlot, hooks: CaptureHooks,
                 stats: Stats, *, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self.cfg = cfg
        self.camera = camera
        self.slot = slot
        self.hooks = hooks
        self.stats = stats
        self.clock = clock
        self.sleep = sleep  # the wait between reopen polls (a test's fake clock advances)
        self.frozen = FrozenFrames(cfg.watchdog.frozen_frame_diff)
        self.beat = clock()  # the loop's last turn (also while it waits to reopen)
        self.last_frame_t: float | None = None  # the last frame's capture time
        self.last_frame_wall: float = clock()  # when the last frame arrived (frame watchdog)
        self.end_of_stream = False

    def run(self, running: threading.Event) -> None:
        """Read until ``running`` clears, the input ends or a bug stops it."""
        reopen = Reopener.from_config(self.cfg.camera, clock=self.clock)
        opened = False
        timeout = self.cfg.watchdog.frame_timeout_ms / 1e3
        last = self.clock()
        while running.is_set():
            self.beat = self.clock()
            try:
                if not opened:
                    if reopen.pending and not reopen.due():
                        self.sleep(min(REOPEN_POLL_S, reopen.seconds_left()))
                        continue
                    self.camera.open()
                    opened = True
                    if reopen.pending:
                        self.stats.camera_reopens += 1
                        log.info("camera %s reopened after %d failed attempt(s)",
                                 self.camera.name, reopen.attempts)
                    reopen.succeeded()
                    self.frozen.reset()
                    last = self.clock()
                    if self.stats.frames == 0:  # the frame watchdog starts with the camera
                        self.last_frame_wall = last
                frame = self.camera.read(min(READ_TIMEOUT_S, timeout))
                if frame is None:
                    waited = self.clock() - last
                    if waited > timeout:  # a hung device: close it and start again
                        raise CameraError(f"{self.camera.name}: no frame for {waited:.2f} s")
                    continue
                last = self.clock()
                self.stats.frames += 1
                self.last_frame_t = frame.t
                self.last_frame_wall = self.clock()
                if self.cfg.watchdog.frozen_frame_ms:  # off: no thumbnails to make
                    self.frozen.add(frame.image, last)
                self.slot.put(frame)
            except EndOfStream:
                log.info("camera %s: end of stream", self.camera.name)
                self.end_of_stream = True
                self.hooks.end_of_stream("end of the input stream")
                return
            except CameraError as exc:
                with contextlib.suppress(Exception):
                    self.camera.close()
                self._failed(exc, opened, reopen)
                opened = False
            except Exception as exc:  # a bug, not a camera fault: stop safely, systemd restarts
                self.hooks.fault(exc)
                return

    def _failed(self, exc: CameraError, opened: bool, reopen: Reopener) -> None:
        """Schedule the next open: a fresh loss waits the initial backoff, a retry doubles it."""
        if opened or not reopen.pending:
            log.warning("camera lost: %s; reopening in %.1f s", exc,
                        self.cfg.camera.reopen_backoff_s)
            reopen.lost()
        else:
            log.warning("camera still unavailable: %s; next try in %.1f s", exc, reopen.failed())
