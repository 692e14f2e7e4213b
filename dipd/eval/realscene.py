"""``dipd eval --real [DIR]``: does the object finder pick the object the diver points at?

Real photos of people with an extended forearm (``../shared/data/real/``, kept out of the
repository, and their mirror images), with real objects cut from licence-clean photos
(``tests/data/objects``, see its NOTICE) composited along the forearm at 2.5, 4 and 6 forearm
lengths from the wrist and 0, ±3 and ±6° off the forearm line, plus each photo with nothing
placed. The placement follows the arm MediaPipe 0.10.14 reports on each photo (``ARMS``), a
reference that does not depend on dipd; the selection runs on dipd's own pose of the clean
photo (static mode, the arm nearest the reference), as on the vehicle.

A pick is a *hit* when the chosen point lies on the object's mask or within 1.5 × its radius
(half its longest side) of the object's centre. A pick *on a person* lies on the pointing
person's segmentation (the landmark model's own output) or in a box drawn by eye around each
person in the photo (``PERSONS``: bystanders, a crowd); dipd's person detector is not its own
judge. Everything is seeded: the same command gives the same figures.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from tqdm import tqdm

from dipd.config import Config
from dipd.errors import InputError
from dipd.eval.dataset import _HeldPose
from dipd.geometry import ARM_LANDMARKS
from dipd.perception.blazepose import Roi
from dipd.perception.dip import DipPipeline, aoi_from_config
from dipd.perception.objects import ObjectFinder
from dipd.perception.persons import Person, PersonDetector
from dipd.perception.pose import NUM_BODY_LANDMARKS, BlazePose, Pose
from dipd.sources.files import read_image

REPO_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_PHOTOS = REPO_ROOT.parent / "shared" / "data" / "real"
OBJECTS_DIR = REPO_ROOT / "tests" / "data" / "objects"
DISTANCES = (2.5, 4.0, 6.0)  # forearm lengths from the wrist to the object's centre
ANGLES_DEG = (-6.0, -3.0, 0.0, 3.0, 6.0)  # off the forearm line
OBJECT_SIDE = (0.6, 1.0)  # the object's longest side, in forearm lengths (seeded uniform)
HIT_RADII = 1.5
MAX_ON_PERSON = 0.1  # a placement with more of its mask on the person is skipped
HAZE = 0.25  # the object's colour is pulled this far toward the local background (water, air)
SEED = 0


@dataclass(frozen=True)
class RealArm:
    """One forearm on one photo (the subject's own side, as MediaPipe names it)."""

    file: str
    side: str
    elbow: tuple[float, float]
    wrist: tuple[float, float]


# MediaPipe 0.10.14's static pose of each clean photo (tests/data/real_mediapipe, written by
# tools/parity.py; this block is what tools/real_arms.py prints), never dipd's own: a reference
# from dipd's pose would score dipd's pose against itself. The last three are a foreshortened
# forearm (a distant diver's), an arm pointing down and one pointing down-right.
ARMS = (
    RealArm("frisbee.jpg", "right", (285.7, 241.6), (331.3, 248.6)),
    RealArm("tennis_in_crowd.jpg", "left", (321.6, 113.7), (366.1, 115.7)),
    RealArm("ski.jpg", "right", (328.9, 145.3), (289.0, 172.7)),
    RealArm("diver_arms_out.jpg", "left", (183.5, 152.0), (137.9, 134.1)),
    RealArm("diver_arms_out.jpg", "right", (346.0, 174.3), (389.0, 161.9)),
    RealArm("frisbee.jpg", "left", (173.0, 224.6), (150.5, 233.6)),
    RealArm("tennis_in_crowd.jpg", "right", (245.1, 153.7), (259.6, 184.1)),
    RealArm("ski.jpg", "left", (553.0, 161.2), (579.8, 198.1)),
)

# The bystanders in each photo, boxed by eye (x0, y0, x1, y1 px); the person who points is the
# landmark model's segmentation. Together the truth for "picked a person".
PERSONS: dict[str, tuple[tuple[int, int, int, int], ...]] = {
    "tennis_in_crowd.jpg": ((0, 0, 175, 102), (170, 0, 513, 118)),  # the crowd, two blocks
    "ski.jpg": ((10, 235, 150, 420), (120, 235, 250, 415),  # the two seated spectators
                (250, 45, 365, 390),  # the standing man
                (535, 15, 668, 300), (600, 300, 665, 340), (600, 340, 685, 405)),  # in yellow
}


@dataclass
class Scene:
    """A photo (maybe mirrored) with its reference forearm and dipd's pose of it."""

    name: str
    image: np.ndarray
    elbow: np.ndarray
    wrist: np.ndarray
    pose: Pose | None = None
    side: str = "right"  # the arm of dipd's pose used (nearest the reference)
    pose_error: float | None = None  # worst of elbow/wrist vs the reference, in forearms
    person: np.ndarray | None = None  # bool, the landmark model's person segmentation
    persons: list[Person] = dataclasses.field(default_factory=list)  # dipd's detector's
    people: np.ndarray | None = None  # bool, every person (truth): PERSONS and ``person``


@dataclass(frozen=True)
class Case:
    """One composite: which scene, which object, where, and the object's truth."""

    scene: int
    kind: str  # object name, or "" for the empty photo
    distance: float
    angle_deg: float
    centre: tuple[float, float] = (0.0, 0.0)
    radius: float = 0.0
    image: np.ndarray | None = None
    mask: np.ndarray | None = None


def load_objects(folder: Path = OBJECTS_DIR) -> dict[str, np.ndarray]:
    """The BGRA cutouts (alpha = mask), by name."""
    paths = sorted(folder.glob("*.png"))
    if not paths:
        raise InputError(f"{folder}: no object cutouts (*.png with alpha)")
    out = {}
    for p in paths:
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if img is None or img.ndim != 3 or img.shape[2] != 4:
            raise InputError(f"{p}: not a BGRA PNG (the alpha channel is the object's mask)")
        out[p.stem] = img
    return out


def _mirrored_arm(arm: RealArm, width: int) -> tuple[np.ndarray, np.ndarray]:
    """The arm's elbow and wrist on the photo mirrored left to right."""
    flip = np.array([-1.0, 1.0])
    return (np.array(arm.elbow) * flip + (width - 1, 0),
            np.array(arm.wrist) * flip + (width - 1, 0))


def load_scenes(folder: Path, *, mirror: bool = True,
                arms: tuple[RealArm, ...] | None = None) -> list[Scene]:
    """Each reference arm on its photo, and on the photo's mirror image when ``mirror``."""
    if not folder.is_dir():
        raise InputError(f"{folder}: no such folder of real photos (../shared/data/real "
                         "beside the repository; see its README)")
    scenes = []
    photos: dict[str, tuple[np.ndarray, np.ndarray]] = {}  # file: (photo, mirror image)
    for arm in arms or ARMS:
        if arm.file not in photos:  # one array per photo: its pose is then computed once
            img = read_image(folder / arm.file)
            photos[arm.file] = (img, img[:, ::-1].copy())
        img, flipped = photos[arm.file]
        stem = Path(arm.file).stem
        people = np.zeros(img.shape[:2], bool)
        for x0, y0, x1, y1 in PERSONS.get(arm.file, ()):
            people[y0:y1, x0:x1] = True
        scenes.append(Scene(f"{stem}:{arm.side}", img, np.array(arm.elbow, float),
                            np.array(arm.wrist, float), people=people))
        if mirror:
            e, w = _mirrored_arm(arm, img.shape[1])
            scenes.append(Scene(f"{stem}:{arm.side}:mirrored", flipped, e, w,
                                people=people[:, ::-1].copy()))
    return scenes


def attach_persons(scenes: list[Scene], cfg: Config, detector: PersonDetector) -> None:
    """dipd's person detections on each clean photo, tiled over the scene's own area of
    interest (as the daemon runs it), and the truth of where people are."""
    for s in scenes:
        h, w = s.image.shape[:2]
        s.persons = detector.find(s.image, aoi_from_config(cfg.dip, s.elbow, s.wrist, (w, h)))
        if s.person is not None:
            s.people = s.person if s.people is None else s.people | s.person


class _HeldPersons:
    """A person source that returns the scene's detections (one run feeds every variant)."""

    def __init__(self) -> None:
        self.current: list[Person] = []

    def find(self, frame_bgr: np.ndarray, aoi: object = None) -> list[Person]:
        return self.current


def on_people(scene: Scene, point: tuple[float, float] | None) -> bool:
    """Whether a pick lies on a person (the truth: PERSONS and the pointing person's mask)."""
    if point is None or scene.people is None:
        return False
    x, y = round(point[0]), round(point[1])
    h, w = scene.people.shape
    return 0 <= x < w and 0 <= y < h and bool(scene.people[y, x])


def attach_poses(scenes: list[Scene], model: BlazePose, *, reference_arm: bool = True) -> None:
    """dipd's own static pose per photo; the arm used is the one nearest the reference.

    ``reference_arm``: that arm's elbow and wrist are replaced by the reference ones, so the
    figures measure the selection and not the pose; the rest of the body (for leaving the diver
    out of the search) stays dipd's. Without a pose the reference arm alone is used.
    """
    cache: dict[int, tuple[Pose | None, np.ndarray | None]] = {}  # by photo (load_scenes)
    for s in scenes:
        forearm = float(np.hypot(*(s.wrist - s.elbow)))
        key = id(s.image)
        if key not in cache:
            model.reset()
            found = model.process(s.image)
            cache[key] = (found, None if found is None else person_mask(model, s.image, found))
        pose, s.person = cache[key]
        if pose is not None:
            errs = {}
            for side, (_sh, e, w) in ARM_LANDMARKS.items():
                errs[side] = max(float(np.hypot(*(pose.xy[e] - s.elbow))),
                                 float(np.hypot(*(pose.xy[w] - s.wrist)))) / forearm
            s.side = min(errs, key=errs.__getitem__)
            s.pose_error = round(errs[s.side], 3)
        if not reference_arm:
            s.pose = pose
            continue
        lm = pose.landmarks.copy() if pose is not None else np.zeros((NUM_BODY_LANDMARKS, 5))
        _sh, e, w = ARM_LANDMARKS[s.side]
        lm[e, :2], lm[w, :2], lm[[e, w], 3:] = s.elbow, s.wrist, 1.0
        roi = pose.roi if pose is not None else Roi(float(s.wrist[0]), float(s.wrist[1]), 1.0, 0.0)
        s.pose = Pose(lm, 1.0, roi, None)


def person_mask(model: BlazePose, image: np.ndarray, pose: Pose) -> np.ndarray:
    """The landmark model's own person segmentation (its ``segmentation`` output, which dipd's
    pose stage does not use), in image pixels: where an object cannot be in front of the diver."""
    seg = model.landmarker.segmentation(image, pose.roi).astype(np.float32)
    h, w = image.shape[:2]
    full = cv2.warpAffine(seg, pose.roi.crop_to_image(seg.shape[0]), (w, h),
                          flags=cv2.INTER_LINEAR, borderValue=-100.0)
    return full > 0.0  # logit 0: probability 0.5


def _place(photo: np.ndarray, obj: np.ndarray, centre: np.ndarray, side: float
           ) -> tuple[np.ndarray, np.ndarray] | None:
    """``obj`` scaled to a longest side of ``side`` px, alpha-blended at ``centre``; None if it
    would leave the frame. Returns (image, mask)."""
    h, w = obj.shape[:2]
    f = side / max(h, w)
    ow, oh = max(2, round(w * f)), max(2, round(h * f))
    small = cv2.resize(obj, (ow, oh), interpolation=cv2.INTER_AREA if f < 1 else cv2.INTER_LINEAR)
    x0, y0 = round(centre[0] - ow / 2.0), round(centre[1] - oh / 2.0)
    H, W = photo.shape[:2]
    if x0 < 0 or y0 < 0 or x0 + ow > W or y0 + oh > H:
        return None
    alpha = cv2.GaussianBlur(small[..., 3].astype(np.float32) / 255.0, (3, 3), 0)[..., None]
    roi = photo[y0:y0 + oh, x0:x0 + ow].astype(np.float32)
    ring = photo[max(0, y0 - oh // 2):y0 + oh + oh // 2, max(0, x0 - ow // 2):x0 + ow + ow // 2]
    bg = ring.reshape(-1, 3).astype(np.float32).mean(axis=0)
    colour = small[..., :3].astype(np.float32) * (1.0 - HAZE) + bg * HAZE
    out = photo.copy()
    out[y0:y0 + oh, x0:x0 + ow] = np.clip(colour * alpha + roi * (1.0 - alpha), 0, 255
                                          ).astype(np.uint8)
    mask = np.zeros((H, W), bool)
    mask[y0:y0 + oh, x0:x0 + ow] = small[..., 3] >= 128
    return out, mask


def build_cases(scenes: list[Scene], objects: dict[str, np.ndarray], *, seed: int = SEED,
                distances: tuple[float, ...] = DISTANCES,
                angles: tuple[float, ...] = ANGLES_DEG) -> tuple[list[Case], int, int]:
    """Every scene × object × distance × angle that fits in the frame and does not cover a
    person (an object cannot be in front of the diver who points at it, and one in front of a
    bystander is one dipd must decline), then the empty photos.

    Returns (cases, placements skipped for leaving the frame, skipped for covering a person).
    """
    rng = np.random.default_rng(seed)
    cases, skipped, on_person = [], 0, 0
    for i, s in enumerate(scenes):
        d = s.wrist - s.elbow
        forearm = float(np.hypot(*d))
        base = math.atan2(d[1], d[0])
        for kind, obj in objects.items():
            for k in distances:
                for a in angles:
                    side = forearm * float(rng.uniform(*OBJECT_SIDE))
                    t = base + math.radians(a)
                    centre = s.wrist + k * forearm * np.array([math.cos(t), math.sin(t)])
                    placed = _place(s.image, obj, centre, side)
                    if placed is None:
                        skipped += 1
                        continue
                    img, mask = placed
                    truth = s.people if s.people is not None else s.person
                    if truth is not None and truth[mask].mean() > MAX_ON_PERSON:
                        on_person += 1
                        continue
                    ys, xs = np.nonzero(mask)
                    c = ((xs.min() + xs.max()) / 2.0, (ys.min() + ys.max()) / 2.0)
                    r = max(xs.max() - xs.min() + 1, ys.max() - ys.min() + 1) / 2.0
                    cases.append(Case(i, kind, k, a, c, float(r), img, mask))
        cases.append(Case(i, "", 0.0, 0.0, image=s.image))
    return cases, skipped, on_person


def is_hit(case: Case, point: tuple[float, float] | None) -> bool:
    """On the object's mask, or within ``HIT_RADII`` × its radius of its centre."""
    if point is None or case.mask is None:
        return False
    x, y = point
    xi, yi = round(x), round(y)
    h, w = case.mask.shape
    if 0 <= xi < w and 0 <= yi < h and case.mask[yi, xi]:
        return True
    return math.dist((x, y), case.centre) <= HIT_RADII * case.radius


Variant = tuple[str, Callable[[Config], Config]]


def _objects(**kw: Any) -> Callable[[Config], Config]:
    return lambda c: dataclasses.replace(c, objects=dataclasses.replace(c.objects, **kw))


def _paper_sift(c: Config) -> Config:
    return dataclasses.replace(c, dip=dataclasses.replace(c.dip, shape="paper"),
                               objects=dataclasses.replace(c.objects, method="sift"))


def default_variants() -> list[Variant]:
    """The configured selection first, then the paper's rules and the ideas measured against it
    (each ``pointed`` row names its factors: the configured ones are not inherited)."""
    plain = {"method": "pointed", "distance_prior": False, "contrast": False,
             "nearest_share": 1.0, "colour_features": False}
    return [
        ("configured", lambda c: c),
        ("configured without the person rule", _objects(exclude_persons=False)),
        ("configured, grey features only", _objects(colour_features=False)),
        # Without the person rule, which would leave the body out of these too:
        ("pointed: single keypoints × prior", _objects(**plain, candidates="keypoints",
                                                      exclude_body=False, exclude_persons=False)),
        ("pointed: clusters, no prior", _objects(**plain, pointing_prior=False,
                                                 exclude_body=False, exclude_persons=False)),
        ("pointed: clusters × prior", _objects(**plain, exclude_body=False,
                                               exclude_persons=False)),
        # The default before ÷ distance, × contrast and the first along the line, but with
        # today's person rule and hand's reach (objects.hand_reach), which it did not have.
        ("pointed: ... the old default + person rule",
         _objects(**plain, exclude_body=True)),
        ("pointed: ... radius 0.5", _objects(**plain, cluster_radius=0.5)),
        ("pointed: ... ÷ distance only", _objects(**{**plain, "distance_prior": True})),
        ("pointed: ... × colour contrast only", _objects(**{**plain, "contrast": True})),
        ("configured, haze-normalised features", _objects(haze_normalise=True)),
        ("configured, the best wins (nearest_share 1)", _objects(nearest_share=1.0)),
        ("configured, nearest_share 0.5", _objects(nearest_share=0.5)),
        ("configured, nearest_share 0.25", _objects(nearest_share=0.25)),
        ("... the best wins, contrast radius 0.6", _objects(nearest_share=1.0,
                                                           contrast_radius=0.6)),
        ("paper triangle + strongest SIFT", _paper_sift),
        ("strongest SIFT", _objects(method="sift")),
        ("Canny centroid (longest)", _objects(method="canny")),
    ]


def _decline_sweep(r: list[dict[str, Any]], placed: list[int], empty: list[int]
                   ) -> list[dict[str, Any]]:
    """What a ``min_score`` would do: thresholds at quantiles of the picks' scores on the
    empty photos, with the hit rate left and the empty photos then declined."""
    empty_scores = [r[i]["score"] for i in empty if r[i]["score"] is not None]
    out = []
    for q in (0.0, 0.25, 0.5, 0.75, 1.0):
        t = float(np.quantile(empty_scores, q)) if empty_scores else 0.0
        keep = [r[i]["hit"] and r[i]["score"] is not None and r[i]["score"] > t for i in placed]
        declined = [r[i]["score"] is None or r[i]["score"] <= t for i in empty]
        out.append({"quantile": q, "min_score": round(t, 5), "hit": _rate(keep),
                    "empty_declined": _rate(declined)})
    return out


def _rate(hits: list[bool]) -> dict[str, Any]:
    return {"n": int(sum(hits)), "of": len(hits),
            "rate": round(sum(hits) / len(hits), 4) if hits else None}


@dataclass
class Composites:
    """What every measurement on the real photos starts from: the cut-out objects, the photos
    with their arms, poses and people, and the composites placed on them."""

    objects: dict[str, np.ndarray]
    scenes: list[Scene]
    cases: list[Case]
    skipped_off_frame: int
    skipped_on_person: int


def load_composites(cfg: Config, photos: Path = DEFAULT_PHOTOS, *, objects_dir: Path = OBJECTS_DIR,
                    model_pose: bool = False, mirror: bool = True,
                    arms: tuple[RealArm, ...] | None = None,
                    kinds: tuple[str, ...] | None = None, seed: int = SEED) -> Composites:
    """The objects (only ``kinds``, if given), the photos (``mirror``: and their mirror
    images) with dipd's static pose (``model_pose``: its arm too, else the reference arm) and
    person search, and the seeded composites (``build_cases``)."""
    objects = load_objects(objects_dir)
    if kinds:
        missing = sorted(set(kinds) - set(objects))
        if missing:
            raise InputError(f"{objects_dir}: no object named {', '.join(missing)} "
                             f"(have {', '.join(objects)})")
        objects = {k: v for k, v in objects.items() if k in kinds}
    scenes = load_scenes(photos, mirror=mirror, arms=arms or ARMS)
    model = BlazePose(cfg.pose, static=True)
    attach_poses(scenes, model, reference_arm=not model_pose)
    attach_persons(scenes, cfg, PersonDetector(model.detector, cfg.objects.person_min_score,
                                               cfg.objects.person_max_tiles))
    cases, skipped, on_person = build_cases(scenes, objects, seed=seed)
    return Composites(objects, scenes, cases, skipped, on_person)


def run_real_eval(cfg: Config, photos: Path = DEFAULT_PHOTOS, *,
                  objects_dir: Path = OBJECTS_DIR, model_pose: bool = False, mirror: bool = True,
                  arms: tuple[RealArm, ...] | None = None, kinds: tuple[str, ...] | None = None,
                  variants: list[Variant] | None = None, seed: int = SEED,
                  progress: bool = True,
                  finder_for: Callable[[str, Config, list[Scene]], ObjectFinder] | None = None,
                  ) -> dict[str, Any]:
    """Every variant on every composite; returns the JSON-ready report (docs/eval.md).

    ``finder_for(name, cfg, scenes)``: the object finder of the variant called ``name`` in
    place of dipd's own (tools/selection_ideas.py measures its ideas through it).
    """
    t_start = time.perf_counter()
    c = load_composites(cfg, photos, objects_dir=objects_dir, model_pose=model_pose,
                        mirror=mirror, arms=arms, kinds=kinds, seed=seed)
    objects, scenes, cases = c.objects, c.scenes, c.cases
    variants = variants or default_variants()
    held = _HeldPose()
    held_persons = _HeldPersons()
    pipes = [(name, DipPipeline(make(cfg), pose=held, persons=held_persons))  # type: ignore[arg-type]
             for name, make in variants]
    if finder_for is not None:
        for name, pipe in pipes:
            pipe.objects = finder_for(name, pipe.cfg, scenes)
    per: dict[str, list[dict[str, Any]]] = {name: [] for name, _ in pipes}
    object_ms: dict[str, list[float]] = {name: [] for name, _ in pipes}
    for case in tqdm(cases, desc="dipd eval --real", unit="case", disable=not progress,
                     leave=False):
        s = scenes[case.scene]
        held.current = s.pose
        held_persons.current = s.persons
        assert case.image is not None
        for name, pipe in pipes:
            if pipe.cfg.dip.arm != s.side:
                pipe.cfg = dataclasses.replace(pipe.cfg, dip=dataclasses.replace(
                    pipe.cfg.dip, arm=s.side))  # type: ignore[arg-type]
            res = pipe.step(case.image)
            t = res.target
            point = None if t is None else (float(t.point[0]), float(t.point[1]))
            object_ms[name].append(res.timings_ms.get("object", 0.0))
            per[name].append({"picked": point is not None, "point": point,
                              "hit": is_hit(case, point), "person": on_people(s, point),
                              "score": None if t is None else float(t.score)})
    placed = [i for i, c in enumerate(cases) if c.kind]
    empty = [i for i, c in enumerate(cases) if not c.kind]
    methods = []
    for name, pipe in pipes:
        r = per[name]
        empty_pick = {cases[i].scene: r[i]["point"] for i in empty}

        def same_as_empty(i: int, r: list[dict[str, Any]] = r,
                          empty_pick: dict[int, Any] = empty_pick) -> bool:
            """A miss that picks what the photo alone gives: a real thing on the line."""
            p, q = r[i]["point"], empty_pick[cases[i].scene]
            return p is not None and q is not None and math.dist(p, q) <= cases[i].radius
        m: dict[str, Any] = {
            "name": name, "method": pipe.cfg.objects.method, "shape": pipe.cfg.dip.shape,
            "hit": _rate([r[i]["hit"] for i in placed]),
            "by_distance": {f"{k:g}": _rate([r[i]["hit"] for i in placed
                                            if cases[i].distance == k]) for k in DISTANCES},
            "by_angle": {f"{a:+g}": _rate([r[i]["hit"] for i in placed
                                          if cases[i].angle_deg == a]) for a in ANGLES_DEG},
            "by_object": {k: _rate([r[i]["hit"] for i in placed if cases[i].kind == k])
                          for k in objects},
            "by_scene": {s.name: _rate([r[i]["hit"] for i in placed if cases[i].scene == j])
                         for j, s in enumerate(scenes)},
            "placed_declined": _rate([not r[i]["picked"] for i in placed]),
            "misses_at_photo_pick": _rate([same_as_empty(i) for i in placed
                                           if not r[i]["hit"]]),
            "empty_declined": _rate([not r[i]["picked"] for i in empty]),
            "picked_person": _rate([r[i]["person"] for i in range(len(cases))]),
            "picked_person_by_scene": {
                s.name: _rate([r[i]["person"] for i, c in enumerate(cases) if c.scene == j])
                for j, s in enumerate(scenes)},
            "object_ms_median": round(float(np.median(object_ms[name])), 2),
            "decline_sweep": _decline_sweep(r, placed, empty),
        }
        methods.append(m)
    return {
        "photos": str(photos), "objects": sorted(objects), "seed": seed, "mirror": mirror,
        "pose_source": "dipd pose (static)" if model_pose else
                       "reference arm, dipd's pose for the body",
        "scenes": [{"name": s.name, "arm": s.side, "pose_found": s.pose is not None,
                    "pose_error_forearms": s.pose_error} for s in scenes],
        "cases": len(placed), "empty": len(empty), "skipped_off_frame": c.skipped_off_frame,
        "skipped_on_person": c.skipped_on_person,
        "distances": list(DISTANCES), "angles_deg": list(ANGLES_DEG),
        "methods": methods, "seconds": round(time.perf_counter() - t_start, 2),
    }


def _cell(r: dict[str, Any]) -> str:
    return "–" if not r["of"] else f"{100 * r['rate']:.1f} %"


def format_real(rep: dict[str, Any]) -> str:
    """One table of hit rates (overall, by distance, by angle), one of declines."""
    lines = [
        f"dipd eval --real: {rep['photos']} ({len(rep['scenes'])} arms on real photos"
        f"{', with mirror images' if rep['mirror'] else ''}; objects {', '.join(rep['objects'])};"
        f" {rep['cases']} placements ({rep['skipped_off_frame']} off the frame and "
        f"{rep['skipped_on_person']} over the person skipped), "
        f"{rep['empty']} empty photos; pose: {rep['pose_source']}; seed {rep['seed']}; "
        f"{rep['seconds']:.1f} s)",
        "",
    ]
    dist = [f"{k:g}" for k in rep["distances"]]
    ang = [f"{a:+g}" for a in rep["angles_deg"]]
    head = f"{'method':<44}{'hit':>8}" + "".join(f"{'d=' + d:>8}" for d in dist) + \
        "".join(f"{a + '°':>8}" for a in ang) + f"{'empty: declined':>17}{'person':>8}" + \
        f"{'ms':>7}"
    lines.append(head)
    for m in rep["methods"]:
        lines.append(
            f"{m['name'][:43]:<44}{_cell(m['hit']):>8}"
            + "".join(f"{_cell(m['by_distance'][d]):>8}" for d in dist)
            + "".join(f"{_cell(m['by_angle'][a]):>8}" for a in ang)
            + f"{m['empty_declined']['n']:>11}/{m['empty_declined']['of']:<5}"
            + f"{m['picked_person']['n']:>8}" + f"{m['object_ms_median']:>7.1f}")
    lines += ["(hit: the pick on the object or within 1.5 × its radius; d: forearm lengths from "
              "the wrist; °: off the forearm; person: picks on a person, of all "
              f"{rep['cases'] + rep['empty']} cases, target 0; ms: median object-stage time)",
              ""]
    first = rep["methods"][0]
    mp = first["misses_at_photo_pick"]
    lines.append(f"{first['name']}: {mp['n']} of {mp['of']} misses pick what the photo alone "
                 "gives (a real thing on the line, the same pick as with nothing placed)")
    lines.append(f"{first['name']}: declining below a score (quantiles of the empty photos' "
                 "picks): " + "; ".join(
                     f"min_score {d['min_score']:.4g}: hit {_cell(d['hit'])}, empty declined "
                     f"{d['empty_declined']['n']}/{d['empty_declined']['of']}"
                     for d in first["decline_sweep"]))
    lines.append(f"{first['name']}: by object " + ", ".join(
        f"{k} {_cell(v)}" for k, v in first["by_object"].items()))
    lines.append(f"{first['name']}: by scene " + ", ".join(
        f"{k} {_cell(v)}" for k, v in first["by_scene"].items()))
    lines.append(f"{first['name']}: picks on a person by scene " + ", ".join(
        f"{k} {v['n']}/{v['of']}" for k, v in first["picked_person_by_scene"].items()
        if v["n"]))
    poses = ", ".join(f"{s['name']} {s['arm']} {s['pose_error_forearms']}"
                      if s["pose_found"] else f"{s['name']} no pose" for s in rep["scenes"])
    lines.append(f"pose arm used and its worst joint vs the reference (forearms): {poses}")
    return "\n".join(lines)
