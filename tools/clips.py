"""Video-mode parity clips: the shared dance video turned into the shapes a camera may give.

The one real video with a licence that allows it (``../shared/data/real/dance_pose_1.mp4``,
Apache-2.0) is square, 30 fps, 576 px: it cannot show what a portrait or landscape frame,
another frame rate or another resolution does to the tracking.  These clips can:

* ``portrait`` and ``landscape``: the frames padded with black to 9:16 and 16:9 (the letterbox
  and the ROI on a non-square frame);
* ``mirrored``: left and right swapped (the model sees another person, the ROI turns the
  other way);
* ``half_rate``: every second frame, 15 fps (the One-Euro filters' rate, faster motion between
  frames);
* ``upscaled_2x``: 1152 × 1152, each pixel repeated (an ROI of twice the pixels).

Each transform is exact integer array work (no resampling library), so the clip's pixels are
the same under any numpy and OpenCV: ``tools/parity.py --clip`` (MediaPipe's venv) and dipd's
tests build the same frames from the decoded video, and the reference records their hash.
Nothing is encoded, so nothing but the reference JSON needs committing.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

SOURCE_INTERVAL_US = 33333  # the dance video's 30 fps, as MediaPipe's solution API steps it


def _pad_to(frame: Any, width: int, height: int) -> Any:
    """``frame`` centred on a black ``width``×``height`` canvas."""
    import numpy as np

    h, w = frame.shape[:2]
    top, left = (height - h) // 2, (width - w) // 2
    return np.pad(frame, ((top, height - h - top), (left, width - w - left), (0, 0)))


def _portrait(frame: Any) -> Any:
    w = frame.shape[1]
    return _pad_to(frame, w, w * 16 // 9)


def _landscape(frame: Any) -> Any:
    h = frame.shape[0]
    return _pad_to(frame, h * 16 // 9, h)


def _mirrored(frame: Any) -> Any:
    import numpy as np

    return np.ascontiguousarray(frame[:, ::-1])


def _upscaled(frame: Any) -> Any:
    import numpy as np

    return np.ascontiguousarray(np.repeat(np.repeat(frame, 2, axis=0), 2, axis=1))


@dataclass(frozen=True)
class Clip:
    """How one clip is made: a per-frame transform and a frame step."""

    name: str
    transform: Callable[[Any], Any] | None
    step: int = 1  # keep every step-th frame

    @property
    def interval_us(self) -> int:
        return SOURCE_INTERVAL_US * self.step

    def frames(self, source: Sequence[Any]) -> list[Any]:
        kept = list(source[:: self.step])
        return kept if self.transform is None else [self.transform(f) for f in kept]


CLIPS: dict[str, Clip] = {
    c.name: c
    for c in (
        Clip("portrait", _portrait),
        Clip("landscape", _landscape),
        Clip("mirrored", _mirrored),
        Clip("half_rate", None, step=2),
        Clip("upscaled_2x", _upscaled),
    )
}


def reference_name(video_stem: str, clip: str) -> str:
    """The file name of a clip's MediaPipe reference in tests/data/."""
    return f"{video_stem}_{clip}_mediapipe_video.json"
