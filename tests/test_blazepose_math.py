"""BlazePose pre/post-processing that needs no model: anchors, ROIs, NMS, heatmap refinement."""

from __future__ import annotations

import itertools
import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dipd.perception.blazepose import (
    HeatmapRefiner,
    InputTensor,
    Roi,
    letterbox_roi,
    refine_with_heatmap,
    roi_from_keypoints,
    ssd_anchors,
    weighted_nms,
)
from dipd.perception.filters import LowPassFilter, OneEuroFilter


def test_anchor_layout_matches_mediapipe() -> None:
    a = ssd_anchors()
    assert a.shape == (2254, 2)
    assert 28 * 28 * 2 + 14 * 14 * 2 + 7 * 7 * 6 == 2254
    np.testing.assert_allclose(a[0], a[1])  # two anchors per stride-8 cell
    np.testing.assert_allclose(a[0], [0.5 / 28, 0.5 / 28])
    np.testing.assert_allclose(a[2], [1.5 / 28, 0.5 / 28])  # x varies fastest
    np.testing.assert_allclose(a[1568], [0.5 / 14, 0.5 / 14])  # stride-16 grid starts
    np.testing.assert_allclose(a[1568 + 392 : 1568 + 392 + 6], [[0.5 / 7, 0.5 / 7]] * 6)


def test_roi_from_keypoints_size_and_rotation() -> None:
    up = roi_from_keypoints(np.array([100.0, 200.0]), np.array([100.0, 120.0]))
    assert (up.cx, up.cy) == (100.0, 200.0)
    assert up.size == pytest.approx(2 * 80 * 1.25)
    assert up.rotation == pytest.approx(0.0)
    right = roi_from_keypoints(np.array([0.0, 0.0]), np.array([10.0, 0.0]))
    assert right.rotation == pytest.approx(math.pi / 2)
    # The crop's "up" (decreasing v) must point from centre to scale point in the image.
    top_centre = right.to_image(np.array([[0.5, 0.0]]))[0]
    np.testing.assert_allclose(top_centre, [right.size / 2, 0.0], atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(st.floats(-500, 500), st.floats(-500, 500), st.floats(1, 800), st.floats(-4, 4))
def test_roi_mapping_is_a_rigid_scaled_transform(cx, cy, size, rot) -> None:
    roi = Roi(cx, cy, size, rot)
    np.testing.assert_allclose(roi.to_image(np.array([[0.5, 0.5]]))[0], [cx, cy], atol=1e-6)
    c = roi.corners()
    sides = np.linalg.norm(np.roll(c, -1, axis=0) - c, axis=1)
    np.testing.assert_allclose(sides, size, rtol=1e-9)
    m = roi.crop_to_image(256)
    np.testing.assert_allclose(m[:, :2] @ [256, 256] + m[:, 2], c[2], atol=1e-6)


def test_letterbox_roi_covers_the_frame() -> None:
    roi = letterbox_roi(640, 480)
    c = roi.corners()
    np.testing.assert_allclose(c[0], [0, -80])
    np.testing.assert_allclose(c[2], [640, 560])


def test_weighted_nms_merges_overlaps_and_keeps_the_rest() -> None:
    scores = np.array([0.9, 0.6, 0.8])
    boxes = np.array([[0, 0, 10, 10], [1, 0, 11, 10], [50, 50, 60, 60]], dtype=float)
    kps = np.stack([np.full((4, 2), v) for v in (0.0, 3.0, 7.0)])
    out = weighted_nms(scores, boxes, kps)
    assert [round(s, 3) for s, _b, _k in out] == [0.9, 0.8]
    np.testing.assert_allclose(out[0][1], [0.6 / 1.5, 0, 10 + 0.6 / 1.5, 10])
    np.testing.assert_allclose(out[0][2], np.full((4, 2), 3.0 * 0.6 / 1.5))
    np.testing.assert_allclose(out[1][1], boxes[2])


def test_heatmap_refinement_moves_to_a_confident_peak_only() -> None:
    hm = np.full((64, 64, 3), -10.0, dtype=np.float32)
    hm[20, 30, 0] = 10.0  # a confident peak for landmark 0 at col 30, row 20
    hm[40, 40, 1] = -0.5  # a weak one for landmark 1
    xy = np.array([[31.5 / 64, 21.5 / 64], [40.2 / 64, 40.2 / 64], [1.2, 0.5]])
    out = refine_with_heatmap(xy, hm)
    np.testing.assert_allclose(out[0], [30 / 64, 20 / 64], atol=2e-3)
    np.testing.assert_allclose(out[1], xy[1])  # max sigmoid < 0.5: unchanged
    np.testing.assert_allclose(out[2], xy[2])  # outside the heatmap: unchanged


def test_heatmap_refinement_at_the_border_uses_a_smaller_window() -> None:
    hm = np.full((64, 64, 1), -10.0, dtype=np.float32)
    hm[0, 0, 0] = 10.0
    out = refine_with_heatmap(np.array([[0.5 / 64, 0.5 / 64]]), hm)
    np.testing.assert_allclose(out[0], [0.0, 0.0], atol=1e-3)


def _refine_loop(xy: np.ndarray, hm: np.ndarray, kernel: int = 7, min_conf: float = 0.5):
    """MediaPipe's RefineLandmarksFromHeatmapCalculator written as its loops, for reference."""
    h, w, _ = hm.shape
    out = xy.copy()
    off = (kernel - 1) // 2
    for i, (x, y) in enumerate(xy):
        col, row = int(x * w), int(y * h)  # truncation toward zero, as the C++ cast
        if not (0 <= col < w and 0 <= row < h):
            continue
        total = peak = wc = wr = 0.0
        for r in range(max(0, row - off), min(h, row + off + 1)):
            for c in range(max(0, col - off), min(w, col + off + 1)):
                conf = 1.0 / (1.0 + math.exp(-float(hm[r, c, i])))
                total, peak = total + conf, max(peak, conf)
                wc, wr = wc + c * conf, wr + r * conf
        if peak >= min_conf and total > 0:
            out[i] = (wc / w / total, wr / h / total)
    return out


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), spread=st.floats(0.5, 12.0), kernel=st.sampled_from([7, 9]),
       shape=st.sampled_from([(64, 64), (48, 64), (64, 40)]))
def test_vectorised_heatmap_refinement_equals_mediapipes_loops(
        seed: int, spread: float, kernel: int, shape: tuple[int, int]) -> None:
    """Landmarks anywhere (inside, on the border, outside) on a random, maybe oblong heatmap."""
    rng = np.random.default_rng(seed)
    hm = (rng.standard_normal((*shape, 39)) * spread).astype(np.float32)
    xy = rng.uniform(-0.1, 1.1, (39, 2))
    xy[:4] = [[0.0, 0.0], [1.0 - 1e-9, 0.5], [0.5, 1.0 - 0.01 / shape[0]], [-0.001, 0.5]]
    xy[4:6] = [[-0.99 / shape[1], 0.5], [0.5, -0.5 / shape[0]]]  # truncated to cell 0: on the map
    np.testing.assert_allclose(refine_with_heatmap(xy, hm, kernel=kernel),
                               _refine_loop(xy, hm, kernel=kernel), atol=1e-12)


def test_refinement_leaves_non_finite_landmarks_put_without_a_warning() -> None:
    hm = np.full((64, 64, 4), 10.0, dtype=np.float32)
    xy = np.array([[np.nan, 0.5], [np.inf, 0.5], [0.5, -np.inf], [20.5 / 64, 20.5 / 64]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = refine_with_heatmap(xy, hm)
    np.testing.assert_array_equal(out[:3], xy[:3])
    np.testing.assert_allclose(out[3], [20 / 64, 20 / 64], atol=1e-12)  # the window's centre


def test_refining_in_the_model_inputs_pixels_is_refining_in_the_unit_square() -> None:
    """What the landmark model's decoding does (its 256 input pixels, no division first)."""
    rng = np.random.default_rng(3)
    hm = (rng.standard_normal((64, 64, 39)) * 4).astype(np.float32)
    xy = rng.uniform(-0.1, 1.1, (39, 2))
    in_pixels = HeatmapRefiner(hm.shape, side=256)(xy * 256, hm)
    np.testing.assert_array_equal(in_pixels, refine_with_heatmap(xy, hm) * 256)
    assert not np.array_equal(in_pixels, xy * 256)  # some moved


def test_a_refiner_refuses_a_heatmap_of_another_shape_and_a_bad_kernel() -> None:
    refiner = HeatmapRefiner((64, 64, 39))
    with pytest.raises(ValueError, match=r"\(32, 32, 39\)"):
        refiner(np.zeros((39, 2)), np.zeros((32, 32, 39), np.float32))
    with pytest.raises(ValueError, match="odd"):
        HeatmapRefiner((64, 64, 39), kernel=8)
    with pytest.raises(ValueError, match="min_confidence"):
        HeatmapRefiner((64, 64, 39), min_confidence=0.0)
    for side in (0.0, 300.0):  # a side that is no power of two would move cells' borders
        with pytest.raises(ValueError, match="power of two"):
            HeatmapRefiner((64, 64, 39), side=side)


def test_a_refiner_takes_no_landmarks() -> None:
    out = refine_with_heatmap(np.zeros((0, 2)), np.zeros((64, 64, 39), np.float32))
    assert out.shape == (0, 2)


def test_refinement_window_is_nine_cells_as_mediapipe_runs_it() -> None:
    """A confident cell 4 cells off the landmark's cell pulls it (a 7×7 window would not see it)."""
    hm = np.full((64, 64, 1), -30.0, dtype=np.float32)
    hm[20, 34, 0] = 10.0
    out = refine_with_heatmap(np.array([[30.5 / 64, 20.5 / 64]]), hm)
    np.testing.assert_allclose(out[0], [34 / 64, 20 / 64], atol=1e-6)


def test_input_tensor_is_the_bgr_crop_warped_into_one_reused_buffer() -> None:
    import cv2

    rng = np.random.default_rng(3)
    frame = rng.integers(0, 256, (120, 200, 3), dtype=np.uint8)
    roi = Roi(90.0, 70.0, 150.0, 0.4)  # rotated, partly outside the frame
    inp = InputTensor(64, cv2.BORDER_REPLICATE)
    got = inp.fill(frame, roi)
    assert got.shape == (1, 64, 64, 3) and got.dtype == np.uint8
    np.testing.assert_array_equal(got[0], roi.crop(frame, 64, cv2.BORDER_REPLICATE))
    assert inp.fill(frame[::-1].copy(), roi) is got  # the same buffer, refilled
    with pytest.raises(ValueError, match="uint8 BGR"):
        inp.fill(frame.astype(np.float32), roi)


def test_one_euro_constant_input_stays_and_steps_converge() -> None:
    f = OneEuroFilter(min_cutoff=1.0, beta=0.0)
    for i in range(10):
        np.testing.assert_allclose(f(np.array([5.0, 5.0]), i / 30), [5.0, 5.0])
    out = [f(np.array([15.0, 5.0]), (10 + i) / 30)[0] for i in range(200)]
    assert 5.0 < out[0] < 15.0  # lags at first
    assert out[-1] == pytest.approx(15.0, abs=1e-3)
    assert all(b >= a for a, b in itertools.pairwise(out))  # no overshoot


def test_one_euro_follows_fast_motion_with_beta() -> None:
    slow = OneEuroFilter(0.01, 0.0)
    fast = OneEuroFilter(0.01, 10.0)
    for f in (slow, fast):
        f(np.array([0.0]), 0.0)
    a = slow(np.array([100.0]), 1 / 30, 1 / 100)[0]
    b = fast(np.array([100.0]), 1 / 30, 1 / 100)[0]
    assert b > a


def test_one_euro_ignores_time_that_does_not_advance() -> None:
    f = OneEuroFilter(1.0, 0.0)
    f(np.array([1.0]), 1.0)
    np.testing.assert_allclose(f(np.array([100.0]), 1.0), [1.0])
    with pytest.raises(ValueError):
        OneEuroFilter(0.0, 1.0)


def test_one_euro_matches_mediapipe_step_by_hand() -> None:
    """One step of MediaPipe's OneEuroFilter::Apply, worked out by hand at 30 fps."""
    f = OneEuroFilter(0.05, 80.0, 1.0)
    f(np.array([10.0]), 0.0, 0.01)
    dt = 1 / 30
    alpha = lambda cutoff: 1.0 / (1.0 + (1.0 / (2 * math.pi * cutoff)) / dt)  # noqa: E731
    speed = (13.0 - 10.0) * 0.01 / dt  # raw difference × value scale × frequency
    edx = alpha(1.0) * speed  # the speed filter starts at 0
    expected = 10.0 + alpha(0.05 + 80.0 * abs(edx)) * 3.0
    assert f(np.array([13.0]), dt, 0.01)[0] == pytest.approx(expected, rel=1e-12)


def test_low_pass_is_mediapipes_visibility_smoothing() -> None:
    f = LowPassFilter(0.1)
    np.testing.assert_allclose(f(np.array([1.0, 0.0])), [1.0, 0.0])  # first value passes
    np.testing.assert_allclose(f(np.array([0.0, 1.0])), [0.9, 0.1])
    np.testing.assert_allclose(f(np.array([0.0, 1.0])), [0.81, 0.19])
    f.reset()
    np.testing.assert_allclose(f(np.array([0.5, 0.5])), [0.5, 0.5])
    with pytest.raises(ValueError):
        LowPassFilter(0.0)


def test_a_landmark_model_whose_heatmap_has_no_fixed_size_is_refused_by_name() -> None:
    """The refiner's tables are built at load, from the heatmap output's declared shape."""
    from pathlib import Path
    from types import SimpleNamespace

    from dipd.errors import ModelError
    from dipd.perception.blazepose import LandmarkModel
    from dipd.perception.models import pick_output

    outputs = [("landmarks", (1, 195)), ("pose_flag", (1, 1)), ("heatmap", (1, "h", "w", 39))]
    path = Path("models/odd_landmarks.onnx")
    model = SimpleNamespace(path=path, input_shape=(1, 256, 256, 3), input_dtype=np.uint8,
                            outputs=outputs,
                            output_index=lambda *spec: pick_output(path, outputs, spec))
    with pytest.raises(ModelError, match=r"odd_landmarks\.onnx: heatmap output 'heatmap'"):
        LandmarkModel(model)  # type: ignore[arg-type]
