"""One DIP step on one frame: pose → pointing arm → area of interest → object.

This is the unit that ``dipd replay``, ``dipd bench`` and the daemon share, so the numbers the
benchmark prints are the numbers the vehicle gets. Between the area and the object, every person
in the frame is found (its own ``persons`` timing) so that none can be the target. Each stage's
time is measured with a monotonic clock; a stage that cannot run says why in
``DipResult.note``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from dipd.config import Config, DipConfig
from dipd.geometry import AreaOfInterest, ArmChoice, area_of_interest, choose_arm
from dipd.perception.objects import ObjectFinder, Target
from dipd.perception.persons import Person, PersonDetector, PersonSource
from dipd.perception.pose import BlazePose, Pose


@dataclass
class DipResult:
    """What one frame gave; later stages are None when an earlier one found nothing."""

    pose: Pose | None = None
    arm: ArmChoice | None = None
    aoi: AreaOfInterest | None = None
    target: Target | None = None
    persons: list[Person] = field(default_factory=list)  # everyone found (objects.exclude_persons)
    # Whether elbow and wrist reach pose.min_arm_visibility. The area and target are computed
    # either way (replay and eval want them); the daemon acts only on visible arms.
    arm_visible: bool = False
    note: str = ""
    timings_ms: dict[str, float] = field(default_factory=dict)


def aoi_from_config(
    dip: DipConfig, elbow: object, wrist: object, frame_size: tuple[int, int]
) -> AreaOfInterest:
    """The area of interest with the configured shape and paper parameters."""
    return area_of_interest(
        elbow,
        wrist,
        frame_size=frame_size,
        shape=dip.shape,
        sf=dip.scale_factor,
        c=dip.half_width,
        eps=dip.apex_offset,
        reference_size=dip.reference_size,
    )


def held_elbow(elbow: object, wrist: object, direction: float | None) -> np.ndarray:
    """The elbow turned about the wrist so that the forearm points along ``direction`` (rad;
    None: as it is), its length kept: the forearm of a held point."""
    e = np.asarray(elbow, dtype=np.float64)
    if direction is None:
        return e
    w = np.asarray(wrist, dtype=np.float64)
    u = np.array([math.cos(direction), -math.sin(direction)])  # pointing_angle's convention
    return w - float(np.hypot(*(w - e))) * u


class DipPipeline:
    """Pose, geometry and object finding with the settings of one :class:`Config`."""

    def __init__(self, cfg: Config, *, static: bool = False, pose: BlazePose | None = None,
                 persons: PersonSource | None = None) -> None:
        self.cfg = cfg
        self.pose = pose or BlazePose(cfg.pose, static=static)
        self.objects = ObjectFinder(cfg.objects)
        detector = getattr(self.pose, "detector", None)
        if persons is None and detector is not None:
            persons = PersonDetector(detector, cfg.objects.person_min_score,
                                     cfg.objects.person_max_tiles)
        # None: nothing finds people here (a stand-in pose stage given none); then only the
        # diver's own skeleton is left out.
        self.persons = persons

    def reset(self) -> None:
        self.pose.reset()

    def step(self, frame_bgr: np.ndarray, t: float | None = None,
             direction: float | None = None) -> DipResult:
        """One frame. ``direction`` (rad, :func:`dipd.geometry.pointing_angle`'s convention):
        the held pointing direction; the area of interest then extends this frame's wrist along
        it rather than along this frame's forearm alone (None: this frame's)."""
        clock = time.perf_counter
        res = DipResult()
        t0 = clock()
        res.pose = self.pose.process(frame_bgr, t)
        t1 = clock()
        res.timings_ms["pose"] = (t1 - t0) * 1e3
        if res.pose is None:
            res.note = "no pose"
            res.timings_ms["total"] = res.timings_ms["pose"]
            return res
        dip = self.cfg.dip
        res.arm = choose_arm(
            res.pose.xy, res.pose.visibility, dip.arm, self.cfg.pose.min_arm_visibility
        )
        res.arm_visible = res.arm.visibility >= self.cfg.pose.min_arm_visibility
        h, w = frame_bgr.shape[:2]
        try:
            res.aoi = aoi_from_config(dip, held_elbow(res.arm.elbow, res.arm.wrist, direction),
                                      res.arm.wrist, (w, h))
        except ValueError as exc:
            res.note = f"no area of interest: {exc}"
        t2 = clock()
        res.timings_ms["aoi"] = (t2 - t1) * 1e3
        if res.aoi is not None and self.cfg.objects.exclude_persons and self.persons is not None:
            res.persons = self.persons.find(frame_bgr, res.aoi)
            t3 = clock()
            res.timings_ms["persons"] = (t3 - t2) * 1e3
            t2 = t3
        if res.aoi is not None:
            res.target = self.objects.find(frame_bgr, res.aoi, landmarks=res.pose.landmarks,
                                           persons=res.persons)
            if res.target is None:
                res.note = f"no {self.cfg.objects.method} candidate in the area of interest"
        if not res.arm_visible:
            res.note = "; ".join(filter(None, [
                f"{res.arm.side} elbow/wrist visibility {res.arm.visibility:.2f} below "
                f"{self.cfg.pose.min_arm_visibility:.2f}", res.note]))
        t4 = clock()
        res.timings_ms["object"] = (t4 - t2) * 1e3
        res.timings_ms["total"] = (t4 - t0) * 1e3
        return res
