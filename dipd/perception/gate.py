"""The pointing gate: is a diver pointing in this frame? (the IDLE → POINTING trigger).

Two gates share one interface, :class:`PointingGate`: :class:`PoseGate` judges the arm from
BlazePose landmarks (the default, needs no extra model) and :class:`SsdGate` runs a user's
pointing-diver SSD in ONNX (the paper's own detector is not public).

A gate answers for *one frame*; debouncing is the caller's, with a :class:`Debouncer` (k of the
last n frames).  Keeping the two apart lets the pure state machine own the window (and reset it
on entering IDLE) while the gate stays a per-frame judgement that tests can check frame by
frame.  The pose gate keeps one piece of state, the previous frame's pointing angle, because
"held steady" is a property of consecutive frames.
"""

from __future__ import annotations

import abc
import dataclasses
import logging
import math
import re
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from dipd.config import Config, GateConfig, RuntimeConfig, SsdGateConfig
from dipd.errors import ModelError
from dipd.geometry import (
    LEFT_SHOULDER,
    RIGHT_SHOULDER,
    ArmMode,
    angle_difference,
    choose_arm,
    pixel_scale,
    pointing_angle,
)
from dipd.perception.models import OnnxModel
from dipd.perception.pose import Pose

log = logging.getLogger(__name__)

LEFT_HIP, RIGHT_HIP = 23, 24

# A hanging arm's wrist sits about half a shoulder width from the centre line, as far out as a
# pointing wrist may be, so distance alone cannot tell them apart: the forearm must also head
# away from the body axis by at least this sine (≈ 20°).  Not in the config yet.
MIN_OUTWARD = math.sin(math.radians(20.0))

Box = tuple[int, int, int, int]  # x, y, w, h in frame pixels


@dataclass(frozen=True)
class GateReading:
    """One frame's answer: ``pointing`` is this frame only; debounce it with :class:`Debouncer`.

    ``score`` is for logs and telemetry (pose: elbow/wrist visibility × arm extension; SSD: the
    best detection score of the pointing class); the decision is ``pointing``.
    """

    pointing: bool
    score: float
    reason: str
    t: float
    box: Box | None = None  # the detected diver (SSD gate only)


class Debouncer:
    """Open when at least ``k`` of the last ``n`` frames said pointing.

    Frames seen before the window fills count as they come, so the gate can open after ``k``
    frames rather than waiting for ``n``.
    """

    def __init__(self, k: int, n: int) -> None:
        if not 1 <= k <= n:
            raise ValueError(f"debounce needs 1 <= k <= n, got k={k}, n={n}")
        self.k, self.n = k, n
        self._window: deque[bool] = deque(maxlen=n)

    @classmethod
    def from_config(cls, cfg: GateConfig) -> Debouncer:
        return cls(cfg.k, cfg.n)

    def update(self, pointing: bool) -> bool:
        """Add this frame's answer; return whether the gate is open now."""
        self._window.append(bool(pointing))
        return self.open

    @property
    def count(self) -> int:
        """Pointing frames in the window."""
        return sum(self._window)

    @property
    def open(self) -> bool:
        return self.count >= self.k

    def reset(self) -> None:
        self._window.clear()

    def hold_open(self) -> None:
        """A full window of pointing frames: open now, closed only after n − k + 1 frames
        that do not point (after a mission: the gesture that started it must end first)."""
        self._window.clear()
        self._window.extend([True] * self.n)


class PointingHold:
    """The pointing direction over the last ``n`` frames: its mean and its spread.

    A point is read once it has held still (pointing systems buffer the ray and commit when its
    spread falls under a bound; Nickel & Stiefelhagen 2003 detect the hold phase first): the
    daemon chooses no object while :attr:`spread_deg` exceeds ``gate.max_spread_deg``.
    """

    def __init__(self, n: int) -> None:
        self._angles: deque[float] = deque(maxlen=n)

    def add(self, angle: float) -> None:
        self._angles.append(float(angle))

    def reset(self) -> None:
        self._angles.clear()

    def __len__(self) -> int:
        return len(self._angles)

    @property
    def mean(self) -> float | None:
        """The circular mean (rad), or None before the first frame."""
        if not self._angles:
            return None
        a = np.array(self._angles)
        return float(math.atan2(np.sin(a).mean(), np.cos(a).mean()))

    @property
    def spread_deg(self) -> float:
        """Circular standard deviation, degrees (0 for fewer than two frames)."""
        if len(self._angles) < 2:
            return 0.0
        a = np.array(self._angles)
        r = min(float(np.hypot(np.sin(a).mean(), np.cos(a).mean())), 1.0)
        return math.degrees(math.sqrt(-2.0 * math.log(max(r, 1e-12))))


class PointingGate(abc.ABC):
    """Per-frame pointing detector; implementations may keep state between frames."""

    @abc.abstractmethod
    def observe(self, frame_bgr: np.ndarray, pose: Pose | None, t: float) -> GateReading:
        """Judge one frame (``pose`` is this frame's, or None when none was found)."""

    def reset(self) -> None:  # noqa: B027 - stateless gates need nothing
        """Forget state carried between frames (call on entering IDLE)."""


# --------------------------------------------------------------------------------------------
# Pose gate
# --------------------------------------------------------------------------------------------


class PoseGate(PointingGate):
    """Pointing from the pose: a visible, straight, long-enough forearm out from the body, steady.

    Checks, in order (the reason names the first that fails): elbow and wrist visibility, forearm
    length (scaled with the frame), arm straightness, the wrist's distance from the torso's
    centre line in shoulder widths plus a forearm heading away from that line, and a pointing
    angle within ``max_angle_change`` of the previous frame's.  The first frame of a sighting
    has nothing to compare with, so it is "not steady yet": a single-frame flick never counts.

    The body checks need both shoulders; when they are not visible the frame is not pointing
    unless ``min_away_from_body`` is 0 (then those checks are skipped).
    """

    def __init__(self, cfg: GateConfig, min_visibility: float, arm: ArmMode = "right") -> None:
        self.cfg = cfg.pose
        self.min_visibility = min_visibility
        self.arm: ArmMode = arm
        self._prev_angle: float | None = None

    def reset(self) -> None:
        self._prev_angle = None

    def observe(self, frame_bgr: np.ndarray, pose: Pose | None, t: float) -> GateReading:
        if pose is None:
            self._prev_angle = None
            return GateReading(False, 0.0, "no pose", t)
        height, width = frame_bgr.shape[:2]
        xy = np.asarray(pose.landmarks[:, :2], dtype=np.float64)
        vis = np.asarray(pose.landmarks[:, 3], dtype=np.float64)
        arm = choose_arm(xy, vis, self.arm, self.min_visibility)
        score = float(arm.visibility * arm.extension)

        def no(reason: str) -> GateReading:
            return GateReading(False, score, reason, t)

        if not arm.visibility >= self.min_visibility:
            self._prev_angle = None
            return no(
                f"{arm.side} arm not visible: elbow/wrist visibility {arm.visibility:.2f} < "
                f"{self.min_visibility:.2f}"
            )
        forearm = float(np.hypot(*(arm.wrist - arm.elbow)))
        if not (math.isfinite(forearm) and forearm > 0.0):
            self._prev_angle = None
            return no(f"{arm.side} elbow and wrist coincide: no pointing direction")
        angle = pointing_angle(arm.elbow, arm.wrist)
        prev, self._prev_angle = self._prev_angle, angle
        cfg = self.cfg
        min_forearm = cfg.min_forearm * pixel_scale(width, height)
        if forearm < min_forearm:
            return no(f"forearm {forearm:.0f} px < {min_forearm:.0f} px (diver too far away)")
        if arm.extension < cfg.min_extension:
            return no(f"arm bent: extension {arm.extension:.2f} < {cfg.min_extension:.2f}")
        if cfg.min_away_from_body > 0.0:
            body = self._away_from_body(xy, vis, arm.elbow, arm.wrist)
            if isinstance(body, str):
                return no(body)
        if prev is None:
            return no("not steady yet: no previous frame to compare the angle with")
        change = angle_difference(angle, prev)
        if change > cfg.max_angle_change:
            return no(f"not steady: angle changed {change:.2f} rad > {cfg.max_angle_change:.2f}")
        return GateReading(True, score, f"pointing: {arm.side} arm at {angle:.2f} rad", t)

    def _away_from_body(
        self, xy: np.ndarray, vis: np.ndarray, elbow: np.ndarray, wrist: np.ndarray
    ) -> str | None:
        """None when the wrist is out from the torso; otherwise why not."""
        need = self.cfg.min_away_from_body
        if min(vis[LEFT_SHOULDER], vis[RIGHT_SHOULDER]) < self.min_visibility:
            return (
                "shoulders not visible: cannot tell the arm from the body "
                "(gate.pose.min_away_from_body: 0 skips this check)"
            )
        ls, rs = xy[LEFT_SHOULDER], xy[RIGHT_SHOULDER]
        top = (ls + rs) / 2.0
        shoulder_width = float(np.hypot(*(rs - ls)))
        unit = shoulder_width
        axis: np.ndarray | None = None
        if min(vis[LEFT_HIP], vis[RIGHT_HIP]) >= self.min_visibility:
            hips = (xy[LEFT_HIP] + xy[RIGHT_HIP]) / 2.0
            torso = float(np.hypot(*(hips - top)))
            if torso > 1.0:
                axis = (hips - top) / torso
                # A diver seen side-on has nearly coincident shoulders; half the torso length
                # keeps "shoulder widths" from blowing up then.
                unit = max(shoulder_width, 0.5 * torso)
        if axis is None:  # no hips: the torso runs at right angles to the shoulders
            if shoulder_width <= 1.0:
                return "shoulders coincide and hips not visible: cannot find the body's axis"
            axis = np.array([-(rs - ls)[1], (rs - ls)[0]]) / shoulder_width
        if unit <= 1.0:
            return "body too small to judge the arm against"

        def offset(p: np.ndarray) -> float:  # distance from the centre line, px
            d = p - top
            return abs(float(axis[0] * d[1] - axis[1] * d[0]))

        away = offset(wrist) / unit
        if away < need:
            return f"wrist {away:.2f} shoulder widths from the body's centre line < {need:.2f}"
        outward = (offset(wrist) - offset(elbow)) / float(np.hypot(*(wrist - elbow)))
        if outward < MIN_OUTWARD:
            return (
                f"forearm runs along the body (heads out by {outward:.2f} < {MIN_OUTWARD:.2f}, "
                "the sine of its angle to the body axis)"
            )
        return None


# --------------------------------------------------------------------------------------------
# SSD gate
# --------------------------------------------------------------------------------------------

_ROLE_NAMES = {
    "tf": {
        "detection_boxes": "boxes",
        "detection_scores": "scores",
        "detection_classes": "classes",
        "num_detections": "num",
    },
    "torchvision": {"boxes": "boxes", "scores": "scores", "labels": "classes"},
}


@dataclass(frozen=True)
class _Outputs:
    """Which model output plays which role, and how it was worked out."""

    boxes: int
    scores: int
    classes: int
    num: int | None
    how: str


def _plain_name(name: str) -> str:
    """``'StatefulPartitionedCall/detection_boxes:0'`` → ``'detection_boxes'``."""
    return re.sub(r":\d+$", "", name).rsplit("/", 1)[-1].lower()


def _per_detection(a: np.ndarray, cols: int | None) -> np.ndarray | None:
    """``a`` as (N, cols) or (N,), dropping a leading batch of one; None if it is neither."""
    want = 1 if cols is None else 2
    if a.ndim == want + 1 and a.shape[0] == 1:
        a = a[0]
    if a.ndim != want or (cols is not None and a.shape[1] != cols):
        return None
    return a


def _is_count(a: np.ndarray) -> bool:
    return a.size == 1 and a.ndim <= 2


def _identify(
    names: list[str], arrays: list[np.ndarray], layout: str
) -> tuple[_Outputs | None, str]:
    """Map outputs to roles for ``layout``, by name when the names match, else by shape.

    Returns the mapping, or None and why not.
    """
    known = _ROLE_NAMES[layout]
    by_name: dict[str, int] = {}
    for i, n in enumerate(names):
        role = known.get(_plain_name(n))
        if role is not None and role not in by_name:
            by_name[role] = i
    other = "torchvision" if layout == "tf" else "tf"
    named_other = {_ROLE_NAMES[other].get(_plain_name(n)) for n in names}
    if {"boxes", "scores", "classes"} <= named_other and not by_name:
        return None, f"the outputs are named as in the {other} layout"
    if {"boxes", "scores", "classes"} <= by_name.keys():
        out = _Outputs(by_name["boxes"], by_name["scores"], by_name["classes"],
                       by_name.get("num"), "names")
        if not _fits(out, arrays):
            return None, "outputs named as expected but their shapes do not fit"
        return out, ""
    # A [1,4] vector also looks like one box, so a boxes candidate counts only together with
    # exactly two [N] outputs of its N (scores and classes).
    fits = []
    for b, a in enumerate(arrays):
        per_box = _per_detection(a, 4)
        if per_box is None:
            continue
        vecs = [
            i for i, v in enumerate(arrays)
            if i != b and (pv := _per_detection(v, None)) is not None
            and pv.shape[0] == per_box.shape[0]
        ]
        if len(vecs) == 2:
            fits.append((b, vecs))
    if len(fits) != 1:
        return None, (
            "need one boxes output [N,4] with exactly two [N] outputs (scores, classes) beside "
            f"it, found {len(fits)} such sets"
        )
    b, vectors = fits[0]
    ints = [i for i in vectors if np.issubdtype(arrays[i].dtype, np.integer)]
    if len(ints) == 1:
        classes = ints[0]
    else:  # both float (TF exports classes as float): scores are the non-integral ones
        frac = [i for i in vectors if np.any(arrays[i] != np.round(arrays[i]))]
        if len(frac) != 1:
            return None, (
                f"cannot tell scores from classes by shape or values; name the outputs "
                f"{'/'.join(known)}"
            )
        classes = next(i for i in vectors if i != frac[0])
    scores = next(i for i in vectors if i != classes)
    counts = [i for i, a in enumerate(arrays) if i not in (b, scores, classes) and _is_count(a)]
    num = counts[0] if layout == "tf" and len(counts) == 1 else None
    return _Outputs(b, scores, classes, num, "shapes"), ""


def _fits(out: _Outputs, arrays: list[np.ndarray]) -> bool:
    boxes = _per_detection(arrays[out.boxes], 4)
    scores = _per_detection(arrays[out.scores], None)
    classes = _per_detection(arrays[out.classes], None)
    if boxes is None or scores is None or classes is None:
        return False
    if not len(boxes) == len(scores) == len(classes):
        return False
    return out.num is None or _is_count(arrays[out.num])


class SsdGate(PointingGate):
    """A user's pointing-diver SSD in ONNX, TF Object Detection API or torchvision layout.

    The model is checked at load, not in the water: its input must match the configured size,
    layout and type, and one inference on a grey frame must give outputs that fit the configured
    layout (found by name, else by shape), or :class:`ModelError` says what was found.  Its hash
    is not checked (a user's model has no ``models/NOTICE`` entry): only that the file exists
    and onnxruntime loads it.
    """

    def __init__(self, cfg: GateConfig, runtime: RuntimeConfig) -> None:
        self.cfg: SsdGateConfig = cfg.ssd
        if not self.cfg.model:
            raise ModelError("gate.ssd.model is empty: gate.type ssd needs an SSD ONNX file")
        self.path = Path(self.cfg.model).expanduser()
        self.model = OnnxModel(self.path, dataclasses.replace(runtime, verify_hashes=False))
        self._check_input()
        probe = np.full((self.cfg.input_height, self.cfg.input_width, 3), 128, np.uint8)
        try:
            arrays = [np.asarray(a) for a in self.model.run(self._tensor(probe))]
        except Exception as exc:  # onnxruntime's own exception types
            raise ModelError(f"{self.path}: the first inference failed: {exc}") from None
        names = [n for n, _s in self.model.outputs]
        found, why = _identify(names, arrays, self.cfg.layout)
        if found is None:
            seen = ", ".join(
                f"{n} {list(a.shape)} {a.dtype}" for n, a in zip(names, arrays, strict=True)
            )
            other = "torchvision" if self.cfg.layout == "tf" else "tf"
            hint = ""
            if _identify(names, arrays, other)[0] is not None:
                hint = f"; they fit the {other} layout: set gate.ssd.layout: {other}"
            raise ModelError(
                f"{self.path}: outputs do not fit the {self.cfg.layout} SSD layout ({why}); "
                f"found: {seen}{hint}"
            )
        self.outputs = found
        log.info("SSD gate %s: %s layout, outputs identified by %s", self.path.name,
                 self.cfg.layout, found.how)

    def _check_input(self) -> None:
        c = self.cfg
        inp = self.model.session.get_inputs()[0]
        want_type = "tensor(float)" if c.input_dtype == "float32" else "tensor(uint8)"
        if inp.type != want_type:
            raise ModelError(
                f"{self.path}: input {inp.name} is {inp.type}, but gate.ssd.input_dtype is "
                f"{c.input_dtype}"
            )
        chw = (3, c.input_height, c.input_width)
        hwc = (c.input_height, c.input_width, 3)
        expect = chw if c.channels_first else hwc
        shape = list(inp.shape)
        self._batched = len(shape) == 4
        dims = shape[1:] if self._batched else shape
        ok = len(dims) == 3 and all(
            not isinstance(d, int) or d == e for d, e in zip(dims, expect, strict=True)
        )
        if not ok:
            layout = "NCHW" if c.channels_first else "NHWC"
            raise ModelError(
                f"{self.path}: input {inp.name} has shape {shape}, but the config asks for "
                f"{layout} {list(expect)} (gate.ssd.input_width/input_height/channels_first)"
            )

    def _tensor(self, frame_bgr: np.ndarray) -> np.ndarray:
        """The frame resized (stretched, as SSD training does) and laid out for the model."""
        c = self.cfg
        img = cv2.resize(frame_bgr, (c.input_width, c.input_height),
                         interpolation=cv2.INTER_LINEAR)
        if c.rgb:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
        if c.input_dtype == "float32":
            x = img.astype(np.float32) / 255.0
            x = (x - np.asarray(c.mean, np.float32)) / np.asarray(c.std, np.float32)
        else:
            x = img
        if c.channels_first:
            x = np.transpose(x, (2, 0, 1))
        x = np.ascontiguousarray(x)
        return x[None] if self._batched else x

    def observe(self, frame_bgr: np.ndarray, pose: Pose | None, t: float) -> GateReading:
        c, o = self.cfg, self.outputs
        height, width = frame_bgr.shape[:2]
        arrays = self.model.run(self._tensor(frame_bgr))
        boxes = _per_detection(np.asarray(arrays[o.boxes]), 4)
        scores = _per_detection(np.asarray(arrays[o.scores]), None)
        classes = _per_detection(np.asarray(arrays[o.classes]), None)
        if boxes is None or scores is None or classes is None:
            raise ModelError(f"{self.path}: output shapes changed between frames")
        count = len(scores)
        if o.num is not None:
            count = min(count, max(int(np.asarray(arrays[o.num]).reshape(-1)[0]), 0))
        scores = scores[:count].astype(np.float64)
        hits = np.flatnonzero(
            (np.round(classes[:count]).astype(np.int64) == c.class_id) & np.isfinite(scores)
        )
        if hits.size == 0:
            return GateReading(False, 0.0, f"no detection of class {c.class_id}", t)
        best = int(hits[np.argmax(scores[hits])])
        score = float(scores[best])
        box = self._frame_box(boxes[best].astype(np.float64), width, height)
        if score < c.score_threshold:
            return GateReading(
                False, score, f"best class {c.class_id} score {score:.2f} < "
                f"{c.score_threshold:.2f}", t, box,
            )
        if box is None:
            return GateReading(False, score, "detection box is empty or outside the frame", t)
        return GateReading(True, score, f"pointing diver detected (score {score:.2f})", t, box)

    def _frame_box(self, b: np.ndarray, width: int, height: int) -> Box | None:
        """The detection in frame pixels (x, y, w, h), clipped to the frame."""
        if self.cfg.layout == "tf":  # ymin, xmin, ymax, xmax, normalised
            x0, x1 = b[1] * width, b[3] * width
            y0, y1 = b[0] * height, b[2] * height
        else:  # x1, y1, x2, y2 in input pixels
            sx, sy = width / self.cfg.input_width, height / self.cfg.input_height
            x0, y0, x1, y1 = b[0] * sx, b[1] * sy, b[2] * sx, b[3] * sy
        if not np.all(np.isfinite([x0, y0, x1, y1])):
            return None
        xa = int(np.clip(math.floor(min(x0, x1)), 0, width))
        xb = int(np.clip(math.ceil(max(x0, x1)), 0, width))
        ya = int(np.clip(math.floor(min(y0, y1)), 0, height))
        yb = int(np.clip(math.ceil(max(y0, y1)), 0, height))
        if xb <= xa or yb <= ya:
            return None
        return xa, ya, xb - xa, yb - ya


# --------------------------------------------------------------------------------------------
# Factory
# --------------------------------------------------------------------------------------------


def make_gate(
    gate: GateConfig,
    *,
    arm: ArmMode = "right",
    min_visibility: float = 0.5,
    runtime: RuntimeConfig | None = None,
) -> PointingGate:
    """The gate ``gate.type`` names; the SSD model is loaded (and checked) here."""
    if gate.type == "ssd":
        return SsdGate(gate, runtime or RuntimeConfig())
    if gate.type == "pose":
        return PoseGate(gate, min_visibility, arm)
    raise ValueError(f"unknown gate type {gate.type!r} (pose or ssd)")


def gate_from_config(cfg: Config) -> PointingGate:
    """:func:`make_gate` with the arm, visibility and onnxruntime settings of ``cfg``."""
    return make_gate(
        cfg.gate, arm=cfg.dip.arm, min_visibility=cfg.pose.min_arm_visibility,
        runtime=cfg.pose.runtime,
    )
