"""A scripted camera: frames rendered from a JSONL file of observations, for deterministic tests.

The hardware-in-the-loop tests must drive the whole mission (pointing → pose → target →
approach → arrived) and its fault paths the same way on every run, on a loaded machine.  The
simulated scene closes the loop through the vehicle's dynamics, so its timing depends on the
machine; a script does not.  Each line of the script is a keyframe::

    {"t": 0.0, "landmarks": [[x, y, visibility], ...33] | null, "object": [x, y, w, h] | null}

* ``t``: script time in seconds, non-decreasing.  Frame ``n`` shows script time ``n / fps``
  (frames delivered since the start, across reopens), so frame ``n`` always has the same pixels
  whatever the load; ``camera.realtime`` paces delivery at ``camera.fps``.
* ``landmarks``: the diver's 33 BlazePose landmarks in pixels, attached to the frame as
  ``CameraFrame.landmarks`` (the daemon then uses them in place of the pose model, and logs
  that), held until the next keyframe.  Absent or null: no diver in view.
* ``persons`` (optional): the people a person detector would find, each ``[x0, y0, x1, y1,
  hip_x, hip_y]`` (face box and mid-hip, pixels), held until the next keyframe, as
  ``CameraFrame.persons`` (the daemon uses them in place of the detector, which cannot see a
  drawing; the scripted diver counts as one by their landmarks). Not drawn.
* ``object``: the box of the thing the diver points at.  It is *drawn* (a saturated orange
  disc with a dark centre, on a plain grey frame), so SIFT finds it and CAMShift tracks it for
  real; between two keyframes that both have an object, the box is interpolated linearly.
* ``frozen`` (optional, true): from this keyframe on the camera repeats its last picture, byte
  for byte, while frames keep arriving on time (a driver re-sending its last buffer).
  Otherwise every frame carries a little sensor grain (a fixed pattern shifted by the frame
  number, so frame ``n`` still always has the same pixels), as a live sensor does.
* ``outage_s`` (optional): at this keyframe the camera goes dead for that many seconds of wall
  time (``null``: for ever): ``read`` returns nothing (a hung device) and ``open`` fails (an
  unplugged one).  Afterwards frames resume at this keyframe.  This is how tests stall the
  frame pipeline (a file source that ends stops the daemon instead).

At the end of the script the source loops (``camera.loop``) or ends the stream.  A script that
cannot be read or parsed is a :class:`~dipd.sources.camera.CameraError` naming the file and
line, raised when the source is built, so the daemon exits before any device is opened.
"""

from __future__ import annotations

import json
import logging
import math
import time
from bisect import bisect_right
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from dipd.config import CameraConfig
from dipd.sources.camera import (
    CameraError,
    CameraFrame,
    CameraSource,
    Clock,
    EndOfStream,
    Pacer,
    Sleep,
)
from dipd.sources.grain import PAD as GRAIN_PAD
from dipd.sources.grain import add_grain, grain_pattern

log = logging.getLogger(__name__)

NUM_LANDMARKS = 33
BACKGROUND_BGR = (112, 112, 112)  # grey: no hue for CAMShift, no texture for SIFT
OBJECT_BGR = (20, 110, 245)  # saturated orange
MARK_BGR = (25, 25, 25)  # the dark centre: a strong, well-placed SIFT blob
MARK_RATIO = 0.22  # centre mark radius / object radius
GRAIN = 3  # sensor grain, peak-to-peak grey levels (a live sensor never repeats a frame)
GRAIN_SEED = 12345

Box = tuple[float, float, float, float]


@dataclass(frozen=True)
class Keyframe:
    """One parsed line of a script."""

    t: float
    landmarks: np.ndarray | None  # (33, 3) x, y, visibility in pixels
    box: Box | None
    outage_s: float | None = None  # None: no outage at this keyframe
    outage_forever: bool = False
    frozen: bool = False  # from here on the camera repeats its last picture
    persons: np.ndarray | None = None  # (N, 6) face box and mid-hip of each scripted person


def _number_list(value: Any, n: int, what: str) -> list[float]:
    if not isinstance(value, list) or len(value) != n:
        raise ValueError(f"{what} must be a list of {n} numbers")
    out = []
    for v in value:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"{what} must be a list of {n} finite numbers, got {value!r}")
        out.append(float(v))
    return out


def parse_keyframe(record: Any) -> Keyframe:
    """A :class:`Keyframe` from one decoded JSON line; ``ValueError`` says what is wrong."""
    if not isinstance(record, dict):
        raise ValueError("each line must be a JSON object")
    unknown = set(record) - {"t", "landmarks", "object", "outage_s", "frozen", "persons"}
    if unknown:
        raise ValueError(f"unknown key(s) {sorted(unknown)} "
                         "(t, landmarks, object, persons, outage_s, frozen)")
    frozen = record.get("frozen", False)
    if not isinstance(frozen, bool):
        raise ValueError(f"frozen must be true or false, got {frozen!r}")
    if "t" not in record:
        raise ValueError("missing 't' (script time, seconds)")
    (t,) = _number_list([record["t"]], 1, "t")
    if t < 0:
        raise ValueError(f"t must be >= 0, got {t}")
    lms = record.get("landmarks")
    landmarks = None
    if lms is not None:
        if not isinstance(lms, list) or len(lms) != NUM_LANDMARKS:
            raise ValueError(f"landmarks must be {NUM_LANDMARKS} [x, y, visibility] triples")
        landmarks = np.array([_number_list(p, 3, "a landmark") for p in lms], dtype=np.float64)
    obj = record.get("object")
    box = None
    if obj is not None:
        x, y, w, h = _number_list(obj, 4, "object")
        if w <= 0 or h <= 0:
            raise ValueError(f"object width and height must be positive, got {obj!r}")
        box = (x, y, w, h)
    outage_s, forever = None, False
    if "outage_s" in record:
        value = record["outage_s"]
        if value is None:
            forever = True
        else:
            (outage_s,) = _number_list([value], 1, "outage_s")
            if outage_s <= 0:
                raise ValueError(f"outage_s must be positive (or null: for ever), got {value}")
    people = record.get("persons")
    persons = None
    if people is not None:
        if not isinstance(people, list):
            raise ValueError("persons must be a list of [x0, y0, x1, y1, hip_x, hip_y]")
        persons = np.array([_number_list(p, 6, "a person") for p in people],
                           dtype=np.float64).reshape(-1, 6)
        if ((persons[:, 2] <= persons[:, 0]) | (persons[:, 3] <= persons[:, 1])).any():
            raise ValueError(f"a person's face box must have x1 > x0 and y1 > y0: {people!r}")
    return Keyframe(t, landmarks, box, outage_s, forever, frozen, persons)


def load_script(path: str | Path) -> list[Keyframe]:
    """Every keyframe of a JSONL script; blank lines and lines starting with # are skipped."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise CameraError(f"{p}: cannot read the camera script ({exc.strerror or exc})") from None
    frames: list[Keyframe] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        try:
            kf = parse_keyframe(json.loads(line))
        except (ValueError, json.JSONDecodeError) as exc:
            raise CameraError(f"{p}:{lineno}: bad camera script line: {exc}") from None
        if frames and kf.t < frames[-1].t:
            raise CameraError(f"{p}:{lineno}: t {kf.t} goes back in time "
                              f"(previous {frames[-1].t})")
        frames.append(kf)
    if not frames:
        raise CameraError(f"{p}: the camera script has no keyframes")
    return frames


def add_frame_grain(img: np.ndarray, n: int) -> np.ndarray:
    """Frame ``n``'s sensor grain on ``img`` (in place): deterministic, different per frame."""
    h, w = img.shape[:2]
    ox, oy = (n * 7) % GRAIN_PAD, (n * 13 + n // GRAIN_PAD) % GRAIN_PAD
    return add_grain(img, grain_pattern(w, h, GRAIN, GRAIN_SEED), ox, oy)


def render(width: int, height: int, box: Box | None) -> np.ndarray:
    """A grey frame with the object drawn as an orange disc (an ellipse) inscribed in ``box``."""
    img = np.empty((height, width, 3), np.uint8)
    img[:] = BACKGROUND_BGR
    if box is not None:
        x, y, w, h = box
        centre = (round((x + w / 2.0) * 16), round((y + h / 2.0) * 16))
        axes = (max(1, round(w / 2.0 * 16)), max(1, round(h / 2.0 * 16)))
        cv2.ellipse(img, centre, axes, 0.0, 0.0, 360.0, OBJECT_BGR, -1, cv2.LINE_AA, 4)
        mark = (max(1, round(axes[0] * MARK_RATIO)), max(1, round(axes[1] * MARK_RATIO)))
        cv2.ellipse(img, centre, mark, 0.0, 0.0, 360.0, MARK_BGR, -1, cv2.LINE_AA, 4)
    return img


class Script:
    """The keyframes and what they show at any script time (pure, no clock)."""

    def __init__(self, keyframes: list[Keyframe]) -> None:
        if not keyframes:
            raise ValueError("a script needs at least one keyframe")
        self.keyframes = keyframes
        self._times = [k.t for k in keyframes]

    @property
    def duration(self) -> float:
        return self._times[-1]

    def index_at(self, t: float) -> int:
        """The keyframe in force at script time ``t`` (the last one with ``kf.t <= t``)."""
        return max(bisect_right(self._times, t) - 1, 0)

    def at(self, t: float) -> tuple[np.ndarray | None, Box | None]:
        """Landmarks and (interpolated) object box at script time ``t``."""
        i = self.index_at(t)
        kf = self.keyframes[i]
        box = kf.box
        if box is not None and i + 1 < len(self.keyframes):
            nxt = self.keyframes[i + 1]
            span = nxt.t - kf.t
            if nxt.box is not None and span > 0:
                a = min(max((t - kf.t) / span, 0.0), 1.0)
                x, y, w, h = (b0 + (b1 - b0) * a for b0, b1 in zip(box, nxt.box, strict=True))
                box = (x, y, w, h)
        return kf.landmarks, box


class ScriptedCamera(CameraSource):
    """A :class:`CameraSource` playing a :class:`Script` (``camera.source: script``)."""

    def __init__(self, cfg: CameraConfig, *, clock: Clock = time.monotonic,
                 sleep: Sleep = time.sleep) -> None:
        super().__init__()
        if not cfg.path:
            raise CameraError("camera.path is empty: a script source needs a JSONL script")
        self.cfg = cfg
        self.name = f"script:{cfg.path}"
        self.script = Script(load_script(cfg.path))
        self._clock = clock
        self._sleep = sleep
        self._open = False
        self._pacer: Pacer | None = None
        self._n = 0  # frames delivered in this pass of the script
        self._outages_done: set[int] = set()  # keyframes whose outage has been served
        self._outage_until: float | None = None  # wall (monotonic) end of the current outage
        self._outage_kf: int | None = None
        self._last_image: np.ndarray | None = None  # what a "frozen" keyframe repeats
        with self._stats_lock:
            self._stats.width, self._stats.height, self._stats.fps = cfg.width, cfg.height, cfg.fps

    @property
    def is_open(self) -> bool:
        return self._open

    @property
    def script_time(self) -> float:
        """The script time of the next frame."""
        return self._n / self.cfg.fps

    def _in_outage(self) -> bool:
        if self._outage_kf is None:
            return False
        if self._outage_until is not None and self._clock() >= self._outage_until:
            self._outages_done.add(self._outage_kf)
            self._outage_kf, self._outage_until = None, None
            log.info("%s: scripted outage over", self.name)
            return False
        return True

    def open(self) -> None:
        if self._in_outage():
            left = "for ever" if self._outage_until is None else \
                f"another {self._outage_until - self._clock():.1f} s"
            raise CameraError(f"{self.name}: scripted camera outage ({left})")
        self._open = True
        self._pacer = Pacer(self.cfg.fps, self._clock, self._sleep) if self.cfg.realtime \
            else None
        self._count(opens=1)
        log.info("%s: %d keyframes over %.1f s at %g fps%s; the diver's landmarks are SCRIPTED",
                 self.name, len(self.script.keyframes), self.script.duration, self.cfg.fps,
                 ", looping" if self.cfg.loop else "")

    def close(self) -> None:
        self._open = False
        self._pacer = None

    def read(self, timeout: float) -> CameraFrame | None:
        if not self._open:
            raise CameraError(f"{self.name}: camera is not open")
        if self._in_outage():
            self._hang(timeout)
            return None
        t = self.script_time
        if t > self.script.duration:
            if not self.cfg.loop:
                raise EndOfStream(f"{self.cfg.path}: end of the script")
            self._n, t = 0, 0.0
            self._outages_done.clear()
        i = self.script.index_at(t)
        kf = self.script.keyframes[i]
        if (kf.outage_s is not None or kf.outage_forever) and i not in self._outages_done:
            self._outage_kf = i
            self._outage_until = None if kf.outage_forever else self._clock() + kf.outage_s
            log.warning("%s: scripted camera outage at script time %.2f s (%s)", self.name,
                        t, "for ever" if kf.outage_forever else f"{kf.outage_s:g} s")
            self._hang(timeout)
            return None
        if self._pacer is not None:
            if not self._pacer.wait(timeout):
                return None
            self._pacer.advance()
        landmarks, box = self.script.at(t)
        if kf.frozen and self._last_image is not None:
            image = self._last_image.copy()  # a stuck driver: the same buffer again
        else:
            image = add_frame_grain(render(self.cfg.width, self.cfg.height, box), self._n)
            self._last_image = image
        self._n += 1
        self._count(captured=1, delivered=1)
        persons = kf.persons.copy() if kf.persons is not None else np.zeros((0, 6))
        return CameraFrame(self._next_index(), self._clock(), image, f"script@{t:.3f}",
                           None if landmarks is None else landmarks.copy(), persons)

    def _hang(self, timeout: float) -> None:
        """What a hung device does: nothing arrives within the read timeout."""
        wait = timeout if self._outage_until is None else \
            min(timeout, max(self._outage_until - self._clock(), 0.0))
        if wait > 0:
            self._sleep(wait)




def pointing_pose(target: tuple[float, float], shoulder: tuple[float, float] = (150.0, 200.0),
                  *, visibility: float = 0.9, forearm: float = 50.0) -> list[list[float]]:
    """33 landmarks of an upright diver whose straight right arm points at ``target`` (pixels).

    For writing scripts: it passes the pose gate (visible, extended, out from the body, steady
    when repeated) and its area of interest is centred on the ray from the shoulder to the
    target.  The diver's right shoulder is at ``shoulder``; the torso lies to its left.
    """
    sx, sy = shoulder
    d = np.array(target, dtype=np.float64) - (sx, sy)
    n = float(np.hypot(*d))
    if n <= 2 * forearm:
        raise ValueError(f"target {target} is within the arm's reach of the shoulder {shoulder}")
    u = d / n
    pts = np.zeros((NUM_LANDMARKS, 2))
    width, torso = 60.0, 120.0
    head = (sx - width / 2, sy - 45.0)
    for i in range(11):  # face: nose, eyes, ears, mouth around the head centre
        pts[i] = (head[0] + (i % 5 - 2) * 6.0, head[1] + (i // 5 - 1) * 6.0)
    pts[11] = (sx - width, sy)  # left shoulder
    pts[12] = (sx, sy)  # right shoulder
    pts[13] = (sx - width - 8, sy + 55)  # left arm hangs down
    pts[15] = (sx - width - 10, sy + 105)
    pts[17], pts[19], pts[21] = (pts[15] + (0, 12)), (pts[15] + (3, 14)), (pts[15] + (5, 8))
    elbow = np.array((sx, sy)) + forearm * u  # a straight arm: upper arm = forearm
    wrist = elbow + forearm * u
    pts[14], pts[16] = elbow, wrist
    side = np.array((-u[1], u[0]))
    pts[18], pts[20], pts[22] = wrist + 10 * u - 4 * side, wrist + 16 * u, wrist + 8 * u + 5 * side
    pts[23], pts[24] = (sx - width + 10, sy + torso), (sx - 10, sy + torso)  # hips
    pts[25], pts[26] = pts[23] + (0, 70), pts[24] + (0, 70)  # knees
    pts[27], pts[28] = pts[25] + (0, 70), pts[26] + (0, 70)  # ankles
    pts[29], pts[30] = pts[27] + (-4, 8), pts[28] + (4, 8)  # heels
    pts[31], pts[32] = pts[27] + (0, 25), pts[28] + (0, 25)  # fin tips
    return [[round(float(x), 2), round(float(y), 2), visibility] for x, y in pts]


def cancel_pose(landmarks: list[list[float]]) -> list[list[float]]:
    """``landmarks`` (e.g. a :func:`pointing_pose`) with both forearms raised above the head:
    the cancel gesture (docs/daemon.md)."""
    pts = np.array(landmarks, dtype=np.float64)
    width = float(np.hypot(*(pts[11, :2] - pts[12, :2])))
    for sh, el, wr, hand in ((11, 13, 15, (17, 19, 21)), (12, 14, 16, (18, 20, 22))):
        out = -1.0 if sh == 11 else 1.0  # left shoulder is image-left of the right one here
        out = out if pts[11, 0] < pts[12, 0] else -out
        pts[el, :2] = pts[sh, :2] + (out * 0.3 * width, -0.8 * width)
        pts[wr, :2] = pts[el, :2] + (0.0, -0.8 * width)
        for i in hand:
            pts[i, :2] = pts[wr, :2] + (0.0, -0.15 * width)
    return [[round(float(x), 2), round(float(y), 2), float(v)] for x, y, v in pts]


__all__ = ["Keyframe", "Script", "ScriptedCamera", "cancel_pose", "load_script",
           "parse_keyframe", "pointing_pose", "render"]
