"""Template tracking with a scale search: the default approach tracker.

The start box's grey patch is the template, kept for the whole approach (it is never updated,
so the box cannot drift onto the background).  Each frame it is matched by normalised
cross-correlation at three scales around the last one (``× 1/template_scale_step``, ``× 1``,
``× template_scale_step``) in a window around the last box, and the best match is the new box:
its size is the template's at the scale that matched, so it follows the object's own size in
the image.  On a still camera the best scale stays 1 and the box does not grow; on an
approach it grows as the object does, up to ``template_scale_step`` per frame.

To bound the cost, matching runs on a downscaled image when the template is larger than
``template_max_side`` pixels (a 240 px box is matched at 48 px, a fifth of the work per axis).

The track is lost, for good, when the best match scores below ``template_min_score`` (the
target was covered, left, or changed beyond recognition), when the box no longer fits in the
frame, shrinks below ``min_box_fraction`` of its start area, or (with ``max_stale_frames``
> 0) the image stops changing for that many frames.  docs/tracking.md has the measurement
that chose this tracker.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from dipd.config import TrackerConfig
from dipd.perception.tracker import Box, ScaleTracker, TrackResult, clip_box

# A template flatter than this (standard deviation, grey levels) has nothing to match.
MIN_CONTRAST = 4.0


class TemplateTracker(ScaleTracker):
    """Multi-scale NCC on the start patch; :meth:`start`, then :meth:`update` per frame."""

    def __init__(self, cfg: TrackerConfig) -> None:
        super().__init__(cfg)
        self._template: np.ndarray | None = None
        self._centre = (0.0, 0.0)

    def start(self, frame_bgr: np.ndarray, box: Box) -> TrackResult:
        """Take the patch in ``box`` (x, y, w, h) as the template; ok=False says why not."""
        begun = self._start_box(frame_bgr, box)
        if isinstance(begun, TrackResult):
            return begun
        grey, b = begun
        x, y, w, h = b
        patch = grey[y : y + h, x : x + w]
        contrast = float(patch.std())
        if min(w, h) < 4 or contrast < MIN_CONTRAST:
            self._lost = (
                f"the {w}×{h} target box is too small or too flat to match (contrast "
                f"{contrast:.1f} grey levels, need {MIN_CONTRAST:g})"
            )
            return TrackResult(False, self._lost, b)
        self._template = patch.astype(np.float32)
        self._centre = (x + w / 2.0, y + h / 2.0)
        return self._started(grey, b)

    def _match(self, grey: np.ndarray, scale: float) -> tuple[float, float, float] | None:
        """(score, centre x, centre y) of the template at ``scale`` near the last centre."""
        assert self._template is not None
        th0, tw0 = self._template.shape
        tw, th = tw0 * scale, th0 * scale
        gh, gw = grey.shape
        if tw > gw or th > gh:
            return None
        f = max(1.0, max(tw, th) / self.cfg.template_max_side)  # work at 1/f resolution
        margin = self.cfg.template_search_margin
        cx, cy = self._centre
        x0, y0 = max(0, int(cx - tw * (0.5 + margin))), max(0, int(cy - th * (0.5 + margin)))
        x1 = min(gw, math.ceil(cx + tw * (0.5 + margin)))
        y1 = min(gh, math.ceil(cy + th * (0.5 + margin)))
        sw, sh = max(1, round((x1 - x0) / f)), max(1, round((y1 - y0) / f))
        tws, ths = max(2, round(tw / f)), max(2, round(th / f))
        if tws > sw or ths > sh:
            return None
        window = grey[y0:y1, x0:x1]
        if f > 1.0:
            window = cv2.resize(window, (sw, sh), interpolation=cv2.INTER_AREA)
        interp = cv2.INTER_AREA if tws < tw0 else cv2.INTER_LINEAR
        tpl = cv2.resize(self._template, (tws, ths), interpolation=interp)
        res = cv2.matchTemplate(window.astype(np.float32), tpl, cv2.TM_CCOEFF_NORMED)
        _, score, _, (mx, my) = cv2.minMaxLoc(res)
        kx, ky = (x1 - x0) / sw, (y1 - y0) / sh
        return float(score), x0 + (mx + tws / 2.0) * kx, y0 + (my + ths / 2.0) * ky

    def update(self, frame_bgr: np.ndarray) -> TrackResult:
        """Follow the target into ``frame_bgr``."""
        grey = self._new_grey(frame_bgr)
        if isinstance(grey, TrackResult):
            return grey
        assert self._template is not None
        step = self.cfg.template_scale_step
        best: tuple[float, float, float, float] | None = None
        for s in (self._scale / step, self._scale, self._scale * step):
            m = self._match(grey, s)
            if m is not None and (best is None or m[0] > best[0]):
                best = (m[0], m[1], m[2], s)
        if best is None:
            return self._fail("the target no longer fits in the frame")
        score, cx, cy, scale = best
        if score < self.cfg.template_min_score:
            return self._fail(
                f"best match {score:.2f} < {self.cfg.template_min_score:.2f}: the target is "
                "covered, gone or changed", score=score,
            )
        height, width = grey.shape
        th0, tw0 = self._template.shape
        w, h = tw0 * scale, th0 * scale
        extent = (cx - w / 2.0, cy - h / 2.0, w, h)
        box = clip_box((round(extent[0]), round(extent[1]), round(w), round(h)), width, height)
        if box is None or not (0.0 <= cx < width and 0.0 <= cy < height):
            return self._fail("the target left the frame", score=score)
        collapsed = self._collapsed(w, h, box, score)
        if collapsed is not None:
            return collapsed
        self._centre = (cx, cy)
        return self._tracked(box, score, scale, extent)
