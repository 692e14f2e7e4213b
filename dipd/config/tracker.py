"""``tracker``: how the target box is followed during the approach (docs/tracking.md)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from dipd.config.base import setting


@dataclass(frozen=True)
class TrackerConfig:
    """Tracking of the target box during the approach (docs/tracking.md)."""

    type: Literal["template", "flow", "camshift"] = setting(
        "template",
        "template: the start patch matched at three scales around the last one (the box's size "
        "follows the object's own); flow: corners followed by optical flow, the box scaled by "
        "the similarity they fit; camshift: the target's hue histogram (its box grows into "
        "same-coloured background)",
    )
    max_stale_frames: int = setting(
        0, "track lost after this many frames in a row byte-identical to the last new one (a "
        "frozen camera gives no new information); 0: never lost for that, each such frame is "
        "only reported (TrackResult.fresh false, stale_frames counting) for the daemon to judge",
        min=0,
    )
    template_scale_step: float = setting(
        1.04, "template: scales tried each frame: last ÷ step, last, last × step (an approach "
        "can grow the box by this factor per frame)", gt=1.0, max=1.5,
    )
    template_min_score: float = setting(
        0.5, "template: track lost when the best normalised cross-correlation falls below this",
        gt=0.0, max=1.0,
    )
    template_search_margin: float = setting(
        1.0, "template: the search window reaches this many box sides beyond the last box",
        gt=0.0,
    )
    template_max_side: int = setting(
        48, "template: matching runs downscaled so the template is at most this many pixels",
        min=8,
    )
    flow_max_points: int = setting(120, "flow: most corners followed inside the box", min=8)
    flow_min_points: int = setting(
        8, "flow: fewer corners than this (at start, or still agreeing) and the track is lost",
        min=4,
    )
    flow_min_corner_strength: float = setting(
        0.0002, "flow: weakest corner followed (Shi-Tomasi minimum eigenvalue, OpenCV's scale): "
        "just above sensor noise of σ = 3 grey levels on a flat patch (0.00017); the strongest "
        "corners of real objects measure 0.008 and more",
        gt=0.0,
    )
    flow_min_kept_fraction: float = setting(
        0.25, "flow: fewer of the corners than this share still agreeing after one frame and "
        "the track is lost (the target was covered, not slowly lost)", min=0.0, max=1.0,
    )
    flow_max_fb_error_px: float = setting(
        1.0, "flow: a point whose forward-backward flow misses by more than this is dropped",
        gt=0.0,
    )
    flow_ransac_px: float = setting(
        2.0, "flow: RANSAC inlier distance of the similarity fit, pixels", gt=0.0
    )
    flow_max_scale_step: float = setting(
        1.3, "flow: a box that grows or shrinks by more than this factor in one frame is lost",
        gt=1.0,
    )
    flow_reseed_fraction: float = setting(
        0.5, "flow: corners are found afresh in the box when fewer than this share remain",
        gt=0.0, max=1.0,
    )
    hue_bins: int = setting(32, "camshift: hue histogram bins", min=4, max=180)
    min_saturation: int = setting(
        40, "camshift: pixels less saturated than this are ignored", min=0, max=255
    )
    min_value: int = setting(30, "camshift: pixels darker than this are ignored", min=0, max=255)
    max_iterations: int = setting(10, "camshift: mean-shift iterations per frame", min=1, max=100)
    min_box_fraction: float = setting(
        0.25, "track lost when the box shrinks below this fraction of its start area", gt=0.0,
        max=1.0,
    )
    min_back_projection: float = setting(
        0.1, "camshift: track lost when the mean back-projection in the box falls below this",
        min=0.0, max=1.0,
    )
