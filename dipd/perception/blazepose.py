"""The two BlazePose networks and the maths around them: ROIs, anchors, decoding, refinement.

This follows MediaPipe 0.10.14's CPU graphs (``pose_detection_cpu``, ``pose_landmark_by_roi``)
so that dipd's landmarks agree with MediaPipe's own to a few pixels:

* detector: 224×224 RGB in [−1, 1], the whole frame letterboxed (black borders); 2254 SSD
  anchors; box + 4 keypoints per anchor; sigmoid scores; weighted NMS at IoU 0.3;
* ROI: centre = keypoint 0 (mid-hip), side = 2·|kp1 − kp0|·1.25, rotated so that kp0 → kp1
  points up;
* landmark model: the rotated ROI cropped to 256×256 RGB in [0, 1] with replicated borders;
  39 landmarks × (x, y, z, visibility logit, presence logit), refined by a 9×9 weighted mean
  over the sigmoid of their heatmaps.

Both sessions take the warped uint8 BGR crop itself: the colour order and the value range are
folded into each network's first convolution at load (:mod:`dipd.perception.pixel_input`).

All coordinates leave this module in image pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from dipd.errors import ModelError
from dipd.perception.models import OnnxModel, OutputSpec
from dipd.perception.pixel_input import PixelScaling

DETECTOR_SIZE = 224
LANDMARK_SIZE = 256
NUM_LANDMARKS = 39  # 33 body landmarks + 6 auxiliary: 33–34 give the next ROI, 35–38 unused
ROI_SCALE = 1.25
# The refinement window.  MediaPipe 0.10.14's graph options say kernel_size 7, but its output
# is a 9×9 window's: refining MediaPipe's own raw landmarks on dipd's heatmap (MediaPipe's ROI,
# the mirrored dance clip, 40 frames) gives its refined ones to a median 0.02 px, at most
# 0.23 px, with 9; 0.06 px and at most 11.8 px with 7 (the threshold flips on the hands).
HEATMAP_KERNEL = 9
HEATMAP_MIN_CONFIDENCE = 0.5
NMS_IOU = 0.3

# What each network's caller reads, by shape, in the order it reads them.  The detector's two
# outputs are both read; the landmark model's ``segmentation`` (256×256, half its time) and
# ``world_landmarks`` are not, so the landmark graph is cut to these three at load.
DETECTOR_OUTPUTS: tuple[OutputSpec, ...] = (
    ("shape (1, N, 12)", lambda s: len(s) == 3 and s[-1] == 12),
    ("shape (1, N, 1)", lambda s: len(s) == 3 and s[-1] == 1),
)
LANDMARK_OUTPUTS: tuple[OutputSpec, ...] = (
    ("shape (1, 195)", lambda s: tuple(s) == (1, NUM_LANDMARKS * 5)),
    ("shape (1, 1)", lambda s: tuple(s) == (1, 1)),
    ("shape (1, 64, 64, 39)", lambda s: len(s) == 4 and s[-1] == NUM_LANDMARKS),
)
# How each network's float RGB input is made from pixels; the sessions take the uint8 BGR crop
# and do this in their first convolution (dipd/perception/pixel_input.py).
DETECTOR_PIXELS = PixelScaling(2.0 / 255.0, -1.0)  # [−1, 1]
LANDMARK_PIXELS = PixelScaling(1.0 / 255.0, 0.0)  # [0, 1]
SEGMENTATION_OUTPUT: OutputSpec = (
    "shape (1, 256, 256, 1)", lambda s: len(s) == 4 and s[-1] == 1 and s[1] == s[2]
)


def sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-x))


@dataclass(frozen=True)
class Roi:
    """A square, rotated region of the image: centre and side in pixels, rotation in radians.

    ``rotation`` is clockwise in image coordinates (y down), as in MediaPipe's NormalizedRect.
    """

    cx: float
    cy: float
    size: float
    rotation: float

    def crop_to_image(self, out_size: float) -> np.ndarray:
        """2×3 affine taking crop pixels ``(u, v)`` in ``[0, out_size]`` to image pixels."""
        k = self.size / out_size
        c, s = math.cos(self.rotation), math.sin(self.rotation)
        h = self.size / 2.0
        return np.array(
            [
                [k * c, -k * s, self.cx - h * (c - s)],
                [k * s, k * c, self.cy - h * (s + c)],
            ],
            dtype=np.float64,
        )

    def to_image(self, xy: np.ndarray, side: float = 1.0) -> np.ndarray:
        """Map points of the ROI as a ``side``×``side`` square (default its unit square;
        ROI-aligned) to image pixels."""
        m = self.crop_to_image(side)
        return xy @ m[:, :2].T + m[:, 2]

    def corners(self) -> np.ndarray:
        """The four corners in image pixels (top-left, top-right, bottom-right, bottom-left)."""
        return self.to_image(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]))

    def crop(self, frame: np.ndarray, out_size: int, border: int,
             dst: np.ndarray | None = None) -> np.ndarray:
        """The ROI resampled to ``out_size``² (bilinear), outside the frame per ``border``.

        ``dst``: an ``out_size``² array of the frame's type to write into (no allocation).
        """
        return cv2.warpAffine(
            frame,
            self.crop_to_image(out_size),
            (out_size, out_size),
            dst=dst,
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=border,
            borderValue=0,
        )


class InputTensor:
    """A network's preallocated 1×S×S×3 uint8 BGR input: a rotated ROI of a frame, warped into it.

    One affine warp (crop, rotation, bilinear resampling) and nothing allocated: the colour
    order and value scale the network wants are in its graph (:mod:`.pixel_input`).  The
    returned tensor is overwritten by the next ``fill``.
    """

    def __init__(self, size: int, border: int) -> None:
        self.size, self.border = size, border
        self.tensor = np.empty((1, size, size, 3), np.uint8)

    def fill(self, frame_bgr: np.ndarray, roi: Roi) -> np.ndarray:
        if frame_bgr.dtype != np.uint8 or frame_bgr.ndim != 3 or frame_bgr.shape[2] != 3:
            raise ValueError(f"expected an H×W×3 uint8 BGR frame, got {frame_bgr.dtype} "
                             f"{frame_bgr.shape}")
        roi.crop(frame_bgr, self.size, self.border, dst=self.tensor[0])
        return self.tensor


def check_takes_pixels(model: OnnxModel, what: str, expect: tuple[int, ...]) -> None:
    """A ModelError naming the file unless ``model`` takes ``expect``-shaped uint8 crops."""
    if model.input_shape != expect or model.input_dtype != np.uint8:
        raise ModelError(f"{model.path}: {what} input {model.input_dtype} {model.input_shape}, "
                         f"expected uint8 {expect} (load it with pixels={what.upper()}_PIXELS)")


def roi_from_keypoints(center: np.ndarray, scale_point: np.ndarray) -> Roi:
    """MediaPipe's alignment rect: side 2·|scale − centre|·1.25, scale point straight up."""
    dx, dy = float(scale_point[0] - center[0]), float(scale_point[1] - center[1])
    size = 2.0 * math.hypot(dx, dy) * ROI_SCALE
    rotation = math.pi / 2.0 - math.atan2(-dy, dx)
    rotation = rotation - 2.0 * math.pi * math.floor((rotation + math.pi) / (2.0 * math.pi))
    return Roi(float(center[0]), float(center[1]), size, rotation)


def letterbox_roi(width: int, height: int) -> Roi:
    """The whole frame as a square ROI (the detector sees it letterboxed)."""
    return Roi(width / 2.0, height / 2.0, float(max(width, height)), 0.0)


def ssd_anchors(
    input_size: int = DETECTOR_SIZE, strides: tuple[int, ...] = (8, 16, 32, 32, 32)
) -> np.ndarray:
    """Anchor centres (N×2, normalised) of MediaPipe's pose SSD: fixed size, 2 per layer.

    Consecutive layers with the same stride share one grid, their anchors interleaved per
    location, which is what gives 28²·2 + 14²·2 + 7²·6 = 2254.
    """
    out = []
    layer = 0
    while layer < len(strides):
        same = 1
        while layer + same < len(strides) and strides[layer + same] == strides[layer]:
            same += 1
        fm = math.ceil(input_size / strides[layer])
        ys, xs = np.meshgrid(np.arange(fm), np.arange(fm), indexing="ij")
        centres = np.stack([(xs.ravel() + 0.5) / fm, (ys.ravel() + 0.5) / fm], axis=1)
        out.append(np.repeat(centres, 2 * same, axis=0))
        layer += same
    return np.concatenate(out).astype(np.float64)


@dataclass(frozen=True)
class PoseDetection:
    """One detected person: score, face box and 4 keypoints, all in image pixels."""

    score: float
    box: np.ndarray  # (x0, y0, x1, y1)
    keypoints: np.ndarray  # (4, 2): mid-hip, full-body scale, mid-shoulder, upper-body scale

    def roi(self) -> Roi:
        return roi_from_keypoints(self.keypoints[0], self.keypoints[1])


def _iou(box: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    x0 = np.maximum(box[0], boxes[:, 0])
    y0 = np.maximum(box[1], boxes[:, 1])
    x1 = np.minimum(box[2], boxes[:, 2])
    y1 = np.minimum(box[3], boxes[:, 3])
    inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
    area = (box[2] - box[0]) * (box[3] - box[1])
    areas = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    union = area + areas - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def weighted_nms(
    scores: np.ndarray, boxes: np.ndarray, keypoints: np.ndarray, iou_threshold: float = NMS_IOU
) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """MediaPipe's weighted NMS: each cluster's box and keypoints are score-weighted means.

    The cluster keeps its best member's score.  Returns (score, box, keypoints), best first.
    """
    remaining = np.argsort(-scores, kind="stable")
    out = []
    while remaining.size:
        best = remaining[0]
        overlap = _iou(boxes[best], boxes[remaining])
        cluster = remaining[overlap > iou_threshold]
        if cluster.size == 0:  # degenerate box: it still stands for itself
            cluster = remaining[:1]
        w = scores[cluster][:, None]
        box = (boxes[cluster] * w).sum(axis=0) / w.sum()
        kps = (keypoints[cluster] * w[:, :, None]).sum(axis=0) / w.sum()
        out.append((float(scores[best]), box, kps))
        remaining = remaining[~np.isin(remaining, cluster)]
    return out


class PoseDetector:
    """BlazePose's person detector (``pose_detection.onnx``)."""

    def __init__(self, model: OnnxModel, min_score: float = 0.5) -> None:
        self.model = model
        self.min_score = min_score
        check_takes_pixels(model, "detector", (1, DETECTOR_SIZE, DETECTOR_SIZE, 3))
        self._i_reg, self._i_score = (model.output_index(*o) for o in DETECTOR_OUTPUTS)
        self.anchors = ssd_anchors()
        self._input = InputTensor(DETECTOR_SIZE, cv2.BORDER_CONSTANT)

    def preprocess(self, frame_bgr: np.ndarray) -> tuple[np.ndarray, Roi]:
        """The letterboxed frame as the detector's input (reused by the next call)."""
        h, w = frame_bgr.shape[:2]
        roi = letterbox_roi(w, h)
        return self._input.fill(frame_bgr, roi), roi

    def decode(
        self, raw_boxes: np.ndarray, raw_scores: np.ndarray, roi: Roi
    ) -> list[PoseDetection]:
        """Anchor-relative outputs → detections in image pixels, after weighted NMS."""
        raw_boxes = raw_boxes.reshape(-1, 12).astype(np.float64)
        logits = np.clip(raw_scores.reshape(-1).astype(np.float64), -100.0, 100.0)
        if raw_boxes.shape[0] != self.anchors.shape[0]:
            raise ModelError(
                f"{self.model.path}: {raw_boxes.shape[0]} boxes, expected {self.anchors.shape[0]}"
            )
        scores = sigmoid(logits)
        keep = scores >= self.min_score
        if not np.any(keep):
            return []
        reg = raw_boxes[keep] / DETECTOR_SIZE
        anchors = self.anchors[keep]
        centre = reg[:, :2] + anchors
        half = reg[:, 2:4] / 2.0
        boxes = np.concatenate([centre - half, centre + half], axis=1)
        kps = reg[:, 4:12].reshape(-1, 4, 2) + anchors[:, None, :]
        out = []
        for score, box, kp in weighted_nms(scores[keep], boxes, kps):
            corners = roi.to_image(box.reshape(2, 2)).reshape(4)
            out.append(PoseDetection(score, corners, roi.to_image(kp)))
        return out

    def __call__(self, frame_bgr: np.ndarray) -> list[PoseDetection]:
        tensor, roi = self.preprocess(frame_bgr)
        outputs = self.model.run(tensor)
        return self.decode_outputs(outputs, roi)

    def decode_outputs(self, outputs: list[np.ndarray], roi: Roi) -> list[PoseDetection]:
        """:meth:`decode` on the session's outputs as they come."""
        return self.decode(outputs[self._i_reg], outputs[self._i_score], roi)


class HeatmapRefiner:
    """Move each landmark to the sigmoid-weighted mean of its heatmap around it.

    MediaPipe's RefineLandmarksFromHeatmapCalculator for one heatmap shape: a landmark moves
    only where the heatmap is confident (max ≥ ``min_confidence``) and stays put outside the
    heatmap; a window over the map's edge uses the cells inside it.  What depends only on the
    shape (each cell's clipped window, as flat offsets, and which of its cells are on the map)
    is tabled once, so a call is one gather and about 25 small array operations (60 before)
    whatever N is: it runs after every landmark inference, when the development host's caches
    are cold and each numpy call costs 10–70 µs whatever its size (docs/eval.md, section 5).
    In float64: MediaPipe's calculator sums in float32, but float32 here moved dipd's video mode on
    the dance video from MediaPipe's by up to 20.7 px instead of 6.5
    (tools/compare_mediapipe.py), the tracking loop amplifying it.
    """

    def __init__(self, shape: tuple[int, int, int], kernel: int = HEATMAP_KERNEL,
                 min_confidence: float = HEATMAP_MIN_CONFIDENCE, side: float = 1.0) -> None:
        if kernel < 1 or kernel % 2 == 0:
            raise ValueError(f"heatmap refinement kernel must be odd and positive, got {kernel}")
        if not 0.0 < min_confidence <= 1.0:  # > 0 makes a moved window's total ≥ its max > 0
            raise ValueError(f"heatmap min_confidence must be in (0, 1], got {min_confidence}")
        if not (side > 0 and math.frexp(side)[0] == 0.5):
            # A power of two scales exactly: each landmark gets the cell it gets in the unit square.
            raise ValueError(f"heatmap refinement side must be a power of two, got {side}")
        hm_h, hm_w, n = shape
        self.shape = tuple(shape)
        self.min_confidence = min_confidence
        half = (kernel - 1) // 2
        d = np.arange(-half, half + 1)
        longest = max(hm_h, hm_w)
        # Indexed by [axis (0: columns, 1: rows), cell 0..longest, window cell]: the window's
        # cells as flat offsets (clipped to the map) and whether each is on the map.  A cell
        # off the map (≥ the axis's length; −1 reads row ``longest``) has its centre off it.
        cells = np.arange(longest + 1)[:, None] + d
        self._offset = np.zeros((2, longest + 1, kernel), np.intp)
        self._on_map = np.zeros((2, longest + 1, kernel), bool)
        for axis, (length, stride) in enumerate(((hm_w, n), (hm_h, hm_w * n))):
            self._on_map[axis] = (cells >= 0) & (cells < length)
            self._offset[axis] = np.clip(cells, 0, length - 1) * stride
        self._axes = np.array([0, 1])
        self._off_map = float(longest)
        self._cells_per_unit = np.array([hm_w / side, hm_h / side], np.float64)
        self._channel = np.arange(n)[:, None, None]
        self._centre = half
        # Each window cell's weight in the three sums: total, Σ Δcol·c, Σ Δrow·c (row-major).
        self._moments = np.stack([np.ones(kernel * kernel), np.tile(d, kernel),
                                  np.repeat(d, kernel)], axis=1).astype(np.float64)

    def __call__(self, xy: np.ndarray, heatmap: np.ndarray) -> np.ndarray:
        """``xy``: (N, 2) in the crop as a ``side``×``side`` square (the unit square by
        default; the landmark model's 256 input pixels, which saves a division per frame);
        ``heatmap``: (H, W, ≥ N) logits.  Returns the refined ``xy``, in the same units."""
        if heatmap.shape != self.shape:
            raise ValueError(f"heatmap of shape {heatmap.shape}, refiner built for {self.shape}")
        n = xy.shape[0]
        if n == 0:
            return xy.astype(np.float64)
        # Each landmark's cell, truncated toward zero as MediaPipe's cast; any cell off the map
        # (NaN included) becomes −1 or ``longest``, the tables' off-map row.
        cell = np.fmin(np.fmax(xy * self._cells_per_unit, -1.0), self._off_map).astype(np.intp)
        offset = self._offset[self._axes, cell]  # (N, 2, kernel): columns, rows
        on_map = self._on_map[self._axes, cell]
        flat = offset[:, 1, :, None] + offset[:, 0, None, :] + self._channel[:n]
        conf = np.negative(heatmap.reshape(-1).take(flat), dtype=np.float64)
        np.exp(conf, out=conf)
        conf += 1.0
        np.reciprocal(conf, out=conf)  # the sigmoid, in place
        if not on_map.all():  # a window over the map's edge, or a landmark off it
            conf *= on_map[:, 1, :, None] & on_map[:, 0, None, :]
        conf = conf.reshape(n, len(self._moments))
        sums = conf @ self._moments
        total = sums[:, :1]
        move = (conf.max(axis=1) >= self.min_confidence) & on_map[:, :, self._centre].all(axis=1)
        # A moved window's total is at least its max; the floor only keeps the others finite.
        refined = (cell + sums[:, 1:] / np.maximum(total, 1e-300)) / self._cells_per_unit
        return np.where(move[:, None], refined, xy)


def refine_with_heatmap(xy_unit: np.ndarray, heatmap: np.ndarray, kernel: int = HEATMAP_KERNEL,
                        min_confidence: float = HEATMAP_MIN_CONFIDENCE) -> np.ndarray:
    """:class:`HeatmapRefiner` for one call, in the unit square (the landmark model keeps one)."""
    return HeatmapRefiner(heatmap.shape, kernel, min_confidence)(xy_unit, heatmap)


@dataclass(frozen=True)
class LandmarkOutput:
    """The landmark model's answer for one ROI, in image pixels."""

    landmarks: np.ndarray  # (39, 5): x, y, z, visibility, presence
    presence: float  # pose presence score in [0, 1]


class LandmarkModel:
    """BlazePose's landmark network (``pose_landmark_full.onnx``) on a rotated ROI."""

    def __init__(self, model: OnnxModel) -> None:
        self.model = model
        check_takes_pixels(model, "landmark", (1, LANDMARK_SIZE, LANDMARK_SIZE, 3))
        self._i_lm, self._i_flag, self._i_hm = (model.output_index(*o) for o in LANDMARK_OUTPUTS)
        self._input = InputTensor(LANDMARK_SIZE, cv2.BORDER_REPLICATE)
        name, shape = model.outputs[self._i_hm]
        if not all(isinstance(d, int) for d in shape[1:]):
            raise ModelError(f"{model.path}: heatmap output {name!r} of shape {shape}: "
                             "expected a fixed H × W × 39")
        self._refiner = HeatmapRefiner(shape[1:], side=LANDMARK_SIZE)  # tables built once

    def preprocess(self, frame_bgr: np.ndarray, roi: Roi) -> np.ndarray:
        """The ROI as the landmark model's input (reused by the next call)."""
        return self._input.fill(frame_bgr, roi)

    def decode(self, outputs: list[np.ndarray], roi: Roi) -> LandmarkOutput:
        raw = outputs[self._i_lm].reshape(NUM_LANDMARKS, 5).astype(np.float64)
        presence = outputs[self._i_flag].item()
        # In the input's pixels, as the model gives them (the refiner checks the map's shape).
        xy = self._refiner(raw[:, :2], outputs[self._i_hm][0])
        out = raw  # a fresh float64 copy: written in place
        out[:, :2] = roi.to_image(xy, LANDMARK_SIZE)
        out[:, 2] *= roi.size / LANDMARK_SIZE
        out[:, 3:] = sigmoid(raw[:, 3:])
        return LandmarkOutput(out, presence)

    def __call__(self, frame_bgr: np.ndarray, roi: Roi) -> LandmarkOutput:
        return self.decode(self.model.run(self.preprocess(frame_bgr, roi)), roi)

    def segmentation(self, frame_bgr: np.ndarray, roi: Roi) -> np.ndarray:
        """The person-segmentation logits (256×256, in the ROI) that the pose stage never reads.

        Runs the uncut model (opened on first use), so only a tool that asks pays for it.
        """
        full = self.model.uncut()
        out = full.run(self.preprocess(frame_bgr, roi))
        return out[full.output_index(*SEGMENTATION_OUTPUT)][0, :, :, 0]
