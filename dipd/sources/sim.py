"""The simulated camera for ``make run``: a diver points at a buoy, the vehicle closes the loop.

The scene is three-dimensional but cheap: a pinhole camera on a vehicle with yaw, depth and a
position in the horizontal plane; a background panorama (water gradient, light shafts, a hazy
sandy floor) computed once and cropped by heading; drifting particles; an orange buoy with a
white band and black marks (strong SIFT blobs, a clear Canny outline, a hue CAMShift can hold);
and a diver drawn from the projections of a 33-point BlazePose skeleton whose right forearm
points at the buoy, with a small human pointing error. Scene ``intruder``
(``camera.sim_scene``): a second diver swims into the path once the approach has begun; the
frames carry the person detector's scripted answer (``CameraFrame.persons``), as they carry
the landmarks.

No licence-clean photo of a pointing person can be shipped and the real pose models cannot see
a drawn figure, so each frame carries those projected landmarks (``CameraFrame.landmarks``,
pixels, with ~1 px jitter) for the daemon to use in place of the pose model: they are
*scripted*, and the log says so.  The object finder, the tracker and the controller run for
real on the rendered pixels.

The vehicle moves with first-order dynamics towards the commanded speeds of the setpoint that
``thrust()`` returns (yaw > 0 turns right: the scene pans left; heave > 0 goes down: the scene
moves up; surge > 0 goes forward: the buoy grows).  Everything random comes from one seed.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from dipd.config import CameraConfig
from dipd.control.setpoint import NEUTRAL, Setpoint
from dipd.geometry import RIGHT_ELBOW, RIGHT_SHOULDER, RIGHT_WRIST
from dipd.sources.camera import CameraError, CameraFrame, CameraSource, Clock, Pacer, Sleep
from dipd.sources.grain import PAD as GRAIN_PAD
from dipd.sources.grain import add_grain, grain_pattern

log = logging.getLogger(__name__)

NUM_LANDMARKS = 33
_TORSO = (11, 12, 23, 24)  # shoulders and hips: the diver is "in view" when these mostly are


@dataclass(frozen=True)
class SimParams:
    """The scene; bearings are from the start heading (positive right), depths positive down."""

    seed: int = 0
    hfov_deg: float = 70.0  # horizontal field of view of the camera
    object_bearing_deg: float = -14.0
    object_distance_m: float = 5.0  # horizontal distance from the start position
    object_depth_m: float = 0.4  # below the camera's start depth
    object_diameter_m: float = 0.5
    diver_bearing_deg: float = 13.0
    diver_distance_m: float = 3.5
    diver_depth_m: float = 0.45  # the diver's hips below the camera's start depth
    pointing_error_deg: float = 3.0  # angle between the forearm and the true direction
    landmark_jitter_px: float = 1.2  # standard deviation per landmark and frame
    floor_depth_m: float = 2.5  # sea floor below the camera's start depth
    visibility_m: float = 10.0  # haze: contrast falls to 1/e over this distance
    max_surge_mps: float = 1.0  # speeds at full command
    max_yaw_rate_dps: float = 40.0
    max_heave_mps: float = 0.5
    time_constant_s: float = 0.6  # first-order response of every axis
    particles: int = 160
    noise: int = 4  # sensor grain, peak-to-peak grey levels
    min_standoff_m: float = 0.3  # the vehicle stops this far from the buoy's surface
    # A second diver who swims into the path once the approach has begun (scene "intruder"):
    # from this far to the side of the vehicle → buoy line, across it at this speed, this far
    # along it from the vehicle's start, starting this long after the first thrust.
    intruder: bool = False
    intruder_after_s: float = 1.0
    intruder_along_m: float = 2.2
    intruder_side_m: float = 1.6
    intruder_speed_mps: float = 0.8


@dataclass
class VehicleState:
    """Pose and body speeds of the simulated vehicle (x forward at start, y right, z down)."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    yaw: float = 0.0  # radians, positive right (clockwise seen from above)
    surge: float = 0.0  # m/s
    yaw_rate: float = 0.0  # rad/s
    heave: float = 0.0  # m/s, positive down
    t: float = 0.0  # simulated seconds


@dataclass(frozen=True)
class SimTruth:
    """What the frame really shows, for tests and for the run's summary."""

    object_box: tuple[int, int, int, int] | None  # x, y, w, h clipped to the frame; None: unseen
    object_centre: tuple[float, float] | None  # projected centre (may lie outside the frame)
    object_radius_px: float
    object_distance_m: float  # camera to buoy centre
    area_ratio: float  # clipped box area / image area
    diver_visible: bool  # landmarks were provided
    state: VehicleState
    intruder_box: tuple[int, int, int, int] | None = None  # the second diver's face box, if seen


# --------------------------------------------------------------------------------------------
# Precomputed art
# --------------------------------------------------------------------------------------------

_WATER_DEEP = np.array([95.0, 70.0, 12.0])  # BGR
_WATER_TOP = np.array([200.0, 180.0, 90.0])
_SAND = np.array([118.0, 152.0, 150.0])


def _water(phi: np.ndarray) -> np.ndarray:
    """Water colour looking at elevation ``phi`` (radians, up positive): brighter towards the
    surface."""
    t = np.clip((phi + 0.35) / 1.0, 0.0, 1.0)[..., None] ** 1.4
    return _WATER_DEEP * (1.0 - t) + _WATER_TOP * t


HORIZON_WATER = _water(np.array(0.0))
_PANO_STEP = 3


@functools.lru_cache(maxsize=4)
def _panorama(
    width: int, height: int, f: float, floor_m: float, visibility_m: float, seed: int, grain: int
) -> tuple[np.ndarray, int, int]:
    """A 360° cylindrical background (f px/rad) with the wrap-around columns repeated.

    Returns (BGR uint8 panorama, period in columns, vertical margin in rows).  Computed on a
    coarse grid (every ``_PANO_STEP`` px) and upscaled: it is smooth, and start-up time matters.
    """
    period = round(2.0 * math.pi * f)
    margin = height // 4
    hp, wp = -(-(height + 2 * margin) // _PANO_STEP), -(-period // _PANO_STEP)
    rng = np.random.default_rng(seed)
    theta = ((np.arange(wp) + 0.5) * (2.0 * math.pi / wp)).astype(np.float32)
    phi = (-((np.arange(hp) + 0.5) * _PANO_STEP - margin - height / 2.0) / f).astype(np.float32)
    th, ph = np.meshgrid(theta, phi)
    img = _water(ph)
    # Light shafts from the surface: integer frequencies keep the panorama periodic.
    shafts = sum(
        a * np.sin(k * th + rng.uniform(0, 2 * math.pi) + 0.8 * np.sin(2 * th))
        for k, a in ((7, 0.5), (13, 0.3), (23, 0.2))
    )
    img *= (1.0 + 0.07 * shafts * np.clip(ph * 2.0, 0.0, 1.0))[..., None]
    # Sea floor: every downward ray meets it at floor_m / tan(-phi).
    below = ph < -1e-3
    dist = np.where(below, floor_m / np.tan(np.clip(-ph, 1e-3, None)), np.inf)
    gx, gy = dist * np.cos(th), dist * np.sin(th)
    with np.errstate(invalid="ignore"):
        ripples = np.sin(2 * math.pi * (gx * 0.8 + gy * 0.6) / 0.35 + 1.5 * np.sin(gy * 0.9))
        patches = np.sin(gx * 0.7 + 1.3) * np.sin(gy * 0.5 + 0.4) + 0.5 * np.sin(gx * 1.9 - gy)
        tex = 1.0 + 0.05 * ripples + 0.06 * patches
        for _ in range(18):  # soft dark stones
            sx, sy = rng.uniform(-14, 14, 2)
            r = rng.uniform(0.15, 0.5)
            tex -= 0.12 * np.exp(-((gx - sx) ** 2 + (gy - sy) ** 2) / (r * r))
    haze = np.where(below, 1.0 - np.exp(-dist / visibility_m), 1.0)[..., None]
    sand = _SAND * np.nan_to_num(tex, nan=1.0)[..., None]
    img = np.where(below[..., None], sand * (1.0 - haze) + HORIZON_WATER * haze, img)
    img -= grain / 2.0  # the grain added per frame is non-negative
    small = np.clip(img, 0, 255).astype(np.uint8)
    full = cv2.resize(small, (period, height + 2 * margin), interpolation=cv2.INTER_LINEAR)
    pano = np.concatenate([full, full[:, : width + 2]], axis=1)
    pano.setflags(write=False)
    return pano, period, margin


@functools.lru_cache(maxsize=2)
def _buoy_sprite(size: int = 320) -> tuple[np.ndarray, np.ndarray]:
    """A lit orange sphere with a white band and black marks (BGR float32, alpha float32)."""
    c = (size - 1) / 2.0
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float64)
    x, y = (xx - c) / c, (yy - c) / c
    r2 = x * x + y * y
    nz = np.sqrt(np.clip(1.0 - r2, 0.0, 1.0))
    light = np.array([-0.45, -0.6, 0.66])
    light /= np.linalg.norm(light)
    lambert = np.clip(x * light[0] + y * light[1] + nz * light[2], 0.0, 1.0)
    shade = (0.5 + 0.5 * lambert)[..., None]
    colour = np.broadcast_to(np.array([18.0, 105.0, 250.0]), (size, size, 3)).copy()
    band = np.abs(y) < 0.2
    colour[band] = (238.0, 238.0, 232.0)
    for mx in (-0.55, 0.0, 0.55):  # marks on the band
        colour[(x - mx) ** 2 + (y / 1.1) ** 2 < 0.13**2] = (25.0, 25.0, 25.0)
    colour[(np.abs(x) < 0.08) & (y < -0.55)] = (30.0, 30.0, 30.0)  # a dark stripe on top
    spec = (np.clip(2.0 * lambert * nz - light[2], 0.0, 1.0) ** 40)[..., None]
    bgr = colour * shade + 255.0 * 0.5 * spec
    alpha = np.clip((1.0 - np.sqrt(r2)) * c, 0.0, 1.0)
    return np.clip(bgr, 0, 255).astype(np.float32), alpha.astype(np.float32)


@functools.lru_cache(maxsize=4)
def _vignette_and_grain(width: int, height: int, grain: int, seed: int) -> tuple[np.ndarray, ...]:
    yy, xx = np.mgrid[0:height, 0:width]
    r2 = ((xx - width / 2.0) / (width / 2.0)) ** 2 + ((yy - height / 2.0) / (height / 2.0)) ** 2
    vig = np.clip(255.0 * (1.0 - 0.22 * r2), 0, 255).astype(np.uint8)
    vig3 = cv2.merge([vig, vig, vig])
    return vig3, grain_pattern(width, height, grain, seed + 7)


# --------------------------------------------------------------------------------------------
# The diver's skeleton
# --------------------------------------------------------------------------------------------

# BlazePose landmarks in the diver's body frame (metres): right (the diver's own right), up
# (from the hips), forward (towards where the diver faces).  The right arm (12, 14, 16, 18, 20,
# 22) is replaced by the pointing arm.
_BODY = {
    0: (0.0, 0.74, 0.11), 1: (-0.02, 0.77, 0.09), 2: (-0.035, 0.77, 0.09),
    3: (-0.05, 0.77, 0.08), 4: (0.02, 0.77, 0.09), 5: (0.035, 0.77, 0.09),
    6: (0.05, 0.77, 0.08), 7: (-0.075, 0.75, 0.0), 8: (0.075, 0.75, 0.0),
    9: (-0.025, 0.69, 0.09), 10: (0.025, 0.69, 0.09),
    11: (-0.2, 0.52, 0.0), 12: (0.2, 0.52, 0.0),
    13: (-0.27, 0.25, 0.06), 15: (-0.29, 0.02, 0.12), 17: (-0.3, -0.06, 0.12),
    19: (-0.29, -0.07, 0.14), 21: (-0.26, -0.03, 0.14),
    23: (-0.14, 0.0, 0.0), 24: (0.14, 0.0, 0.0), 25: (-0.13, -0.42, 0.08),
    26: (0.13, -0.42, 0.08), 27: (-0.13, -0.82, -0.06), 28: (0.13, -0.82, -0.06),
    29: (-0.13, -0.86, -0.12), 30: (0.13, -0.86, -0.12), 31: (-0.13, -0.97, 0.02),
    32: (0.13, -0.97, 0.02),
}
_VISIBILITY = np.array(
    [0.85] * 11 + [0.92, 0.92, 0.82, 0.9, 0.8, 0.9, 0.75, 0.85, 0.75, 0.85, 0.75, 0.85]
    + [0.8, 0.8, 0.65, 0.65, 0.55, 0.55, 0.45, 0.45, 0.45, 0.45]
)
_UPPER_ARM_M, _FOREARM_M, _HAND_M = 0.30, 0.27, 0.09
_LIMBS = (  # (from, to, thickness in metres)
    (23, 25, 0.15), (24, 26, 0.15), (25, 27, 0.11), (26, 28, 0.11),
    (11, 13, 0.10), (13, 15, 0.085), (12, 14, 0.10), (14, 16, 0.085),
)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _diver_skeleton(p: SimParams, obj: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """33 world points (x, y, z) of a diver facing the start position, pointing at ``obj``."""
    b = math.radians(p.diver_bearing_deg)
    hips = np.array([p.diver_distance_m * math.cos(b), p.diver_distance_m * math.sin(b),
                     p.diver_depth_m])
    facing = _unit(np.array([-hips[0], -hips[1], 0.0]))
    right = np.array([-facing[1], facing[0], 0.0])  # the diver's own right
    up = np.array([0.0, 0.0, -1.0])
    pts = np.zeros((NUM_LANDMARKS, 3))
    for i, (r, u, fw) in _BODY.items():
        pts[i] = hips + r * right + u * up + fw * facing
    # The pointing arm: elbow a little below the shoulder→object line, forearm aimed at the
    # object with a fixed human error in a random direction.
    shoulder = pts[RIGHT_SHOULDER]
    to_obj = _unit(obj - shoulder)
    elbow = shoulder + _UPPER_ARM_M * _unit(to_obj - 0.15 * up)
    aim = _unit(obj - elbow)
    q = np.cross(aim, rng.normal(size=3))
    aim = _unit(aim + math.tan(math.radians(p.pointing_error_deg)) * _unit(q))
    wrist = elbow + _FOREARM_M * aim
    side = _unit(np.cross(aim, up)) if abs(aim @ up) < 0.99 else right
    pts[RIGHT_ELBOW], pts[RIGHT_WRIST] = elbow, wrist
    pts[18] = wrist + 0.6 * _HAND_M * aim - 0.03 * side  # pinky
    pts[20] = wrist + _HAND_M * aim  # index finger, extended
    pts[22] = wrist + 0.5 * _HAND_M * aim + 0.03 * side - 0.02 * up  # thumb
    return pts


# --------------------------------------------------------------------------------------------
# The scene
# --------------------------------------------------------------------------------------------


class SimScene:
    """Vehicle dynamics and rendering, with no clock of its own (deterministic)."""

    def __init__(self, width: int = 640, height: int = 480, params: SimParams | None = None):
        self.width, self.height = width, height
        self.params = p = params or SimParams()
        self.f = (width / 2.0) / math.tan(math.radians(p.hfov_deg) / 2.0)
        self.cx, self.cy = width / 2.0, height / 2.0
        self.state = VehicleState()
        b = math.radians(p.object_bearing_deg)
        self.object = np.array([p.object_distance_m * math.cos(b),
                                p.object_distance_m * math.sin(b), p.object_depth_m])
        self.radius = p.object_diameter_m / 2.0
        rng = np.random.default_rng(p.seed)
        self.diver = _diver_skeleton(p, self.object, rng)
        self._pano, self._period, self._margin = _panorama(
            width, height, round(self.f, 3), p.floor_depth_m, p.visibility_m, p.seed, p.noise
        )
        self._vignette, self._grain = _vignette_and_grain(width, height, p.noise, p.seed)
        self._sprite, self._alpha = _buoy_sprite()
        self._particles = rng.uniform((-5.0, -5.0, -3.0), (5.0, 5.0, 3.0), (p.particles, 3))
        self._particle_gain = rng.uniform(10.0, 35.0, p.particles)
        self._jitter = np.random.default_rng(p.seed + 1)
        self._grain_rng = np.random.default_rng(p.seed + 2)
        self._thrust_since: float | None = None  # scene time of the first non-neutral thrust

    # ---- dynamics --------------------------------------------------------------------------

    def step(self, sp: Setpoint, dt: float) -> None:
        """Integrate ``dt`` seconds under ``sp`` (speeds relax first-order towards sp·max)."""
        s, p = self.state, self.params
        if not dt > 0:
            return
        dt = min(dt, 0.5)  # a stalled caller must not teleport the vehicle
        if self._thrust_since is None and sp != NEUTRAL:
            self._thrust_since = s.t
        n = max(1, math.ceil(dt / 0.02))
        h = dt / n
        k = 1.0 - math.exp(-h / p.time_constant_s)
        targets = (sp.surge * p.max_surge_mps, sp.yaw * math.radians(p.max_yaw_rate_dps),
                   sp.heave * p.max_heave_mps)
        floor_limit = p.floor_depth_m - 0.4
        for _ in range(n):
            s.surge += (targets[0] - s.surge) * k
            s.yaw_rate += (targets[1] - s.yaw_rate) * k
            s.heave += (targets[2] - s.heave) * k
            s.yaw = (s.yaw + s.yaw_rate * h + math.pi) % (2.0 * math.pi) - math.pi
            nx = s.x + s.surge * math.cos(s.yaw) * h
            ny = s.y + s.surge * math.sin(s.yaw) * h
            nz = min(s.z + s.heave * h, floor_limit)
            gap = math.dist((nx, ny, nz), self.object) - self.radius
            if gap < p.min_standoff_m and gap < math.dist((s.x, s.y, s.z), self.object) \
                    - self.radius:
                s.surge = 0.0  # bumped against the buoy: stop, do not pass through
                nx, ny = s.x, s.y
            s.x, s.y, s.z = nx, ny, nz
        s.t += dt

    def intruder(self) -> np.ndarray | None:
        """The second diver's 33 world points now (scene ``intruder``), or None (not yet)."""
        p = self.params
        if not p.intruder or self._thrust_since is None:
            return None
        swum = (self.state.t - self._thrust_since - p.intruder_after_s) * p.intruder_speed_mps
        if swum < 0:
            return None
        line = _unit(np.array([self.object[0], self.object[1], 0.0]))
        across = np.array([-line[1], line[0], 0.0])
        side = p.intruder_side_m - min(swum, p.intruder_side_m)  # stops on the line
        hips = line * p.intruder_along_m + across * side + (0.0, 0.0, p.object_depth_m)
        facing = -line
        right = np.array([-facing[1], facing[0], 0.0])
        up = np.array([0.0, 0.0, -1.0])
        pts = np.zeros((NUM_LANDMARKS, 3))
        for i, (r, u, fw) in _BODY.items():
            pts[i] = hips + r * right + u * up + fw * facing
        for e, w in ((14, 16), (13, 15)):  # both arms hang down
            sh = pts[e - 2]
            pts[e], pts[w] = sh - 0.30 * up, sh - 0.57 * up
        pts[[18, 20, 22]] = pts[16] - 0.08 * up
        pts[[17, 19, 21]] = pts[15] - 0.08 * up
        return pts

    def persons(self, uv: np.ndarray, fwd: np.ndarray) -> np.ndarray:
        """What a person detector would report of the second diver: (N, 6) face box and mid-hip
        in pixels (N = 0 or 1)."""
        if not (fwd > 0.2).all():
            return np.zeros((0, 6))
        d = float(np.median(fwd))
        half = 0.18 * self.f / d  # the detector's box is about twice the head
        head = (uv[7] + uv[8]) / 2.0
        hip = (uv[23] + uv[24]) / 2.0
        row = np.array([[head[0] - half, head[1] - half, head[0] + half, head[1] + half,
                         hip[0], hip[1]]])
        inside = row[0, 2] > 0 and row[0, 0] < self.width and row[0, 3] > 0 and \
            row[0, 1] < self.height
        return row if inside else np.zeros((0, 6))

    # ---- projection ------------------------------------------------------------------------

    def camera_coords(self, pts: np.ndarray) -> np.ndarray:
        """World points (N, 3) → camera (forward, right, down)."""
        s = self.state
        d = np.asarray(pts, dtype=np.float64).reshape(-1, 3) - (s.x, s.y, s.z)
        c, sn = math.cos(s.yaw), math.sin(s.yaw)
        return np.stack([d[:, 0] * c + d[:, 1] * sn, -d[:, 0] * sn + d[:, 1] * c, d[:, 2]], 1)

    def project(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (N, 2) and forward distance (N,) of world points."""
        cam = self.camera_coords(pts)
        fwd = cam[:, 0]
        safe = np.where(fwd > 1e-6, fwd, 1e-6)
        uv = np.stack([self.cx + self.f * cam[:, 1] / safe, self.cy + self.f * cam[:, 2] / safe], 1)
        return uv, fwd

    def truth(self) -> SimTruth:
        (uv,), (fwd,) = self.project(self.object[None])
        dist = float(np.linalg.norm(self.camera_coords(self.object[None])[0]))
        state = dataclasses.replace(self.state)
        if fwd <= self.radius + 0.05:
            return SimTruth(None, None, 0.0, dist, 0.0, False, state)
        r = self.f * self.radius / fwd
        x0, y0 = max(math.floor(uv[0] - r), 0), max(math.floor(uv[1] - r), 0)
        x1 = min(math.ceil(uv[0] + r), self.width)
        y1 = min(math.ceil(uv[1] + r), self.height)
        box = (x0, y0, x1 - x0, y1 - y0) if x1 > x0 and y1 > y0 else None
        area = (box[2] * box[3]) / (self.width * self.height) if box else 0.0
        return SimTruth(box, (float(uv[0]), float(uv[1])), float(r), dist, area, False, state)

    # ---- rendering -------------------------------------------------------------------------

    def _haze(self, d: float) -> np.ndarray:
        """Per-channel transmission over ``d`` metres (red is absorbed fastest)."""
        v = self.params.visibility_m
        return np.exp(-d / v * np.array([0.7, 0.85, 1.1]))

    def _tint(self, bgr: tuple[float, float, float], d: float) -> tuple[float, ...]:
        k = self._haze(d)
        return tuple(float(c) for c in np.asarray(bgr) * k + HORIZON_WATER * (1.0 - k))

    def _background(self, img: np.ndarray) -> None:
        s, p = self.state, self.params
        col = round(s.yaw * self.f - self.cx) % self._period
        shift = round(self.f * s.z / 4.0)  # parallax of a background ~4 m away
        row = min(max(self._margin + shift, 0), 2 * self._margin)
        img[:] = self._pano[row : row + self.height, col : col + self.width]
        # Particles live in a box that wraps around the vehicle.
        lo, size = np.array([-5.0, -5.0, -3.0]), np.array([10.0, 10.0, 6.0])
        pos = np.array([s.x, s.y, s.z])
        rel = (self._particles - pos - lo) % size + lo + pos
        uv, fwd = self.project(rel)
        u, v = np.round(uv[:, 0]).astype(int), np.round(uv[:, 1]).astype(int)
        ok = (fwd > 0.3) & (u >= 0) & (u < self.width - 1) & (v >= 0) & (v < self.height - 1)
        gain = self._particle_gain[ok] * np.exp(-fwd[ok] / p.visibility_m)
        u, v = u[ok], v[ok]
        near = fwd[ok] < 1.5
        for du, dv in ((0, 0), (1, 0), (0, 1), (1, 1)):
            sel = slice(None) if (du, dv) == (0, 0) else near
            uu, vv, g = u[sel] + du, v[sel] + dv, gain[sel]
            img[vv, uu] = np.minimum(img[vv, uu].astype(np.int16) + g[:, None].astype(np.int16),
                                     255).astype(np.uint8)

    def _draw_buoy(self, img: np.ndarray, truth: SimTruth) -> None:
        if truth.object_centre is None:
            return
        cu, cv = truth.object_centre
        r = truth.object_radius_px
        # The anchor line to the floor.
        bottom = self.object + (0.0, 0.0, self.radius)
        anchor = np.array([self.object[0], self.object[1], self.params.floor_depth_m])
        (b_uv, a_uv), fwd = self.project(np.stack([bottom, anchor]))
        if fwd.min() > 0.2:
            thick = max(1, round(self.f * 0.015 / fwd.mean()))
            cv2.line(img, _pt(b_uv), _pt(a_uv), self._tint((40, 55, 50), float(fwd.mean())),
                     thick, cv2.LINE_AA, 4)
        size = max(3, round(2 * r))
        x0, y0 = round(cu - size / 2.0), round(cv - size / 2.0)
        x1, y1 = x0 + size, y0 + size
        cx0, cy0 = max(x0, 0), max(y0, 0)
        cx1, cy1 = min(x1, self.width), min(y1, self.height)
        if cx1 <= cx0 or cy1 <= cy0:
            return
        interp = cv2.INTER_AREA if size < self._sprite.shape[0] else cv2.INTER_LINEAR
        spr = cv2.resize(self._sprite, (size, size), interpolation=interp)
        alpha = cv2.resize(self._alpha, (size, size), interpolation=interp)
        spr = spr[cy0 - y0 : cy1 - y0, cx0 - x0 : cx1 - x0]
        alpha = alpha[cy0 - y0 : cy1 - y0, cx0 - x0 : cx1 - x0, None]
        k = self._haze(truth.object_distance_m).astype(np.float32)
        spr = spr * k + (HORIZON_WATER * (1.0 - k)).astype(np.float32)
        roi = img[cy0:cy1, cx0:cx1]
        roi[:] = (roi + (spr - roi) * alpha).astype(np.uint8)

    def _draw_diver(self, img: np.ndarray, uv: np.ndarray, fwd: np.ndarray) -> None:
        d = float(np.median(fwd))
        px = self.f / d  # pixels per metre at the diver

        def th(m: float) -> int:
            return max(1, round(m * px))

        suit = self._tint((38, 36, 34), d)
        suit_light = self._tint((60, 58, 56), d)
        fin = self._tint((70, 45, 30), d)
        mask = self._tint((170, 160, 140), d)
        torso = np.array([uv[11], uv[12], uv[24], uv[23]])
        centre = torso.mean(axis=0)
        torso = centre + (torso - centre) * 1.15
        cv2.fillConvexPoly(img, _pts(torso), suit, cv2.LINE_AA, 4)
        for a, b, m in _LIMBS:
            cv2.line(img, _pt(uv[a]), _pt(uv[b]), suit if a != 12 else suit_light, th(m),
                     cv2.LINE_AA, 4)
        for ankle, toe in ((27, 31), (28, 32)):
            tip = uv[ankle] + (uv[toe] - uv[ankle]) * 2.2
            cv2.line(img, _pt(uv[ankle]), _pt(tip), fin, th(0.09), cv2.LINE_AA, 4)
        for w, idx in ((15, 19), (16, 20)):
            cv2.circle(img, _pt(uv[w]), th(0.045) * 16, suit, -1, cv2.LINE_AA, 4)
            cv2.line(img, _pt(uv[w]), _pt(uv[idx]), suit, th(0.03), cv2.LINE_AA, 4)
        head = (uv[7] + uv[8]) / 2.0
        head[1] -= 0.03 * px
        cv2.circle(img, _pt(head), th(0.12) * 16, suit, -1, cv2.LINE_AA, 4)
        eyes = (uv[2] + uv[5]) / 2.0
        axes = (max(1, round(0.07 * px)) * 16, max(1, round(0.04 * px)) * 16)
        cv2.ellipse(img, _pt(eyes), axes, 0.0, 0.0, 360.0, mask, -1, cv2.LINE_AA, 4)

    def landmarks(self, uv: np.ndarray, fwd: np.ndarray) -> np.ndarray | None:
        """What a good pose model would report: (33, 3) x, y, visibility, or None if unseen."""
        torso_in = [
            fwd[i] > 0.2 and 0 <= uv[i, 0] < self.width and 0 <= uv[i, 1] < self.height
            for i in _TORSO
        ]
        if (fwd <= 0.2).any() or sum(torso_in) < 3:
            return None
        p = self.params
        out = np.empty((NUM_LANDMARKS, 3))
        out[:, :2] = uv + self._jitter.normal(0.0, p.landmark_jitter_px, (NUM_LANDMARKS, 2))
        vis = np.clip(_VISIBILITY + self._jitter.normal(0.0, 0.02, NUM_LANDMARKS), 0.0, 1.0)
        inside = (out[:, 0] >= 0) & (out[:, 0] < self.width) & (out[:, 1] >= 0) & \
            (out[:, 1] < self.height)
        out[:, 2] = np.where(inside, vis, vis * 0.15)
        return out

    def render(self) -> tuple[np.ndarray, np.ndarray | None, SimTruth]:
        """The frame for the current state, the scripted landmarks and the ground truth."""
        return self.render_all()[:3]

    def render_all(self) -> tuple[np.ndarray, np.ndarray | None, SimTruth, np.ndarray]:
        """:meth:`render` and the scripted person detections of the second diver (N, 6)."""
        img = np.empty((self.height, self.width, 3), np.uint8)
        self._background(img)
        truth = self.truth()
        uv, fwd = self.project(self.diver)
        diver_drawn = bool((fwd > 0.2).all())
        # Far to near: buoy, divers.
        layers: list[tuple[float, Callable[[], None]]] = [
            (truth.object_distance_m, lambda: self._draw_buoy(img, truth))]
        if diver_drawn:
            layers.append((float(np.median(fwd)), lambda: self._draw_diver(img, uv, fwd)))
        persons = np.zeros((0, 6))
        other = self.intruder()
        if other is not None:
            ouv, ofwd = self.project(other)
            if (ofwd > 0.2).all():
                layers.append((float(np.median(ofwd)),
                               lambda: self._draw_diver(img, ouv, ofwd)))
                persons = self.persons(ouv, ofwd)
        for _d, draw in sorted(layers, key=lambda layer: -layer[0]):
            draw()
        cv2.multiply(img, self._vignette, dst=img, scale=1.0 / 255.0)
        ox, oy = self._grain_rng.integers(0, GRAIN_PAD, 2)
        add_grain(img, self._grain, int(ox), int(oy))
        lms = self.landmarks(uv, fwd) if diver_drawn else None
        face = None
        if len(persons):
            x0, y0, x1, y1 = (round(float(v)) for v in persons[0, :4])
            face = (x0, y0, x1 - x0, y1 - y0)
        truth = dataclasses.replace(truth, diver_visible=lms is not None, intruder_box=face)
        return img, lms, truth, persons


def _pt(p: np.ndarray) -> tuple[int, int]:
    """A point in 1/16 px for OpenCV's ``shift=4`` sub-pixel drawing."""
    return round(float(p[0]) * 16.0), round(float(p[1]) * 16.0)


def _pts(p: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(p) * 16.0).astype(np.int32)


# --------------------------------------------------------------------------------------------
# The camera
# --------------------------------------------------------------------------------------------


class SimCamera(CameraSource):
    """The simulated scene as a camera; ``thrust()`` (thread-safe) closes the loop."""

    def __init__(
        self,
        cfg: CameraConfig,
        *,
        thrust: Callable[[], Setpoint] | None = None,
        params: SimParams | None = None,
        clock: Clock = time.monotonic,
        sleep: Sleep = time.sleep,
    ) -> None:
        super().__init__()
        self.cfg = cfg
        self.name = "sim"
        self._thrust = thrust or (lambda: NEUTRAL)
        self._clock = clock
        self._sleep = sleep
        if params is None:
            params = SimParams(intruder=cfg.sim_scene == "intruder")
        self.scene = SimScene(cfg.width, cfg.height, params)
        self._open = False
        self._pacer: Pacer | None = None
        self._last_t: float | None = None
        self.last_truth: SimTruth = self.scene.truth()
        with self._stats_lock:
            self._stats.width, self._stats.height, self._stats.fps = cfg.width, cfg.height, cfg.fps

    @property
    def is_open(self) -> bool:
        return self._open

    @property
    def params(self) -> SimParams:
        return self.scene.params

    def open(self) -> None:
        self._open = True
        self._pacer = Pacer(self.cfg.fps, self._clock, self._sleep) if self.cfg.realtime else None
        self._last_t = None
        self._count(opens=1)
        # The scripted landmarks are announced once, by the perception worker that uses them.
        log.info("sim camera %dx%d at %g fps: a drawn scene; objects, tracking and control "
                 "are real", self.cfg.width, self.cfg.height, self.cfg.fps)

    def close(self) -> None:
        self._open = False

    def read(self, timeout: float) -> CameraFrame | None:
        if not self._open:
            raise CameraError("sim: camera is not open")
        if self._pacer is not None:
            if not self._pacer.wait(timeout):
                return None
            self._pacer.advance()
        now = self._clock()
        dt = 0.0 if self._last_t is None else now - self._last_t
        self._last_t = now
        return self._frame(self._thrust(), dt, now)

    def step(self, dt: float, setpoint: Setpoint | None = None) -> CameraFrame:
        """Deterministic mode: advance ``dt`` simulated seconds, render; ``t`` is sim time.

        ``setpoint`` overrides ``thrust()`` for this step.
        """
        sp = setpoint if setpoint is not None else self._thrust()
        return self._frame(sp, dt, None)

    def _frame(self, sp: Setpoint, dt: float, t: float | None) -> CameraFrame:
        self.scene.step(sp, dt)
        image, lms, truth, persons = self.scene.render_all()
        self.last_truth = truth
        self._count(captured=1, delivered=1)
        return CameraFrame(self._next_index(), self.scene.state.t if t is None else t, image,
                           "sim", lms, persons)


__all__ = [
    "NUM_LANDMARKS",
    "SimCamera",
    "SimParams",
    "SimScene",
    "SimTruth",
    "VehicleState",
]
