"""Frame sources behind one small interface: a V4L2 camera, a video/image folder, the simulator.

The daemon reads frames from a capture thread with :meth:`CameraSource.read`, which blocks for
at most ``timeout`` seconds, so the thread can notice a stop request and the frame watchdog can
notice a silent device.  Every frame carries a monotonic timestamp taken at capture, because
the perception deadline and the control loop compare frame ages, not wall time.

* :class:`V4L2Camera` grabs continuously in its own thread and keeps only the newest frame: a
  pipeline slower than the camera must act on what the camera sees *now*, never on a frame
  that waited in a driver queue.  Overwritten frames are counted.
* :class:`FileCamera` replays a video or an image folder through
  :class:`~dipd.sources.files.FileSource`, in real time or as fast as possible.
* :class:`~dipd.sources.sim.SimCamera` renders a closed-loop underwater scene for ``make run``.

A lost device is reopened with :class:`Reopener`, which says *when* to try without sleeping, so
the daemon's loop never blocks on a dead camera.
"""

from __future__ import annotations

import abc
import dataclasses
import logging
import os
import stat
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from dipd.config import CameraConfig
from dipd.errors import DipdError, InputError
from dipd.sources.files import BadFrame, FileSource, Frame

log = logging.getLogger(__name__)

Clock = Callable[[], float]
Sleep = Callable[[float], None]

# Failed grabs in a row after which a V4L2 device counts as lost (a few are normal at start-up
# and after a USB hiccup; a steady run means the device has gone).
MAX_GRAB_FAILURES = 10
# How long close() waits for the reader thread; a grab stuck in the driver (OpenCV's V4L2
# select timeout is seconds long) must not hold up a reopen, so the thread is left to finish
# and release the device on its own.
READER_JOIN_S = 1.0


class CameraError(InputError):
    """The camera cannot be opened or has been lost; the message names the device."""


class EndOfStream(DipdError):
    """A file source reached its end and does not loop: the replay is over (not a fault)."""


@dataclass(frozen=True)
class CameraFrame:
    """One captured frame."""

    index: int  # capture counter of this source, increasing across reopens
    t: float  # monotonic seconds at capture
    image: np.ndarray  # BGR uint8
    source: str  # device, file/frame name, or "sim"
    landmarks: np.ndarray | None = None  # simulator only: scripted pose, (33, 3) x, y, visibility
    # simulator and script only: the people a detector would find, (N, 6) face box x0, y0, x1, y1
    # and mid-hip x, y (dipd.perception.persons.Person)
    persons: np.ndarray | None = None


@dataclass
class CameraStats:
    """Counters and the negotiated format, for telemetry, watchdogs and tests."""

    opens: int = 0
    captured: int = 0  # frames obtained from the device/file/renderer
    delivered: int = 0  # frames returned by read()
    dropped: int = 0  # captured but overwritten by a newer one before anyone read them
    bad: int = 0  # undecodable frames skipped, failed grabs
    width: int = 0  # actual frame size and rate (as negotiated, or of the file)
    height: int = 0
    fps: float = 0.0
    fourcc: str = ""
    last_error: str = ""


class CameraSource(abc.ABC):
    """A source of BGR frames; ``read`` is called from one capture thread."""

    name: str = "camera"

    def __init__(self) -> None:
        self._stats = CameraStats()
        self._stats_lock = threading.Lock()
        self._index = 0

    @abc.abstractmethod
    def open(self) -> None:
        """Start delivering frames; a :class:`CameraError` naming the device if it cannot."""

    @abc.abstractmethod
    def read(self, timeout: float) -> CameraFrame | None:
        """The next (newest) frame, waiting at most ``timeout`` s; None when none came in time.

        Raises :class:`CameraError` when the device is lost (reopen it), :class:`EndOfStream`
        when a non-looping file is done.
        """

    @abc.abstractmethod
    def close(self) -> None:
        """Stop and release the device; safe to call twice, and ``open`` may follow."""

    @property
    @abc.abstractmethod
    def is_open(self) -> bool: ...

    @property
    def stats(self) -> CameraStats:
        """A snapshot of the counters (safe from any thread)."""
        with self._stats_lock:
            return dataclasses.replace(self._stats)

    def _count(self, **increments: int) -> None:
        with self._stats_lock:
            for key, n in increments.items():
                setattr(self._stats, key, getattr(self._stats, key) + n)

    def _next_index(self) -> int:
        i = self._index
        self._index += 1
        return i

    def __enter__(self) -> CameraSource:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name}>"


def _as_bgr(image: np.ndarray) -> np.ndarray:
    """Frames are always 3-channel BGR uint8, whatever the device delivered."""
    if image.dtype != np.uint8:
        image = cv2.convertScaleAbs(image)
    if image.ndim == 2:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    if image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    return image


# --------------------------------------------------------------------------------------------
# Pacing (shared by the file and simulated cameras)
# --------------------------------------------------------------------------------------------


class Pacer:
    """Releases one frame every ``1/fps`` seconds on an injected clock, without bursts.

    A consumer that falls more than a frame behind gets the next frame at once and the schedule
    restarts from then: a replay stands in for a camera, and a camera does not catch up.
    """

    def __init__(self, fps: float, clock: Clock = time.monotonic, sleep: Sleep = time.sleep):
        if not fps > 0:
            raise ValueError(f"fps must be positive, got {fps}")
        self.period = 1.0 / fps
        self._clock = clock
        self._sleep = sleep
        self._due: float | None = None

    def reset(self) -> None:
        self._due = None

    def wait(self, timeout: float) -> bool:
        """Sleep until the next frame is due (True) or ``timeout`` has passed first (False)."""
        now = self._clock()
        if self._due is None:
            self._due = now
        delay = self._due - now
        if delay > timeout:
            if timeout > 0:
                self._sleep(timeout)
            return False
        if delay > 0:
            self._sleep(delay)
        return True

    def advance(self) -> None:
        """Schedule the frame after the one just released."""
        now = self._clock()
        assert self._due is not None, "advance() before wait()"
        self._due += self.period
        if self._due < now:  # more than a frame behind: restart the schedule from now
            self._due = now + self.period


# --------------------------------------------------------------------------------------------
# V4L2
# --------------------------------------------------------------------------------------------


def _fourcc_str(code: float) -> str:
    n = int(code)
    chars = "".join(chr((n >> (8 * i)) & 0xFF) for i in range(4))
    return chars if chars.isprintable() and n else ""


def _check_device(device: str) -> None:
    """Name the real reason a device path cannot be opened, before OpenCV hides it."""
    if device.isdigit():
        return  # a bare index: nothing to check here
    path = Path(device)
    try:
        st = path.stat()
    except FileNotFoundError:
        raise CameraError(f"{device}: no such V4L2 device (is the camera plugged in?)") from None
    except OSError as exc:
        raise CameraError(f"{device}: cannot access the camera ({exc.strerror})") from None
    if not stat.S_ISCHR(st.st_mode):
        raise CameraError(f"{device}: not a character device, so not a V4L2 camera")
    if not os.access(device, os.R_OK | os.W_OK):
        raise CameraError(
            f"{device}: permission denied (add the user to the 'video' group, or allow "
            "char-video4linux in the systemd unit)"
        )


class V4L2Camera(CameraSource):
    """A V4L2 camera through OpenCV; a reader thread keeps only the newest frame."""

    def __init__(self, cfg: CameraConfig, *, clock: Clock = time.monotonic) -> None:
        super().__init__()
        if len(cfg.fourcc) != 4:
            raise CameraError(f"{cfg.device}: FOURCC must be four characters, got {cfg.fourcc!r}")
        self.cfg = cfg
        self.name = f"v4l2:{cfg.device}"
        self._clock = clock
        self._cond = threading.Condition()
        self._latest: CameraFrame | None = None  # newest frame not yet read
        self._lost: str | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def is_open(self) -> bool:
        return self._thread is not None and self._thread.is_alive() and self._lost is None

    def open(self) -> None:
        if self._thread is not None:
            self.close()
        device = self.cfg.device
        _check_device(device)
        target: int | str = int(device) if device.isdigit() else device
        cap = cv2.VideoCapture(target, cv2.CAP_V4L2)
        if not cap.isOpened():
            cap.release()
            raise CameraError(
                f"{device}: cannot open as a V4L2 camera (busy in another process, or not a "
                "capture device)"
            )
        cfg = self.cfg
        # Format first: the driver picks sizes and rates per pixel format.
        cap.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter.fourcc(*cfg.fourcc))
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, cfg.width)
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, cfg.height)
        cap.set(cv2.CAP_PROP_FPS, cfg.fps)
        cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        width = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH) or 0)
        height = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT) or 0)
        fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        fourcc = _fourcc_str(cap.get(cv2.CAP_PROP_FOURCC))
        wanted = (cfg.width, cfg.height, cfg.fps, cfg.fourcc)
        got = (width, height, fps, fourcc)
        if (width, height) != (cfg.width, cfg.height) or abs(fps - cfg.fps) > 0.5 or \
                fourcc != cfg.fourcc:
            log.warning("%s: asked for %dx%d@%g %s, the driver gave %dx%d@%g %s", device,
                        *wanted, *got)
        else:
            log.info("%s: opened %dx%d@%g %s", device, *got)
        with self._stats_lock:
            self._stats.opens += 1
            self._stats.width, self._stats.height, self._stats.fps = width, height, fps
            self._stats.fourcc = fourcc
        with self._cond:
            self._latest = None
            self._lost = None
        self._stop = threading.Event()
        self._thread = threading.Thread(
            target=self._reader, args=(cap, self._stop), name=f"dipd-{self.name}", daemon=True
        )
        self._thread.start()

    def _reader(self, cap: cv2.VideoCapture, stop: threading.Event) -> None:
        """Grab as fast as the camera delivers; the thread owns ``cap`` and releases it."""
        failures = 0
        try:
            while not stop.is_set():
                ok = cap.grab()
                t = self._clock()
                image = cap.retrieve()[1] if ok else None
                if stop.is_set():
                    break
                if image is None or image.size == 0:
                    failures += 1
                    self._count(bad=1)
                    gone = not self.cfg.device.isdigit() and not os.path.exists(self.cfg.device)
                    if gone or failures >= MAX_GRAB_FAILURES:
                        why = "device disappeared" if gone else f"{failures} failed grabs in a row"
                        self._set_lost(f"{self.cfg.device}: camera lost ({why})")
                        return
                    stop.wait(0.01)  # a failing device returns at once: do not spin
                    continue
                failures = 0
                frame = CameraFrame(self._next_index(), t, _as_bgr(image), self.cfg.device)
                with self._cond:
                    stale = self._latest is not None
                    self._latest = frame
                    self._cond.notify_all()
                self._count(captured=1, dropped=int(stale))
        except Exception as exc:  # a driver error must reach the daemon, not die in a thread
            self._set_lost(f"{self.cfg.device}: camera lost ({type(exc).__name__}: {exc})")
        finally:
            cap.release()

    def _set_lost(self, message: str) -> None:
        log.error("%s", message)
        with self._stats_lock:
            self._stats.last_error = message
        with self._cond:
            self._lost = message
            self._cond.notify_all()

    def read(self, timeout: float) -> CameraFrame | None:
        if self._thread is None:
            raise CameraError(f"{self.cfg.device}: camera is not open")
        deadline = time.monotonic() + max(timeout, 0.0)
        with self._cond:
            while self._latest is None and self._lost is None:
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)
            if self._latest is None:
                raise CameraError(self._lost or f"{self.cfg.device}: camera lost")
            frame, self._latest = self._latest, None
        self._count(delivered=1)
        return frame

    def close(self) -> None:
        thread, self._thread = self._thread, None
        if thread is None:
            return
        self._stop.set()
        thread.join(READER_JOIN_S)
        if thread.is_alive():
            log.warning("%s: reader still blocked in the driver; it will release the device "
                        "when the grab returns", self.cfg.device)
        with self._cond:
            self._latest = None


# --------------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------------


class FileCamera(CameraSource):
    """A video or image folder played as a camera: paced at its fps, optionally looping."""

    def __init__(
        self, cfg: CameraConfig, *, clock: Clock = time.monotonic, sleep: Sleep = time.sleep
    ) -> None:
        super().__init__()
        if not cfg.path:
            raise CameraError("camera.path is empty: a file source needs a video or image folder")
        self.cfg = cfg
        self.name = f"file:{cfg.path}"
        self._clock = clock
        self._sleep = sleep
        self._source: FileSource | None = None
        self._frames: Iterator[Frame | BadFrame] | None = None
        self._pacer: Pacer | None = None
        self._good_this_pass = 0

    @property
    def is_open(self) -> bool:
        return self._frames is not None

    @property
    def fps(self) -> float:
        """The replay rate: the video's own rate, else ``camera.fps``."""
        return self._source.fps if self._source is not None else self.cfg.fps

    def open(self) -> None:
        try:
            self._source = FileSource(self.cfg.path, fps=self.cfg.fps)
        except InputError as exc:
            raise CameraError(str(exc)) from exc
        if not self._source.fps or self._source.fps <= 0:  # a video without a rate
            self._source.fps = self.cfg.fps
        self._frames = iter(self._source)
        self._good_this_pass = 0
        self._pacer = Pacer(self._source.fps, self._clock, self._sleep) if self.cfg.realtime \
            else None
        with self._stats_lock:
            self._stats.opens += 1
            self._stats.fps = self._source.fps
        log.info("%s: replaying %s at %s%s", self.name, self._source.kind,
                 f"{self._source.fps:g} fps" if self.cfg.realtime else "full speed",
                 ", looping" if self.cfg.loop else "")

    def _next_good(self) -> Frame:
        """The next decodable frame; bad ones are counted and skipped, the end handled."""
        assert self._frames is not None and self._source is not None
        while True:
            item = next(self._frames, None)
            if item is None:
                if not self.cfg.loop:
                    raise EndOfStream(f"{self.cfg.path}: end of stream")
                if self._good_this_pass == 0:
                    raise CameraError(f"{self.cfg.path}: no decodable frame in the whole stream")
                self._frames = iter(self._source)
                self._good_this_pass = 0
                continue
            if isinstance(item, BadFrame):
                self._count(bad=1)
                log.warning("%s", item.reason)
                continue
            self._good_this_pass += 1
            return item

    def read(self, timeout: float) -> CameraFrame | None:
        if self._frames is None:
            raise CameraError(f"{self.cfg.path}: camera is not open")
        if self._pacer is not None and not self._pacer.wait(timeout):
            return None
        item = self._next_good()
        if self._pacer is not None:
            self._pacer.advance()
        image = _as_bgr(item.image)
        with self._stats_lock:
            self._stats.captured += 1
            self._stats.delivered += 1
            self._stats.height, self._stats.width = image.shape[:2]
        return CameraFrame(self._next_index(), self._clock(), image, item.name)

    def close(self) -> None:
        self._frames = None  # the generator's finally releases a video capture
        self._pacer = None


# --------------------------------------------------------------------------------------------
# Reopening
# --------------------------------------------------------------------------------------------


class Reopener:
    """When to retry opening a lost camera: exponential backoff on an injected clock.

    It never sleeps: the daemon asks :meth:`due` (or calls :meth:`poll`) on each loop turn, so
    a dead camera costs nothing between attempts and a stop request is never held up.
    Schedule after :meth:`lost`: first try after ``initial_s``, then waits double up to
    ``max_s``; :meth:`succeeded` resets it.
    """

    def __init__(self, initial_s: float, max_s: float, *, clock: Clock = time.monotonic):
        if not (initial_s > 0 and max_s > 0):
            raise ValueError("backoff times must be positive")
        self.initial_s = initial_s
        self.max_s = max(max_s, initial_s)
        self._clock = clock
        self.delay_s = initial_s  # the wait before the next attempt
        self.next_at: float | None = None  # None: nothing to reopen
        self.attempts = 0  # failed attempts since the loss

    @classmethod
    def from_config(cls, cfg: CameraConfig, *, clock: Clock = time.monotonic) -> Reopener:
        return cls(cfg.reopen_backoff_s, cfg.reopen_backoff_max_s, clock=clock)

    @property
    def pending(self) -> bool:
        """A loss was reported and no attempt has succeeded since."""
        return self.next_at is not None

    def lost(self) -> None:
        """The camera failed: schedule the first attempt (a repeated call changes nothing)."""
        if self.next_at is None:
            self.delay_s = self.initial_s
            self.attempts = 0
            self.next_at = self._clock() + self.delay_s

    def due(self) -> bool:
        return self.next_at is not None and self._clock() >= self.next_at

    def seconds_left(self) -> float:
        """Until the next attempt (0 when due, inf when nothing is pending)."""
        if self.next_at is None:
            return float("inf")
        return max(self.next_at - self._clock(), 0.0)

    def failed(self) -> float:
        """An attempt failed: back off (doubling, capped); returns the new wait."""
        self.attempts += 1
        self.delay_s = min(self.delay_s * 2.0, self.max_s)
        self.next_at = self._clock() + self.delay_s
        return self.delay_s

    def succeeded(self) -> None:
        self.next_at = None
        self.attempts = 0
        self.delay_s = self.initial_s

    def poll(self, open_fn: Callable[[], None]) -> bool:
        """Try ``open_fn`` if an attempt is due; True when it succeeded.

        A :class:`CameraError` from ``open_fn`` is logged and counted as a failed attempt.
        """
        if not self.due():
            return False
        try:
            open_fn()
        except CameraError as exc:
            wait = self.failed()
            log.warning("reopen attempt %d failed: %s; next in %.1f s", self.attempts, exc, wait)
            return False
        log.info("camera reopened after %d failed attempt(s)", self.attempts)
        self.succeeded()
        return True
