"""The DIP geometry: pointing vector, area-of-interest triangles, angles, arm choice.

Pure functions on pixel coordinates (x right, y down), no I/O, so they are tested exhaustively.
The paper (Edge & Sattar) extends the forearm from elbow ``e`` through wrist ``w``::

    ext = w + sf·(w − e)

and searches a triangle with apex ``(w_x − εp, w_y + εp)`` and a *vertical* base through ``ext``
of half-height ``c``.  That base ignores the arm's direction, so an arm pointing straight up or
down gives a sliver; :func:`perpendicular_triangle` is the alternative whose base is at right
angles to the forearm.  ``c`` and ``εp`` are pixels at 640×480 and scale with the frame
(:func:`pixel_scale`); ``sf`` is a ratio and needs no scaling.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

Shape = Literal["paper", "perpendicular"]
ArmMode = Literal["right", "left", "auto"]
FloatArray = npt.NDArray[np.float64]

# MediaPipe / BlazePose landmark indices (the person's own left/right).
LEFT_SHOULDER, RIGHT_SHOULDER = 11, 12
LEFT_ELBOW, RIGHT_ELBOW = 13, 14
LEFT_WRIST, RIGHT_WRIST = 15, 16
ARM_LANDMARKS = {
    "left": (LEFT_SHOULDER, LEFT_ELBOW, LEFT_WRIST),
    "right": (RIGHT_SHOULDER, RIGHT_ELBOW, RIGHT_WRIST),
}


def as_point(value: object, name: str) -> FloatArray:
    """A finite 2-vector, or a ``ValueError`` that names the offending argument."""
    p = np.asarray(value, dtype=np.float64).reshape(-1)
    if p.shape != (2,):
        raise ValueError(f"{name} must be an (x, y) pair, got shape {np.shape(value)}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be finite, got {p.tolist()}")
    return p


def _forearm(elbow: object, wrist: object) -> tuple[FloatArray, FloatArray, FloatArray, float]:
    e = as_point(elbow, "elbow")
    w = as_point(wrist, "wrist")
    with np.errstate(over="ignore", invalid="ignore"):
        d = w - e
    length = math.hypot(d[0], d[1])
    if not math.isfinite(length):
        raise ValueError("forearm overflowed for these inputs (coordinates too large)")
    if not length > 0.0:
        raise ValueError(f"elbow and wrist coincide at {w.tolist()}: no pointing direction")
    return e, w, d, length


def _finite(points: FloatArray, what: str) -> FloatArray:
    if not np.all(np.isfinite(points)):  # only reachable for coordinates near float's limit
        raise ValueError(f"{what} overflowed for these inputs (coordinates too large)")
    return points


def pixel_scale(
    width: float, height: float, reference: tuple[float, float] = (640.0, 480.0)
) -> float:
    """How much longer a pixel length is in this frame than at ``reference`` (diagonal ratio).

    The diagonal keeps the ratio meaningful when the aspect ratio differs from 4:3.
    """
    if not (width > 0 and height > 0 and reference[0] > 0 and reference[1] > 0):
        raise ValueError(f"frame and reference sizes must be positive, got {width}×{height}")
    return math.hypot(width, height) / math.hypot(reference[0], reference[1])


def pointing_angle(elbow: object, wrist: object) -> float:
    """Forearm direction in radians in [0, 2π), counter-clockwise from image-right.

    The convention of the paper's Table I: ``atan2(−(w_y − e_y), w_x − e_x)``; the minus sign
    turns image-down y into the usual mathematical orientation.
    """
    _e, _w, d, _ = _forearm(elbow, wrist)
    angle = math.atan2(-d[1], d[0]) % (2.0 * math.pi)
    return 0.0 if angle >= 2.0 * math.pi else angle  # -0.0 % 2π rounds up to 2π


def angle_difference(a: float, b: float) -> float:
    """Smallest absolute difference between two angles, in [0, π] (wrap-around handled)."""
    d = (a - b) % (2.0 * math.pi)
    return min(d, 2.0 * math.pi - d)


def extend_forearm(elbow: object, wrist: object, sf: float) -> FloatArray:
    """``ext = w + sf·(w − e)``: the far end of the pointing vector."""
    _e, w, d, _ = _forearm(elbow, wrist)
    with np.errstate(over="ignore", invalid="ignore"):
        return _finite(w + sf * d, "ext")


def paper_triangle(elbow: object, wrist: object, sf: float, c: float, eps: float) -> FloatArray:
    """The paper's triangle: apex ``(w_x − εp, w_y + εp)``, base ``(ext_x, ext_y ± c)``.

    Rows are apex, base-lower, base-upper.
    """
    _e, w, _d, _ = _forearm(elbow, wrist)
    ext = extend_forearm(elbow, wrist, sf)
    with np.errstate(over="ignore", invalid="ignore"):
        tri = np.array(
            [[w[0] - eps, w[1] + eps], [ext[0], ext[1] + c], [ext[0], ext[1] - c]],
            dtype=np.float64,
        )
    return _finite(tri, "triangle")


def perpendicular_triangle(
    elbow: object, wrist: object, sf: float, c: float, eps: float
) -> FloatArray:
    """Triangle with its base at right angles to the forearm, half-width ``c`` about ``ext``.

    The apex sits ``εp`` behind the wrist along the forearm, so the wrist and the whole segment
    wrist → ext lie on the triangle's median.  It never collapses, whatever the arm's direction.
    """
    _e, w, d, length = _forearm(elbow, wrist)
    u = d / length
    n = np.array([-u[1], u[0]])
    ext = extend_forearm(elbow, wrist, sf)
    with np.errstate(over="ignore", invalid="ignore"):
        tri = np.array([w - eps * u, ext + c * n, ext - c * n], dtype=np.float64)
    return _finite(tri, "triangle")


def point_in_triangle(triangle: object, points: object) -> npt.NDArray[np.bool_]:
    """Which of ``points`` (N×2, or one point) lie inside or on the triangle.

    Works for any vertex order and for zero-area triangles (then: on the segment hull).
    """
    tri = np.asarray(triangle, dtype=np.float64).reshape(3, 2)
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    a, b, c = tri
    scale = max(float(np.max(np.abs(tri - tri.mean(axis=0)))), 1.0)
    tol = 1e-9 * scale * scale

    def cross(o: FloatArray, p: FloatArray) -> FloatArray:
        return (p[0] - o[0]) * (pts[:, 1] - o[1]) - (p[1] - o[1]) * (pts[:, 0] - o[0])

    d1, d2, d3 = cross(a, b), cross(b, c), cross(c, a)
    has_neg = (d1 < -tol) | (d2 < -tol) | (d3 < -tol)
    has_pos = (d1 > tol) | (d2 > tol) | (d3 > tol)
    lo = tri.min(axis=0) - 1e-9 * scale
    hi = tri.max(axis=0) + 1e-9 * scale
    in_box = np.all((pts >= lo) & (pts <= hi), axis=1)
    return ~(has_neg & has_pos) & in_box


def clip_polygon(polygon: object, width: float, height: float) -> FloatArray:
    """Clip a convex polygon to the frame ``[0, width] × [0, height]`` (Sutherland–Hodgman).

    Returns the clipped vertices (possibly none, shape (0, 2)) in order.
    """
    poly = [tuple(p) for p in np.asarray(polygon, dtype=np.float64).reshape(-1, 2)]
    edges = (
        (0, 0.0, True),  # x >= 0
        (0, float(width), False),  # x <= width
        (1, 0.0, True),  # y >= 0
        (1, float(height), False),  # y <= height
    )
    for axis, bound, keep_above in edges:
        if not poly:
            break

        def inside(p: tuple[float, ...], axis: int = axis, bound: float = bound,
                   keep_above: bool = keep_above) -> bool:
            return p[axis] >= bound if keep_above else p[axis] <= bound

        out: list[tuple[float, ...]] = []
        for i, cur in enumerate(poly):
            prev = poly[i - 1]
            if inside(cur):
                if not inside(prev):
                    out.append(_intersect(prev, cur, axis, bound))
                out.append(cur)
            elif inside(prev):
                out.append(_intersect(prev, cur, axis, bound))
        poly = out
    return np.array(poly, dtype=np.float64).reshape(-1, 2)


def _intersect(
    p: tuple[float, ...], q: tuple[float, ...], axis: int, bound: float
) -> tuple[float, float]:
    t = (bound - p[axis]) / (q[axis] - p[axis])
    x = p[0] + t * (q[0] - p[0])
    y = p[1] + t * (q[1] - p[1])
    return (bound, y) if axis == 0 else (x, bound)


@dataclass(frozen=True)
class AreaOfInterest:
    """The triangle where the pointed-at object is searched, with the arm it came from."""

    shape: Shape
    elbow: FloatArray
    wrist: FloatArray
    ext: FloatArray
    vertices: FloatArray  # (3, 2): apex, then the two base corners
    angle: float  # pointing angle, radians in [0, 2π)
    scale: float  # pixel scale relative to the reference frame size

    @property
    def forearm(self) -> float:
        """|w − e| in pixels: the diver's own scale, in which objects are searched."""
        return float(np.hypot(*(self.wrist - self.elbow)))

    def contains(self, points: object) -> npt.NDArray[np.bool_]:
        return point_in_triangle(self.vertices, points)

    def clipped(self, width: int, height: int) -> FloatArray:
        """The part of the triangle inside the frame."""
        return clip_polygon(self.vertices, width, height)

    def bounding_box(self, width: int, height: int) -> tuple[int, int, int, int] | None:
        """Integer ``(x0, y0, x1, y1)``, end exclusive, of the in-frame part; None if off-frame."""
        poly = self.clipped(width, height)
        if len(poly) < 3:
            return None
        x0, y0 = np.floor(poly.min(axis=0)).astype(int)
        x1, y1 = np.ceil(poly.max(axis=0)).astype(int) + 1
        x0, y0 = max(int(x0), 0), max(int(y0), 0)
        x1, y1 = min(int(x1), width), min(int(y1), height)
        if x1 <= x0 or y1 <= y0:
            return None
        return x0, y0, x1, y1


def area_of_interest(
    elbow: object,
    wrist: object,
    *,
    frame_size: tuple[int, int],
    shape: Shape = "paper",
    sf: float = 10.0,
    c: float = 100.0,
    eps: float = 5.0,
    reference_size: tuple[float, float] = (640.0, 480.0),
) -> AreaOfInterest:
    """Build the area of interest for a frame of ``frame_size`` (width, height).

    ``c`` and ``eps`` are given at ``reference_size`` and scaled to the frame.
    """
    scale = pixel_scale(frame_size[0], frame_size[1], reference_size)
    build = {"paper": paper_triangle, "perpendicular": perpendicular_triangle}.get(shape)
    if build is None:
        raise ValueError(f"unknown area-of-interest shape {shape!r} (paper or perpendicular)")
    tri = build(elbow, wrist, sf, c * scale, eps * scale)
    return AreaOfInterest(
        shape=shape,
        elbow=as_point(elbow, "elbow"),
        wrist=as_point(wrist, "wrist"),
        ext=extend_forearm(elbow, wrist, sf),
        vertices=tri,
        angle=pointing_angle(elbow, wrist),
        scale=scale,
    )


@dataclass(frozen=True)
class ArmChoice:
    """Which arm points, with its landmarks and why it was chosen."""

    side: Literal["left", "right"]
    elbow: FloatArray
    wrist: FloatArray
    visibility: float  # the lower of elbow and wrist visibility
    extension: float  # 1.0 = straight arm
    reason: str


def _extensions(xy: FloatArray, visibility: FloatArray, min_visibility: float) -> dict[str, float]:
    """How extended each arm looks, comparably for both arms.

    With both shoulders visible: straightness ``|w − s| / (|e − s| + |w − e|)``.  Otherwise
    (dive gear hides shoulders) the forearms' apparent lengths relative to the longer one: a
    forearm held out across the image plane looks longest.
    """
    shoulders_seen = all(visibility[ARM_LANDMARKS[a][0]] >= min_visibility for a in ARM_LANDMARKS)
    out = {}
    forearms = {}
    for side, (s, e, w) in ARM_LANDMARKS.items():
        forearm = float(np.hypot(*(xy[w] - xy[e])))
        forearms[side] = forearm
        upper = float(np.hypot(*(xy[e] - xy[s])))
        reach = float(np.hypot(*(xy[w] - xy[s])))
        out[side] = reach / (upper + forearm) if upper + forearm > 0 else 0.0
    if not shoulders_seen:
        longest = max(forearms.values())
        out = {side: (f / longest if longest > 0 else 0.0) for side, f in forearms.items()}
    return out


def choose_arm(
    xy: object, visibility: object, mode: ArmMode = "right", min_visibility: float = 0.5
) -> ArmChoice:
    """Pick the pointing arm from 33 BlazePose landmarks (pixels) and their visibilities.

    ``auto`` scores each arm by ``visibility × extension`` (see :func:`_extensions`).
    """
    pts = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    vis = np.asarray(visibility, dtype=np.float64).reshape(-1)
    if pts.shape[0] < 17 or vis.shape[0] < 17:
        raise ValueError(f"need the 33 BlazePose landmarks, got {pts.shape[0]}")
    ext = _extensions(pts, vis, min_visibility)
    metrics = {
        side: (float(min(vis[e], vis[w])), ext[side])
        for side, (_s, e, w) in ARM_LANDMARKS.items()
    }
    if mode == "auto":
        scores = {side: v * x for side, (v, x) in metrics.items()}
        side = "right" if scores["right"] >= scores["left"] else "left"
        other = "left" if side == "right" else "right"
        reason = (
            f"auto: {side} arm scores {scores[side]:.2f} (visibility {metrics[side][0]:.2f} × "
            f"extension {metrics[side][1]:.2f}) against {other} {scores[other]:.2f}"
        )
    elif mode in ("left", "right"):
        side = mode
        reason = f"configured: {side} arm"
    else:
        raise ValueError(f"unknown arm mode {mode!r} (right, left or auto)")
    _s, e, w = ARM_LANDMARKS[side]
    v, x = metrics[side]
    return ArmChoice(side, pts[e].copy(), pts[w].copy(), v, x, reason)  # type: ignore[arg-type]
