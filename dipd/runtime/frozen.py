"""A camera that repeats itself: a driver re-sending its last buffers, a covered lens.

Such a camera still delivers frames on time, so the frame watchdog never notices, while the
tracker stays locked on a picture that no longer changes and the approach keeps pushing.  A live
sensor's noise makes any two frames differ by about a tenth of a grey level or more even on a
still scene, after averaging into thumbnails; a frame closer than ``max_diff`` (mean absolute
difference of small grey thumbnails) to *any* of the last :data:`HISTORY` frames counts as a
repeat, and :meth:`FrozenFrames.frozen_for` says for how long every frame has been one.  Looking
a few frames back, not only at the last, catches a driver stuck cycling through its buffer ring
(two or more stale buffers alternating differ from each other every frame).
"""

from __future__ import annotations

import threading
from collections import deque

import cv2
import numpy as np

THUMB = (64, 48)  # enough to see motion and noise; about 0.8 ms a 640×480 frame on 2 cores
# Earlier thumbnails each frame is compared with: twice OpenCV's V4L2 ring of 4 buffers, so a
# driver re-sending its whole ring is caught. Each comparison is a 64×48 L1 norm, 3–4 µs here:
# 29 µs a frame at worst beside the thumbnail's 0.5 ms (`python -m dipd.runtime.frozen`).
HISTORY = 8


class FrozenFrames:
    """Feeds on frames (capture thread), answers "frozen since when" (any thread)."""

    def __init__(self, max_diff: float, history: int = HISTORY) -> None:
        if history < 1:
            raise ValueError("history must be at least 1")
        self.max_diff = max_diff
        self._lock = threading.Lock()
        self._earlier: deque[np.ndarray] = deque(maxlen=history)
        self._same_since: float | None = None
        self.last_diff: float | None = None  # to the closest earlier frame

    def reset(self) -> None:
        """A reopened camera starts afresh."""
        with self._lock:
            self._earlier.clear()
            self._same_since = None

    def add(self, image: np.ndarray, t: float) -> None:
        thumb = thumbnail(image)
        with self._lock:
            earlier = [e for e in self._earlier if e.shape == thumb.shape]
            self._earlier.append(thumb)
            if not earlier:
                self._same_since = None
                return
            diff = closest_diff(thumb, earlier, self.max_diff)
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


def thumbnail(image: np.ndarray) -> np.ndarray:
    """The small grey picture frames are compared by."""
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    # In floats: averaging keeps a live sensor's noise (a few tenths of a level per
    # thumbnail pixel) that rounding to integers would erase.
    return cv2.resize(gray.astype(np.float32), THUMB, interpolation=cv2.INTER_AREA)


def closest_diff(thumb: np.ndarray, earlier: list[np.ndarray], max_diff: float) -> float:
    """The smallest mean absolute difference to ``earlier``, newest first; stops at a repeat."""
    best = float("inf")
    for e in reversed(earlier):
        best = min(best, cv2.norm(thumb, e, cv2.NORM_L1) / thumb.size)
        if best <= max_diff:
            break
    return best


def _bench(frames: int = 300) -> None:
    """Per-frame cost of the check on 640×480 frames: the thumbnail, then the comparisons."""
    import time

    rng = np.random.default_rng(0)
    images = [rng.integers(0, 256, (480, 640, 3), dtype=np.uint8) for _ in range(4)]
    thumbs = [thumbnail(i) for i in images]
    t0 = time.perf_counter()
    for n in range(frames):
        thumbnail(images[n % 4])
    t_thumb = (time.perf_counter() - t0) / frames
    earlier = [thumbnail(rng.integers(0, 256, (480, 640, 3), dtype=np.uint8))
               for _ in range(HISTORY)]
    t0 = time.perf_counter()
    for n in range(frames * 10):
        closest_diff(thumbs[n % 4], earlier, 0.02)  # never a repeat: all HISTORY compared
    t_cmp = (time.perf_counter() - t0) / (frames * 10)
    t0 = time.perf_counter()
    for n in range(frames * 10):
        closest_diff(thumbs[n % 4], earlier[-1:], 0.02)
    t_one = (time.perf_counter() - t0) / (frames * 10)
    print(f"thumbnail (640x480 BGR -> 64x48 grey float)  {t_thumb * 1e3:.3f} ms a frame")
    print(f"compare with the last frame only             {t_one * 1e6:.1f} us a frame")
    print(f"compare with {HISTORY} earlier frames (worst case) {t_cmp * 1e6:.1f} us a frame")


if __name__ == "__main__":
    _bench()
