"""A camera that repeats itself: a driver re-sending its last buffer, a covered lens.

Such a camera still delivers frames on time, so the frame watchdog never notices, while the
tracker stays locked on a picture that no longer changes and the approach keeps pushing.  A live
sensor's noise makes consecutive frames differ by about a tenth of a grey level or more even on
a still scene, after averaging into thumbnails; pictures closer than ``max_diff`` (mean absolute
difference of small grey thumbnails) count as the same picture, and
:meth:`FrozenFrames.frozen_for` says for how long they have.
"""

from __future__ import annotations

import threading

import cv2
import numpy as np

THUMB = (64, 48)  # enough to see motion and noise; about 0.8 ms a 640×480 frame on 2 cores


class FrozenFrames:
    """Feeds on frames (capture thread), answers "frozen since when" (any thread)."""

    def __init__(self, max_diff: float) -> None:
        self.max_diff = max_diff
        self._lock = threading.Lock()
        self._prev: np.ndarray | None = None
        self._same_since: float | None = None
        self.last_diff: float | None = None

    def reset(self) -> None:
        """A reopened camera starts afresh."""
        with self._lock:
            self._prev = None
            self._same_since = None

    def add(self, image: np.ndarray, t: float) -> None:
        gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        # In floats: averaging keeps a live sensor's noise (a few tenths of a level per
        # thumbnail pixel) that rounding to integers would erase.
        thumb = cv2.resize(gray.astype(np.float32), THUMB, interpolation=cv2.INTER_AREA)
        with self._lock:
            prev, self._prev = self._prev, thumb
            if prev is None or prev.shape != thumb.shape:
                self._same_since = None
                return
            diff = float(np.mean(np.abs(thumb - prev)))
            self.last_diff = diff
            if diff <= self.max_diff:
                if self._same_since is None:
                    self._same_since = t
            else:
                self._same_since = None

    def frozen_for(self, now: float) -> float:
        """Seconds the picture has not changed (0 while it changes)."""
        with self._lock:
            return 0.0 if self._same_since is None else max(0.0, now - self._same_since)
