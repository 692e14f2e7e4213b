"""The pointing gate: the pose gate on hand-made landmarks, the debouncer, and the SSD gate on
tiny ONNX models whose outputs are constants of each supported layout."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dipd.config import Config, GateConfig, PoseGateConfig, RuntimeConfig, SsdGateConfig
from dipd.errors import ModelError
from dipd.geometry import LEFT_ELBOW, LEFT_SHOULDER, LEFT_WRIST, RIGHT_ELBOW, RIGHT_SHOULDER
from dipd.geometry import RIGHT_WRIST as R_WRIST
from dipd.perception.blazepose import Roi
from dipd.perception.gate import (
    LEFT_HIP,
    RIGHT_HIP,
    Debouncer,
    PointingHold,
    PoseGate,
    SsdGate,
    gate_from_config,
    make_gate,
)
from dipd.perception.pose import Pose

try:  # a dev dependency; without it only the SSD tests are skipped
    import onnx
    from onnx import TensorProto, helper
except ImportError:  # pragma: no cover
    onnx = None
needs_onnx = pytest.mark.skipif(onnx is None, reason="the onnx package builds the test models")

FRAME = np.zeros((480, 640, 3), np.uint8)

# A diver facing the camera: their right side is on the image's left.
BODY = {
    RIGHT_SHOULDER: (280.0, 150.0),
    LEFT_SHOULDER: (360.0, 150.0),  # shoulder width 80 px, centre line x = 320
    RIGHT_HIP: (295.0, 300.0),
    LEFT_HIP: (345.0, 300.0),
}
ARM_OUT = {RIGHT_ELBOW: (220.0, 152.0), R_WRIST: (160.0, 154.0)}  # straight out to the side
ARM_DOWN = {RIGHT_ELBOW: (276.0, 230.0), R_WRIST: (274.0, 300.0)}  # hanging along the body
ARM_BENT = {RIGHT_ELBOW: (220.0, 152.0), R_WRIST: (230.0, 90.0)}  # forearm up, elbow bent


def pose(points: dict[int, tuple[float, float]], visibility: dict[int, float] | None = None,
         scale: float = 1.0) -> Pose:
    lm = np.zeros((33, 5))
    lm[:, 3:] = 0.1  # unlisted landmarks: not visible
    for i, (x, y) in {**BODY, **points}.items():
        lm[i] = (x * scale, y * scale, 0.0, 0.99, 0.99)
    for i, v in (visibility or {}).items():
        lm[i, 3] = v
    return Pose(lm, 0.99, Roi(320.0, 240.0, 400.0, 0.0), None)


def gate(**pose_cfg: float) -> PoseGate:
    cfg = GateConfig(pose=dataclasses.replace(PoseGateConfig(), **pose_cfg))
    return PoseGate(cfg, min_visibility=0.5)


def twice(g: PoseGate, p: Pose, frame: np.ndarray = FRAME):
    """Steadiness compares with the previous frame, so a held pose is seen twice."""
    first = g.observe(frame, p, 0.0)
    return first, g.observe(frame, p, 0.1)


# --------------------------------------------------------------------------------------------
# Pose gate
# --------------------------------------------------------------------------------------------


def test_straight_arm_out_is_pointing_from_the_second_frame() -> None:
    first, second = twice(gate(), pose(ARM_OUT))
    assert not first.pointing and "not steady yet" in first.reason
    assert second.pointing, second.reason
    assert second.reason.startswith("pointing: right arm")
    assert 0.9 < second.score <= 1.0
    assert second.box is None


@pytest.mark.parametrize(
    ("points", "visibility", "reason"),
    [
        (ARM_DOWN, None, "forearm runs along the body"),
        ({RIGHT_ELBOW: (220.0, 152.0), R_WRIST: (260.0, 200.0)}, None, "arm bent"),
        ({RIGHT_ELBOW: (250.0, 220.0), R_WRIST: (300.0, 215.0)}, {RIGHT_SHOULDER: 0.99},
         "arm bent"),
        (ARM_BENT, None, "arm bent: extension 0.64 < 0.80"),
        (ARM_OUT, {R_WRIST: 0.3}, "right arm not visible: elbow/wrist visibility 0.30 < 0.50"),
        (ARM_OUT, {RIGHT_ELBOW: 0.2}, "right arm not visible"),
        (ARM_OUT, {LEFT_SHOULDER: 0.1}, "shoulders not visible"),
    ],
)
def test_not_pointing_says_why(points, visibility, reason) -> None:
    for reading in twice(gate(), pose(points, visibility)):
        assert not reading.pointing
        assert reason in reading.reason


def test_wrist_near_the_centre_line_is_not_away_from_the_body() -> None:
    # A straight arm reaching across in front of the chest: wrist 0.25 widths from the line.
    across = {RIGHT_SHOULDER: (280.0, 150.0), RIGHT_ELBOW: (290.0, 210.0),
              R_WRIST: (300.0, 270.0)}
    _, r = twice(gate(), pose(across))
    assert not r.pointing and "0.25 shoulder widths from the body's centre line < 0.50" in r.reason


def test_arm_down_passes_when_the_distance_is_the_only_test() -> None:
    # The hanging wrist is ~0.57 widths out: distance alone would call it pointing, which is
    # why the forearm must also head away from the body.
    _, r = twice(gate(), pose(ARM_DOWN))
    assert "runs along the body" in r.reason


def test_shoulders_hidden_passes_only_when_the_body_check_is_off() -> None:
    hidden = {RIGHT_SHOULDER: 0.1, LEFT_SHOULDER: 0.1}
    _, r = twice(gate(), pose(ARM_OUT, hidden))
    assert not r.pointing and "min_away_from_body: 0" in r.reason
    _, r = twice(gate(min_away_from_body=0.0), pose(ARM_OUT, hidden))
    assert r.pointing, r.reason


def test_hips_hidden_uses_the_shoulders_alone() -> None:
    _, r = twice(gate(), pose(ARM_OUT, {RIGHT_HIP: 0.1, LEFT_HIP: 0.1}))
    assert r.pointing, r.reason
    _, r = twice(gate(), pose(ARM_DOWN, {RIGHT_HIP: 0.1, LEFT_HIP: 0.1}))
    assert not r.pointing


def rotated_wrist(angle_offset: float) -> dict[int, tuple[float, float]]:
    ex, ey = ARM_OUT[RIGHT_ELBOW]
    a = math.pi + angle_offset  # ARM_OUT points left (angle ≈ π)
    return {RIGHT_ELBOW: (ex, ey), R_WRIST: (ex + 60 * math.cos(a), ey - 60 * math.sin(a))}


def test_angle_jitter_beyond_the_limit_is_not_steady() -> None:
    g = gate(max_angle_change=0.35)
    assert not g.observe(FRAME, pose(rotated_wrist(0.0)), 0.0).pointing
    r = g.observe(FRAME, pose(rotated_wrist(0.2)), 0.1)
    assert r.pointing, r.reason
    r = g.observe(FRAME, pose(rotated_wrist(-0.3)), 0.2)  # 0.5 rad from the previous frame
    assert not r.pointing and "not steady: angle changed 0.50 rad > 0.35" in r.reason
    r = g.observe(FRAME, pose(rotated_wrist(-0.1)), 0.3)  # compared with the last frame only
    assert r.pointing, r.reason


def test_steadiness_handles_the_wrap_around_at_zero() -> None:
    # The diver's left arm points image-right; its angle crosses 0 / 2π between frames.
    arm = {LEFT_SHOULDER: (360.0, 150.0), LEFT_ELBOW: (420.0, 150.0)}
    g = PoseGate(GateConfig(), min_visibility=0.5, arm="left")
    r0 = g.observe(FRAME, pose({**arm, LEFT_WRIST: (480.0, 147.0)}), 0.0)
    r1 = g.observe(FRAME, pose({**arm, LEFT_WRIST: (480.0, 153.0)}), 0.1)
    assert "not steady yet" in r0.reason
    assert r1.pointing, r1.reason


def test_a_frame_without_pose_restarts_steadiness() -> None:
    g = gate()
    twice(g, pose(ARM_OUT))
    r = g.observe(FRAME, None, 0.2)
    assert not r.pointing and r.reason == "no pose" and r.score == 0.0
    assert "not steady yet" in g.observe(FRAME, pose(ARM_OUT), 0.3).reason
    g.reset()
    assert "not steady yet" in g.observe(FRAME, pose(ARM_OUT), 0.4).reason


def test_minimum_forearm_scales_with_the_frame() -> None:
    short = {RIGHT_ELBOW: (220.0, 152.0), R_WRIST: (200.0, 152.7)}  # 20 px forearm
    _, r = twice(gate(), pose(short))
    assert r.pointing, r.reason
    # The same 20 px in a 1280×960 frame: the diver is twice as far, min_forearm is 30 px.
    big = np.zeros((960, 1280, 3), np.uint8)
    body_scaled = {i: (x * 2, y * 2) for i, (x, y) in BODY.items()}
    points = {**body_scaled, RIGHT_ELBOW: (440.0, 304.0), R_WRIST: (420.0, 304.7)}
    _, r = twice(gate(), pose(points), big)
    assert not r.pointing and "forearm 20 px < 30 px" in r.reason
    # The whole pose scaled with the frame points again.
    _, r = twice(gate(), pose(short, scale=2.0), big)
    assert r.pointing, r.reason


def test_elbow_and_wrist_coinciding_is_not_pointing() -> None:
    _, r = twice(gate(), pose({RIGHT_ELBOW: (200.0, 150.0), R_WRIST: (200.0, 150.0)}))
    assert not r.pointing and "coincide" in r.reason


# --------------------------------------------------------------------------------------------
# Debouncer
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("k", "n", "frames", "opens"),
    [
        (3, 5, "11100", "00111"),
        (3, 5, "10101", "00001"),
        (3, 5, "1100011", "0000000"),  # never 3 in any 5-frame window
        (3, 5, "11011000", "00011100"),
        (1, 1, "0101", "0101"),
        (2, 2, "1101", "0100"),
        (5, 5, "111111", "000011"),
        (2, 4, "1001001", "0001001"),
    ],
)
def test_debouncer_k_of_n(k: int, n: int, frames: str, opens: str) -> None:
    d = Debouncer(k, n)
    got = "".join("1" if d.update(f == "1") else "0" for f in frames)
    assert got == opens


def test_debouncer_reset_and_bad_arguments() -> None:
    d = Debouncer.from_config(GateConfig(k=2, n=3))
    d.update(True)
    d.update(True)
    assert d.open and d.count == 2
    d.reset()
    assert not d.open and d.count == 0
    with pytest.raises(ValueError, match="k <= n"):
        Debouncer(4, 3)
    with pytest.raises(ValueError):
        Debouncer(0, 3)


@pytest.mark.parametrize(("k", "n"), [(3, 5), (1, 1), (5, 5), (2, 4)])
def test_debouncer_held_open_closes_only_after_n_minus_k_plus_one_quiet_frames(k, n) -> None:
    d = Debouncer(k, n)
    d.hold_open()
    assert d.open
    closes = [not d.update(False) for _ in range(n)]
    assert closes.index(True) == n - k  # the (n − k + 1)-th frame without pointing
    d.hold_open()
    assert all(d.update(True) for _ in range(3 * n))  # a held pose keeps it open


# --------------------------------------------------------------------------------------------
# SSD gate on tiny ONNX models
# --------------------------------------------------------------------------------------------

# Three detections: class 1 at 0.9, class 2 at 0.95, class 1 at 0.3 (+ a fourth beyond num).
TF_BOXES = [[0.25, 0.1, 0.75, 0.5], [0.0, 0.0, 1.0, 1.0], [0.1, 0.1, 0.2, 0.2],
            [0.0, 0.0, 0.5, 0.5]]
TF_SCORES = [0.9, 0.95, 0.3, 0.99]
TF_CLASSES = [1.0, 2.0, 1.0, 1.0]
# torchvision, 320×240 input: the same first box in input pixels.
TV_BOXES = [[32.0, 60.0, 160.0, 180.0], [0.0, 0.0, 320.0, 240.0], [10.0, 10.0, 20.0, 20.0]]
TV_SCORES = [0.9, 0.95, 0.3]
TV_LABELS = [1, 2, 1]
EXPECTED_BOX = (64, 120, 256, 240)  # in a 640×480 frame


def const(name: str, values, dtype=None, shape=None):
    dtype = TensorProto.FLOAT if dtype is None else dtype
    arr = np.asarray(values)
    shape = list(arr.shape) if shape is None else shape
    tensor = helper.make_tensor(name + "_value", dtype, shape, arr.reshape(-1).tolist())
    node = helper.make_node("Constant", [], [name], value=tensor)
    return node, helper.make_tensor_value_info(name, dtype, shape)


def write_model(path: Path, outputs, input_shape, input_type=None) -> Path:
    input_type = TensorProto.FLOAT if input_type is None else input_type
    nodes = [n for n, _ in outputs]
    graph = helper.make_graph(
        nodes, "ssd", [helper.make_tensor_value_info("image", input_type, input_shape)],
        [vi for _, vi in outputs],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


def tf_outputs(names=("detection_boxes", "detection_scores", "detection_classes",
                      "num_detections"), order=(0, 1, 2, 3)):
    outs = [
        const(names[0], [TF_BOXES]),
        const(names[1], [TF_SCORES]),
        const(names[2], [TF_CLASSES]),
        const(names[3], [3.0]),
    ]
    return [outs[i] for i in order]


def tv_outputs(names=("boxes", "scores", "labels")):
    return [
        const(names[0], TV_BOXES),
        const(names[1], TV_SCORES),
        const(names[2], TV_LABELS, TensorProto.INT64),
    ]


def ssd_cfg(model: Path, **kw) -> GateConfig:
    return GateConfig(type="ssd", ssd=SsdGateConfig(model=str(model), **kw))


def tf_gate(tmp_path: Path, outputs=None, **kw) -> SsdGate:
    path = write_model(tmp_path / "tf.onnx", outputs or tf_outputs(), [1, 300, 300, 3])
    return SsdGate(ssd_cfg(path, **kw), RuntimeConfig())


def tv_cfg(path: Path, **kw) -> GateConfig:
    return ssd_cfg(path, layout="torchvision", input_width=320, input_height=240,
                   channels_first=True, mean=(0.485, 0.456, 0.406), std=(0.229, 0.224, 0.225),
                   **kw)


@needs_onnx
def test_tf_layout_decodes_class_score_and_box(tmp_path: Path) -> None:
    g = tf_gate(tmp_path)
    assert g.outputs.how == "names"
    r = g.observe(FRAME, None, 1.5)
    assert r.pointing and r.score == pytest.approx(0.9) and r.t == 1.5
    assert r.box == EXPECTED_BOX  # the 0.99 detection lies beyond num_detections
    assert "score 0.90" in r.reason


@needs_onnx
def test_tf_layout_by_shape_with_generic_names_in_any_order(tmp_path: Path) -> None:
    outs = tf_outputs(names=("out0", "out1", "out2", "out3"), order=(3, 2, 0, 1))
    g = tf_gate(tmp_path, outs)
    assert g.outputs.how == "shapes" and g.outputs.num is not None
    r = g.observe(FRAME, None, 0.0)
    assert r.pointing and r.box == EXPECTED_BOX and r.score == pytest.approx(0.9)


@needs_onnx
def test_tf_names_with_graph_prefixes_and_suffixes(tmp_path: Path) -> None:
    names = tuple(f"StatefulPartitionedCall/{n}:0" for n in
                  ("detection_boxes", "detection_scores", "detection_classes", "num_detections"))
    g = tf_gate(tmp_path, tf_outputs(names=names))
    assert g.outputs.how == "names"
    assert g.observe(FRAME, None, 0.0).box == EXPECTED_BOX


@needs_onnx
def test_class_and_score_filtering(tmp_path: Path) -> None:
    r = tf_gate(tmp_path, class_id=2).observe(FRAME, None, 0.0)
    assert r.pointing and r.score == pytest.approx(0.95) and r.box == (0, 0, 640, 480)
    r = tf_gate(tmp_path, score_threshold=0.95).observe(FRAME, None, 0.0)
    assert not r.pointing and r.score == pytest.approx(0.9)
    assert "score 0.90 < 0.95" in r.reason
    r = tf_gate(tmp_path, class_id=7).observe(FRAME, None, 0.0)
    assert not r.pointing and r.reason == "no detection of class 7" and r.box is None


@needs_onnx
def test_box_scales_to_other_frame_sizes(tmp_path: Path) -> None:
    g = tf_gate(tmp_path)
    r = g.observe(np.zeros((240, 320, 3), np.uint8), None, 0.0)
    assert r.box == (32, 60, 128, 120)


@needs_onnx
def test_torchvision_layout_by_names_and_by_shape(tmp_path: Path) -> None:
    for names, how in ((("boxes", "scores", "labels"), "names"), (("a", "b", "c"), "shapes")):
        path = write_model(tmp_path / f"tv_{how}.onnx", tv_outputs(names), [1, 3, 240, 320])
        g = SsdGate(tv_cfg(path), RuntimeConfig())
        assert g.outputs.how == how
        r = g.observe(FRAME, None, 0.0)
        assert r.pointing and r.score == pytest.approx(0.9) and r.box == EXPECTED_BOX


@needs_onnx
def test_torchvision_unbatched_chw_input_and_empty_detections(tmp_path: Path) -> None:
    outs = [
        const("boxes", np.zeros((0, 4)), shape=[0, 4]),
        const("scores", np.zeros(0), shape=[0]),
        const("labels", np.zeros(0, np.int64), TensorProto.INT64, shape=[0]),
    ]
    path = write_model(tmp_path / "tv_empty.onnx", outs, [3, 240, 320])
    g = SsdGate(tv_cfg(path), RuntimeConfig())
    r = g.observe(FRAME, None, 0.0)
    assert not r.pointing and r.reason == "no detection of class 1"


@needs_onnx
def test_uint8_bgr_input(tmp_path: Path) -> None:
    path = write_model(tmp_path / "u8.onnx", tf_outputs(), [1, 300, 300, 3], TensorProto.UINT8)
    g = SsdGate(ssd_cfg(path, input_dtype="uint8", rgb=False), RuntimeConfig())
    frame = np.zeros((480, 640, 3), np.uint8)
    frame[..., 0] = 200  # blue
    x = g._tensor(frame)
    assert x.dtype == np.uint8 and x.shape == (1, 300, 300, 3) and x[0, 0, 0, 0] == 200
    assert g.observe(frame, None, 0.0).pointing


@needs_onnx
def test_float_preprocessing_rgb_nchw_mean_std(tmp_path: Path) -> None:
    path = write_model(tmp_path / "tv.onnx", tv_outputs(), [1, 3, 240, 320])
    g = SsdGate(tv_cfg(path), RuntimeConfig())
    frame = np.zeros((480, 640, 3), np.uint8)
    frame[..., 0] = 255  # pure blue in BGR
    x = g._tensor(frame)
    assert x.dtype == np.float32 and x.shape == (1, 3, 240, 320)
    np.testing.assert_allclose(x[0, :, 5, 5], [-0.485 / 0.229, -0.456 / 0.224,
                                               (1 - 0.406) / 0.225], rtol=1e-5)


@needs_onnx
def test_wrong_outputs_name_the_file_and_what_was_found(tmp_path: Path) -> None:
    path = write_model(tmp_path / "classifier.onnx", [const("logits", [[0.1, 0.9]])],
                       [1, 300, 300, 3])
    with pytest.raises(ModelError) as err:
        SsdGate(ssd_cfg(path), RuntimeConfig())
    msg = str(err.value)
    assert "classifier.onnx" in msg and "do not fit the tf SSD layout" in msg
    assert "found: logits [1, 2] float32" in msg


@needs_onnx
def test_layout_mismatch_suggests_the_other_layout(tmp_path: Path) -> None:
    path = write_model(tmp_path / "tv.onnx", tv_outputs(), [1, 300, 300, 3])
    with pytest.raises(ModelError, match=r"set gate\.ssd\.layout: torchvision"):
        SsdGate(ssd_cfg(path), RuntimeConfig())
    path = write_model(tmp_path / "tf.onnx", tf_outputs(), [1, 3, 240, 320])
    with pytest.raises(ModelError, match=r"named as in the tf layout.*set gate\.ssd\.layout: tf"):
        SsdGate(tv_cfg(path), RuntimeConfig())


@needs_onnx
def test_ambiguous_float_scores_and_classes_are_refused(tmp_path: Path) -> None:
    outs = [const("b", [TF_BOXES[:2]]), const("s", [[1.0, 0.0]]), const("c", [[1.0, 2.0]])]
    with pytest.raises(ModelError, match="cannot tell scores from classes"):
        tf_gate(tmp_path, outs)


@needs_onnx
def test_input_shape_and_type_are_checked(tmp_path: Path) -> None:
    path = write_model(tmp_path / "nchw.onnx", tf_outputs(), [1, 3, 300, 300])
    with pytest.raises(ModelError, match=r"nchw\.onnx: input image has shape \[1, 3, 300, 300\]"):
        SsdGate(ssd_cfg(path), RuntimeConfig())
    path = write_model(tmp_path / "u8.onnx", tf_outputs(), [1, 300, 300, 3], TensorProto.UINT8)
    with pytest.raises(ModelError, match=r"tensor\(uint8\), but gate\.ssd\.input_dtype is float32"):
        SsdGate(ssd_cfg(path), RuntimeConfig())
    dynamic = write_model(tmp_path / "dyn.onnx", tf_outputs(), ["batch", "h", "w", 3])
    assert SsdGate(ssd_cfg(dynamic), RuntimeConfig()).observe(FRAME, None, 0.0).pointing


@needs_onnx
def test_missing_unloadable_and_unset_models(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match=r"nothere\.onnx: model file not found"):
        SsdGate(ssd_cfg(tmp_path / "nothere.onnx"), RuntimeConfig())
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not a model")
    with pytest.raises(ModelError, match=r"bad\.onnx: onnxruntime cannot load it"):
        SsdGate(ssd_cfg(bad), RuntimeConfig())
    with pytest.raises(ModelError, match=r"gate\.ssd\.model is empty"):
        SsdGate(GateConfig(type="ssd"), RuntimeConfig())


@needs_onnx
def test_user_models_need_no_notice_hash(tmp_path: Path) -> None:
    # verify_hashes stays on for the bundled models; the user's SSD is checked for loading only.
    g = tf_gate(tmp_path)
    assert isinstance(g, SsdGate)


# --------------------------------------------------------------------------------------------
# Factory
# --------------------------------------------------------------------------------------------


@needs_onnx
def test_make_gate_picks_the_configured_gate(tmp_path: Path) -> None:
    assert isinstance(make_gate(GateConfig()), PoseGate)
    path = write_model(tmp_path / "tf.onnx", tf_outputs(), [1, 300, 300, 3])
    assert isinstance(make_gate(ssd_cfg(path), runtime=RuntimeConfig()), SsdGate)
    cfg = dataclasses.replace(Config(), gate=ssd_cfg(path))
    assert isinstance(gate_from_config(cfg), SsdGate)
    g = gate_from_config(Config())
    assert isinstance(g, PoseGate) and g.arm == "right" and g.min_visibility == 0.5


# --------------------------------------------------------------------------------------------
# The held pointing direction


@settings(max_examples=80, deadline=None)
@given(st.floats(0.0, 2 * math.pi), st.lists(st.floats(-0.05, 0.05), min_size=2, max_size=9))
def test_held_direction_mean_and_spread_across_the_seam(base: float, offsets) -> None:
    hold = PointingHold(len(offsets))
    for d in offsets:
        hold.add((base + d) % (2 * math.pi))
    mean = hold.mean
    assert mean is not None
    assert abs(math.remainder(mean - base - float(np.mean(offsets)), 2 * math.pi)) < 1e-3
    assert hold.spread_deg == pytest.approx(math.degrees(float(np.std(offsets))), abs=0.05)


def test_held_direction_window_and_reset() -> None:
    hold = PointingHold(3)
    assert hold.mean is None and hold.spread_deg == 0.0
    for a in (0.0, 1.0, 0.0, 0.0, 0.0):  # the swing leaves the window
        hold.add(a)
    assert len(hold) == 3 and hold.spread_deg == 0.0
    hold.add(1.0)
    assert hold.spread_deg > 20.0
    hold.reset()
    assert len(hold) == 0 and hold.mean is None
