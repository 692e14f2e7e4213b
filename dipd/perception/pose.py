"""BlazePose on onnxruntime: detect a person, then track their landmarks frame to frame.

In video mode the detector runs only to (re)acquire a person: each frame's landmarks give the
next frame's ROI, which is what makes the pipeline about as fast as the landmark network alone.
Video mode is MediaPipe 0.10.14's (graphs ``pose_landmark_cpu`` and ``pose_landmark_filtering``):

* the 33 landmarks are One-Euro filtered (min cutoff 0.05 Hz, beta 80, derivative cutoff 1 Hz)
  and their visibilities low-pass filtered (alpha 0.1);
* the two auxiliary landmarks are One-Euro filtered more heavily (0.01 Hz, beta 10) and give
  the next frame's ROI;
* both One-Euro filters measure speed relative to the object's scale, the side of the
  alignment rect of the *unfiltered* auxiliary landmarks (twice their distance);
* the filters restart with each new detection.

When the pose-presence score drops below ``min_presence`` the track is dropped and the detector
runs again *on the same frame*, so a lost diver costs one detector call rather than one frame
(MediaPipe waits for the next frame).  Static mode detects on every frame and never smooths,
as MediaPipe's ``static_image_mode`` does.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dipd.config import PoseConfig
from dipd.errors import ModelError
from dipd.perception.blazepose import (
    DETECTOR_OUTPUTS,
    DETECTOR_PIXELS,
    LANDMARK_OUTPUTS,
    LANDMARK_PIXELS,
    LandmarkModel,
    PoseDetection,
    PoseDetector,
    Roi,
    roi_from_keypoints,
)
from dipd.perception.filters import LowPassFilter, OneEuroFilter
from dipd.perception.models import OnnxModel, model_file, resolve_models_dir

log = logging.getLogger(__name__)

NUM_BODY_LANDMARKS = 33
# MediaPipe's min_allowed_object_scale: below it the landmarks pass through unsmoothed.
MIN_OBJECT_SCALE = 1e-6
LANDMARK_NAMES = (
    "nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner", "right_eye",
    "right_eye_outer", "left_ear", "right_ear", "mouth_left", "mouth_right", "left_shoulder",
    "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_pinky",
    "right_pinky", "left_index", "right_index", "left_thumb", "right_thumb", "left_hip",
    "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle", "left_heel",
    "right_heel", "left_foot_index", "right_foot_index",
)  # fmt: skip
# Skeleton edges for drawing (MediaPipe's POSE_CONNECTIONS).
POSE_CONNECTIONS = (
    (0, 1), (1, 2), (2, 3), (3, 7), (0, 4), (4, 5), (5, 6), (6, 8), (9, 10), (11, 12),
    (11, 13), (13, 15), (15, 17), (15, 19), (15, 21), (17, 19), (12, 14), (14, 16), (16, 18),
    (16, 20), (16, 22), (18, 20), (11, 23), (12, 24), (23, 24), (23, 25), (24, 26), (25, 27),
    (26, 28), (27, 29), (28, 30), (29, 31), (30, 32), (27, 31), (28, 32),
)  # fmt: skip


@dataclass(frozen=True)
class Pose:
    """One person's pose in one frame, in image pixels."""

    landmarks: np.ndarray  # (33, 5): x, y, z, visibility, presence
    presence: float  # the landmark model's pose-presence score
    roi: Roi  # where the landmark model looked
    detection: PoseDetection | None  # set when the detector produced this frame's ROI

    @property
    def xy(self) -> np.ndarray:
        return self.landmarks[:, :2]

    @property
    def visibility(self) -> np.ndarray:
        return self.landmarks[:, 3]


def open_models(cfg: PoseConfig) -> tuple[OnnxModel, OnnxModel]:
    """The detector and landmark sessions as the pose stage runs them: cut to the outputs it
    reads, taking uint8 BGR crops, the landmark model at ``pose.runtime.precision``."""
    models_dir = resolve_models_dir(cfg.models_dir)
    notice = models_dir / "NOTICE"
    det = OnnxModel(models_dir / cfg.detector_model, cfg.runtime, notice, keep=DETECTOR_OUTPUTS,
                    pixels=DETECTOR_PIXELS)
    lmk_file = models_dir / model_file(cfg.landmark_model, cfg.runtime.precision)
    if cfg.runtime.precision != "fp32" and not lmk_file.is_file():
        raise ModelError(f"{lmk_file}: model file not found (pose.runtime.precision: "
                         f"{cfg.runtime.precision}; build it with make models-int8)")
    if cfg.runtime.precision == "int8":
        log.warning("%s: int8 landmark model; its measured parity with MediaPipe fails "
                    "(docs/eval.md, int8): for experiments, not for the water", lmk_file.name)
    lmk = OnnxModel(lmk_file, cfg.runtime, notice, keep=LANDMARK_OUTPUTS, pixels=LANDMARK_PIXELS,
                    full=models_dir / cfg.landmark_model)
    return det, lmk


class BlazePose:
    """The two-stage BlazePose pipeline with tracking (video mode) or without (static mode)."""

    def __init__(self, cfg: PoseConfig, *, static: bool = False, warm_up: bool = True) -> None:
        det, lmk = open_models(cfg)
        self.detector = PoseDetector(det, cfg.min_detection_confidence)
        self.landmarker = LandmarkModel(lmk)
        self.cfg = cfg
        self.static = static
        self.detector_runs = 0
        self.landmark_runs = 0
        self._roi: Roi | None = None
        self._roi_filter = OneEuroFilter(
            cfg.roi_min_cutoff, cfg.roi_beta, cfg.roi_derivative_cutoff
        )
        self._landmark_filter = OneEuroFilter(
            cfg.landmark_min_cutoff, cfg.landmark_beta, cfg.landmark_derivative_cutoff
        )
        self._visibility_filter = LowPassFilter(cfg.visibility_alpha)
        self._frame_index = 0
        if warm_up:
            det.warm_up()
            lmk.warm_up()

    @property
    def models_dir(self) -> Path:
        return self.detector.model.path.parent

    def reset(self) -> None:
        """Forget the track: the next frame starts with the detector."""
        self._roi = None
        self._roi_filter.reset()
        self._landmark_filter.reset()
        self._visibility_filter.reset()

    def detect(self, frame_bgr: np.ndarray) -> list[PoseDetection]:
        self.detector_runs += 1
        return self.detector(frame_bgr)

    def process(self, frame_bgr: np.ndarray, t: float | None = None) -> Pose | None:
        """Landmarks of the (most confident) person in a BGR frame, or None.

        ``t`` is the frame's monotonic time in seconds (for smoothing); without it frames are
        taken to be 1/30 s apart.
        """
        if t is None:
            t = self._frame_index / 30.0
        self._frame_index += 1
        if self.static or self._roi is None:
            return self._from_detection(frame_bgr, t)
        pose = self._landmarks(frame_bgr, self._roi, None, t)
        if pose is None:  # lost the track: re-acquire on this same frame
            return self._from_detection(frame_bgr, t)
        return pose

    def _from_detection(self, frame_bgr: np.ndarray, t: float) -> Pose | None:
        self.reset()
        detections = self.detect(frame_bgr)
        if not detections:
            return None
        best = detections[0]
        return self._landmarks(frame_bgr, best.roi(), best, t)

    def _landmarks(
        self, frame_bgr: np.ndarray, roi: Roi, detection: PoseDetection | None, t: float
    ) -> Pose | None:
        self.landmark_runs += 1
        out = self.landmarker(frame_bgr, roi)
        if out.presence < self.cfg.min_presence:
            self.reset()
            return None
        body = out.landmarks[:NUM_BODY_LANDMARKS].copy()
        if not self.static:
            aux = out.landmarks[NUM_BODY_LANDMARKS : NUM_BODY_LANDMARKS + 2, :2]
            if self.cfg.smoothing:
                body, aux = self._smooth(body, aux, t)
            self._roi = roi_from_keypoints(aux[0], aux[1])
        return Pose(body, out.presence, roi, detection)

    def _smooth(
        self, body: np.ndarray, aux: np.ndarray, t: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """MediaPipe's pose_landmark_filtering on one frame: (33, 5) landmarks, (2, 2) aux."""
        body[:, 3] = self._visibility_filter(body[:, 3])
        # The object scale: the side of the alignment rect of the raw auxiliary keypoints (in
        # Python floats: np.hypot on numpy scalars took 30 µs a frame here, cold; this 10).
        (x0, y0), (x1, y1) = aux.tolist()
        scale = 2.0 * math.hypot(x1 - x0, y1 - y0)
        if scale < MIN_OBJECT_SCALE:
            return body, aux
        body[:, :3] = self._landmark_filter(body[:, :3], t, 1.0 / scale)
        return body, self._roi_filter(aux, t, 1.0 / scale)
