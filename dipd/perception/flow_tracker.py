"""Optical-flow tracking whose box scales with the object: the default approach tracker.

Corners (Shi-Tomasi) inside the start box are followed frame to frame with pyramidal
Lucas-Kanade flow; a point survives only if flowing it back lands within
``flow_max_fb_error_px`` of where it came from.  A similarity transform (scale, rotation,
shift) is fitted by RANSAC from where the surviving points were at the *reference* frame (the
start, or the last re-seed) to where they are now, and the box is the reference box moved by
it and scaled by its scale.  Fitting from the reference rather than chaining frame-to-frame
fits keeps small per-frame errors from adding up: on a still camera the scale stays at 1 and
the box does not grow, whatever the colours around it.

When fewer than ``flow_reseed_fraction`` of the points remain, corners are found afresh inside
the current box and it becomes the new reference (the scale carries on).  The track is lost,
for good, when fewer than ``flow_min_points`` agree or fewer than ``flow_min_kept_fraction``
of them survive one frame (the target was covered), when the box jumps in size by more than
``flow_max_scale_step`` in one frame, leaves the frame, shrinks below ``min_box_fraction`` of
its start area, or (with ``max_stale_frames`` > 0) the image stops changing for that many frames.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from dipd.config import TrackerConfig
from dipd.perception.tracker import Box, ScaleTracker, TrackResult, clip_box

LK_WINDOW = (21, 21)
LK_LEVELS = 3
LK_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03)
CORNER_QUALITY = 0.01

FloatBox = tuple[float, float, float, float]  # cx, cy, w, h


class FlowTracker(ScaleTracker):
    """KLT corners + a RANSAC similarity fit; :meth:`start`, then :meth:`update` per frame."""

    def __init__(self, cfg: TrackerConfig) -> None:
        super().__init__(cfg)
        self._prev: np.ndarray | None = None
        self._ref_pts = np.empty((0, 2), np.float32)  # where each point was at the reference
        self._pts = np.empty((0, 2), np.float32)  # where it is now
        self._ref_box: FloatBox = (0.0, 0.0, 0.0, 0.0)
        self._ref_scale = 1.0  # the box's scale (vs the start) at the reference frame
        self._seeded = 0

    def _corners(self, grey: np.ndarray, box: Box) -> np.ndarray:
        """Shi-Tomasi corners in ``box``, none weaker than ``flow_min_corner_strength``.

        goodFeaturesToTrack's quality level is relative to the strongest corner, so on a flat
        patch it would pick sensor noise; the absolute floor refuses that.
        """
        x, y, w, h = box
        patch = grey[y : y + h, x : x + w]
        block = 5 if min(w, h) >= 20 else 3
        strongest = float(cv2.cornerMinEigenVal(patch, block, 3).max()) if patch.size else 0.0
        floor = self.cfg.flow_min_corner_strength
        if strongest < floor:
            return np.empty((0, 2), np.float32)
        min_distance = max(2.0, min(w, h) / 20.0)
        found = cv2.goodFeaturesToTrack(
            patch, self.cfg.flow_max_points, max(CORNER_QUALITY, floor / strongest),
            min_distance, blockSize=block,
        )
        if found is None:
            return np.empty((0, 2), np.float32)
        return (found.reshape(-1, 2) + np.array([x, y], np.float32)).astype(np.float32)

    def start(self, frame_bgr: np.ndarray, box: Box) -> TrackResult:
        """Find corners in ``box`` (x, y, w, h); ok=False says why the target cannot be followed."""
        begun = self._start_box(frame_bgr, box)
        if isinstance(begun, TrackResult):
            return begun
        grey, b = begun
        pts = self._corners(grey, b)
        if len(pts) < self.cfg.flow_min_points:
            self._lost = (
                f"only {len(pts)} corners inside the {b[2]}×{b[3]} target box (need "
                f"{self.cfg.flow_min_points}): too little texture to follow"
            )
            return TrackResult(False, self._lost, b)
        x, y, w, h = b
        self._prev = grey
        self._ref_pts, self._pts = pts, pts.copy()
        self._ref_box = (x + w / 2.0, y + h / 2.0, float(w), float(h))
        self._ref_scale = 1.0
        self._seeded = len(pts)
        return self._started(grey, b)

    def _flow(self, grey: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points that flow forward and back consistently: (reference, now)."""
        assert self._prev is not None
        p0 = self._pts.reshape(-1, 1, 2)
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(
            self._prev, grey, p0, None, winSize=LK_WINDOW, maxLevel=LK_LEVELS,
            criteria=LK_CRITERIA,
        )
        if p1 is None:
            return self._ref_pts[:0], self._pts[:0]
        back, st2, _ = cv2.calcOpticalFlowPyrLK(
            grey, self._prev, p1, None, winSize=LK_WINDOW, maxLevel=LK_LEVELS,
            criteria=LK_CRITERIA,
        )
        fb = np.linalg.norm((back - p0).reshape(-1, 2), axis=1)
        good = (st1.reshape(-1) == 1) & (st2.reshape(-1) == 1)
        good &= fb <= self.cfg.flow_max_fb_error_px
        return self._ref_pts[good], p1.reshape(-1, 2)[good]

    def update(self, frame_bgr: np.ndarray) -> TrackResult:
        """Follow the target into ``frame_bgr``."""
        grey = self._new_grey(frame_bgr)
        if isinstance(grey, TrackResult):
            return grey
        height, width = grey.shape[:2]
        ref, now = self._flow(grey)
        need = self.cfg.flow_min_points
        if len(now) < need:
            return self._fail(f"only {len(now)} of {self._seeded} corners followed (need {need})")
        m, inliers = cv2.estimateAffinePartial2D(
            ref, now, method=cv2.RANSAC, ransacReprojThreshold=self.cfg.flow_ransac_px,
            maxIters=500, confidence=0.995, refineIters=10,
        )
        if m is None or inliers is None or int(inliers.sum()) < need:
            n = 0 if inliers is None else int(inliers.sum())
            return self._fail(f"only {n} corners move together (need {need}): the target "
                              "is occluded or deforming")
        keep = inliers.reshape(-1).astype(bool)
        kept = int(keep.sum())
        if kept < self.cfg.flow_min_kept_fraction * len(self._pts):
            return self._fail(f"only {kept} of {len(self._pts)} corners survived one frame: the "
                              "target was covered or the view changed at once")
        s = math.hypot(float(m[0, 0]), float(m[1, 0]))
        scale = self._ref_scale * s
        step = scale / self._scale
        limit = self.cfg.flow_max_scale_step
        if not (1.0 / limit <= step <= limit):
            return self._fail(f"the box jumped in size ×{step:.2f} in one frame (limit ×{limit})")
        rcx, rcy, rw, rh = self._ref_box
        cx = float(m[0, 0] * rcx + m[0, 1] * rcy + m[0, 2])
        cy = float(m[1, 0] * rcx + m[1, 1] * rcy + m[1, 2])
        w, h = rw * s, rh * s
        if not (0.0 <= cx < width and 0.0 <= cy < height):
            return self._fail("the target left the frame")
        extent = (cx - w / 2.0, cy - h / 2.0, w, h)
        box = clip_box(_rounded(extent), width, height)
        if box is None:
            return self._fail("the target left the frame")
        collapsed = self._collapsed(w, h, box)
        if collapsed is not None:
            return collapsed
        self._prev, self._scale = grey, scale
        self._ref_pts, self._pts = ref[keep], now[keep].astype(np.float32)
        confidence = min(1.0, len(self._pts) / max(self._seeded, 1))
        if len(self._pts) < max(2 * need, self.cfg.flow_reseed_fraction * self._seeded):
            self._reseed(grey, box, (cx, cy, w, h))
        return self._tracked(box, confidence, scale, extent)

    def _reseed(self, grey: np.ndarray, box: Box, now: FloatBox) -> None:
        """Corners afresh inside the current box, which becomes the new reference."""
        pts = self._corners(grey, box)
        if len(pts) <= len(self._pts):
            return  # no better than what is left: keep following it
        self._ref_pts, self._pts = pts, pts.copy()
        self._ref_box, self._ref_scale = now, self._scale
        self._seeded = len(pts)


def _rounded(extent: tuple[float, float, float, float]) -> Box:
    """Edges to the nearest pixel (flooring one edge and ceiling the other would grow a still
    box by up to 2 px a side)."""
    x, y, w, h = extent
    x0, y0 = round(x), round(y)
    return x0, y0, round(x + w) - x0, round(y + h) - y0
