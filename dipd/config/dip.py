"""``dip``: the paper's pointing geometry (forearm extension, area-of-interest triangle)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from dipd.config.base import setting


@dataclass(frozen=True)
class DipConfig:
    """The paper's pointing geometry; lengths are pixels at 640×480 and scale with the frame."""

    arm: Literal["right", "left", "auto"] = setting(
        "right",
        "pointing arm: the diver's own right (the paper's assumption), left, or auto (the more "
        "extended and more visible arm)",
    )
    shape: Literal["paper", "perpendicular"] = setting(
        "perpendicular",
        "area-of-interest triangle: perpendicular (base at right angles to the forearm, never "
        "collapses; holds the object in 85 % of simulated scenes against 70 %, docs/eval.md) "
        "or paper (the paper's vertical base)",
    )
    scale_factor: float = setting(
        10.0, "sf: forearm extension ext = w + sf·(w − e)", gt=0.0, max=100.0
    )
    half_width: float = setting(100.0, "c: half the triangle's base, px at 640×480", gt=0.0)
    apex_offset: float = setting(5.0, "εp: apex offset from the wrist, px at 640×480", min=0.0)
    reference_size: tuple[int, int] = setting(
        (640, 480), "frame size (width, height) at which the pixel lengths above are given", gt=0
    )
