"""``objects``: how the object is found inside the area of interest (and who is never one)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from dipd.config.base import setting


@dataclass(frozen=True)
class ObjectsConfig:
    """Low-level object finding inside the area of interest."""

    method: Literal["pointed", "sift", "canny"] = setting(
        "pointed",
        "pointed: keypoints grouped into objects, scored by strength × how likely a human points "
        "that far off (docs/eval.md); sift: strongest keypoint (the paper's rule); canny: "
        "longest edge contour",
    )
    candidates: Literal["clusters", "keypoints"] = setting(
        "clusters", "pointed: candidates are clusters of SIFT keypoints (objects) or single "
        "keypoints",
    )
    cluster_radius: float = setting(
        0.8, "pointed: keypoints within this many forearm lengths of a cluster's seed join it",
        gt=0.0, max=10.0,
    )
    pointing_prior: bool = setting(
        True, "pointed: weight each candidate by the density of human pointing error at its "
        "angle off the forearm (the paper's Table I variances)",
    )
    distance_prior: bool = setting(
        True, "pointed: divide by the distance from the wrist (in forearms): an object as "
        "likely at any distance is, per pixel, less likely far out (docs/eval.md, section 7)",
    )
    exclude_body: bool = setting(
        True, "pointed: never pick the diver's own body, head or other arm (from the pose's "
        "landmarks)",
    )
    body_width: float = setting(
        0.45, "pointed: half-width of the excluded limbs, in forearm lengths", min=0.0, max=5.0
    )
    exclude_persons: bool = setting(
        True, "never pick a person: every person the detector finds in the frame (bystanders "
        "too) is masked out of the search, their box grown by person_margin",
    )
    person_margin: float = setting(
        0.25, "the margin added on each side of a person's face box and torso band, in face "
        "sizes", min=0.0, max=3.0,
    )
    person_max_tiles: int = setting(
        4, "the person detector also runs on at most this many tiles over the area of "
        "interest, where small people (a crowd) need it zoomed in; 0 = the whole frame only",
        min=0, max=64,
    )
    person_min_score: float = setting(
        0.3, "the person detector's score from which a detection is a person to keep out "
        "(lower than pose.min_detection_confidence: a missed bystander costs more)", gt=0.0,
        max=1.0,
    )
    contrast: bool = setting(
        True, "pointed: also weight each candidate by its colour contrast with its "
        "surroundings (docs/eval.md, section 7)",
    )
    nearest_share: float = setting(
        0.75, "pointed: of the candidates scoring at least this share of the best, the one "
        "nearest the wrist wins (the first object along the line); 1 = the best wins",
        gt=0.0, max=1.0,
    )
    colour_features: bool = setting(
        True, "pointed: SIFT also on the crop's two opponent-colour channels, (R − G)/2 and "
        "(R + G − 2B)/4, at half the resolution: an object that differs from its "
        "surroundings in hue and not in brightness (a grey coin on grass) has no grey-level "
        "features (docs/eval.md, section 7)",
    )
    haze_normalise: bool = setting(
        False, "pointed: SIFT runs on the crop after contrast-limited adaptive histogram "
        "equalisation (clip limit 2, tiles of 2 forearms): SIFT's contrast threshold is "
        "absolute, and haze scales an object's contrast down (docs/eval.md, section 7)",
    )
    contrast_radius: float = setting(
        0.4, "pointed: half-side of the square whose colour is compared with the ring around "
        "it, in forearm lengths", gt=0.0, max=10.0,
    )
    min_score: float = setting(
        0.0, "pointed: a best score below this is \"nothing there\" (no target)", min=0.0
    )
    exclusion_radius: float = setting(
        30.0, "disc around the wrist ignored as the diver's own hand, px at 640×480", min=0.0
    )
    exclusion_forearm_ratio: float = setting(
        0.5, "the disc is at least this fraction of the forearm length", min=0.0, max=5.0
    )
    hand_reach: float = setting(
        0.5, "the hand's disc is drawn on along the forearm this many forearm lengths past the "
        "wrist: an object in the diver's hand is the diver (docs/eval.md)", min=0.0, max=5.0
    )
    sift_box_size: float = setting(
        60.0, "side of the target box around the winning SIFT point, px at 640×480", gt=0.0
    )
    sift_max_pixels: int = setting(
        25000,
        "SIFT runs on the triangle's crop shrunk (never enlarged) to at most this many pixels: "
        "small areas keep full resolution, a large one skips SIFT's costly finest octave; "
        "0 = always full resolution (the paper)",
        min=0,
    )
    sift_max_features: int = setting(0, "cap on SIFT keypoints (0 = unlimited)", min=0)
    sift_contrast_threshold: float = setting(
        0.04, "SIFT contrast threshold (OpenCV's default)", gt=0.0, max=1.0
    )
    canny_low: float = setting(50.0, "Canny hysteresis low threshold", min=0.0, max=1000.0)
    canny_high: float = setting(
        150.0, "Canny hysteresis high threshold", gt=0.0, max=1000.0
    )
    canny_blur: int = setting(
        5, "Gaussian blur kernel before Canny (odd, 0 or 1 = none)", min=0, max=31
    )
    canny_min_length: float = setting(
        20.0, "shortest contour (arc length, px at 640×480) that may be a target", min=0.0
    )
