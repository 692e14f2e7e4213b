"""``gate``: the pointing gate, from the pose or from a user's SSD model."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from dipd.config.base import setting


@dataclass(frozen=True)
class SsdGateConfig:
    """A user's pointing-diver SSD detector in ONNX (the paper's own model is not public)."""

    model: str = setting("", "ONNX file of the SSD (required when gate.type is ssd)")
    layout: Literal["tf", "torchvision"] = setting(
        "tf",
        "output layout: tf = TF Object Detection API (boxes [N,4] ymin,xmin,ymax,xmax "
        "normalised, scores [N], classes [N], optional num_detections); torchvision = "
        "boxes [N,4] x1,y1,x2,y2 in input pixels, scores [N], labels [N]",
    )
    input_width: int = setting(300, "model input width", min=8)
    input_height: int = setting(300, "model input height", min=8)
    channels_first: bool = setting(False, "NCHW input (torchvision) instead of NHWC (TF)")
    rgb: bool = setting(True, "feed RGB (false: BGR)")
    input_dtype: Literal["float32", "uint8"] = setting(
        "float32", "input tensor type"
    )
    mean: tuple[float, float, float] = setting(
        (0.0, 0.0, 0.0), "subtracted per channel after scaling to [0, 1] (float32 input)"
    )
    std: tuple[float, float, float] = setting(
        (1.0, 1.0, 1.0), "divided per channel after the mean (float32 input)", gt=0.0
    )
    class_id: int = setting(
        1, "class id of 'pointing diver'", min=0
    )
    score_threshold: float = setting(
        0.5, "detections below this score are ignored", min=0.0, max=1.0
    )


@dataclass(frozen=True)
class PoseGateConfig:
    """Pointing recognised from the pose itself: a forearm held out from the body, steady."""

    min_extension: float = setting(
        0.8, "arm straightness |w − s| / (|e − s| + |w − e|) (1 = straight)", min=0.0, max=1.0
    )
    min_forearm: float = setting(15.0, "shortest forearm, px at 640×480 (a diver too far away)",
                                 min=0.0)
    min_away_from_body: float = setting(
        0.5, "wrist distance from the torso's centre line, in shoulder widths", min=0.0
    )
    max_angle_change: float = setting(
        0.35, "largest change of the pointing angle (rad) between frames to count as steady",
        gt=0.0, max=3.2,
    )


@dataclass(frozen=True)
class GateConfig:
    """The pointing gate: is a diver pointing? (IDLE → POINTING)."""

    type: Literal["pose", "ssd"] = setting(
        "pose", "pose: from the arm's pose (default); ssd: a pointing-diver detector model",
    )
    k: int = setting(3, "debounce: the gate opens when k of the last n frames say pointing", min=1)
    n: int = setting(5, "debounce window in frames", min=1)
    max_spread_deg: float = setting(
        20.0, "no object is chosen while the pointing direction over the last n frames spreads "
        "more than this (circular standard deviation, degrees): a point is read once held",
        gt=0.0, max=180.0,
    )
    pose: PoseGateConfig = field(default_factory=PoseGateConfig, metadata={"doc": "pose gate"})
    ssd: SsdGateConfig = field(default_factory=SsdGateConfig, metadata={"doc": "SSD gate"})
