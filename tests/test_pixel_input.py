"""The pose networks take uint8 BGR crops: their float conversion, moved into the graph, is the
float model's on the same pixels (dipd/perception/pixel_input.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
from onnx import TensorProto, helper, numpy_helper

from dipd.errors import ModelError
from dipd.perception.blazepose import (
    DETECTOR_OUTPUTS,
    DETECTOR_PIXELS,
    LANDMARK_OUTPUTS,
    LANDMARK_PIXELS,
)
from dipd.perception.models import cut_proto, default_models_dir, load_proto
from dipd.perception.pixel_input import PixelScaling, take_bgr8

RNG = np.random.default_rng(7)


def run(proto: onnx.ModelProto, x: np.ndarray) -> list[np.ndarray]:
    session = ort.InferenceSession(proto.SerializeToString(), providers=["CPUExecutionProvider"])
    return session.run(None, {session.get_inputs()[0].name: x})


def crop(size: int) -> np.ndarray:
    """A crop with a smooth picture and noise, so every border pixel matters."""
    y, x = np.mgrid[0:size, 0:size]
    smooth = np.dstack([x, y, x + y]) * (255.0 / (2 * size))
    noise = RNG.integers(-40, 40, (size, size, 3))
    return np.clip(smooth + noise, 0, 255).astype(np.uint8)[None]


@pytest.mark.parametrize(("name", "keep", "pixels"), [
    ("pose_landmark_full.onnx", LANDMARK_OUTPUTS, LANDMARK_PIXELS),
    ("pose_detection.onnx", DETECTOR_OUTPUTS, DETECTOR_PIXELS),
])
def test_bundled_models_fold_the_conversion_into_their_first_conv(name, keep, pixels) -> None:
    path = default_models_dir() / name
    float_model = cut_proto(load_proto(path), path, keep)
    edited = cut_proto(load_proto(path), path, keep)
    assert take_bgr8(edited, path, pixels)
    ops = [n.op_type for n in edited.graph.node]
    # Folded: one Cast in front, no conversion nodes, the fp16 weights' two Casts gone.
    assert ops[:2] == ["Cast", "Pad"] and "Gather" not in ops[:4], ops[:6]
    assert len(ops) == len(float_model.graph.node) - 1
    read = {name for n in edited.graph.node for name in n.input}
    assert all(t.name in read for t in edited.graph.initializer)  # the old weights are gone
    assert edited.graph.input[0].type.tensor_type.elem_type == TensorProto.UINT8
    pixels_in = crop(edited.graph.input[0].type.tensor_type.shape.dim[1].dim_value)
    want = run(float_model, pixels.to_float(pixels_in))
    got = run(edited, pixels_in)
    for w, g in zip(want, got, strict=True):
        np.testing.assert_allclose(g, w, rtol=1e-4, atol=1e-4 * max(1.0, np.abs(w).max()))


def tiny(first: str | None = "Pad", with_bias: bool = True, *, pad_value: float | None = None,
         pad_mode: str = "constant", pads: tuple[int, ...] = (0, 1, 1, 0, 0, 1, 1, 0),
         conv: dict | None = None, also_read: str | None = None) -> onnx.ModelProto:
    """image (1×6×6×3 float) → ``first`` (Pad, Mul or None) → Transpose → Conv(3×3) → out.

    ``also_read``: a tensor (``image``, ``p``, ``t``, ``w``) that an Identity also reads, as a
    second graph output; ``conv``: the Conv's own attributes (its padding, its group).
    """
    conv = conv or {}
    group = conv.get("group", 1)
    w = RNG.normal(size=(3 if group == 3 else 4, 3 // group, 3, 3)).astype(np.float32)
    inits = [numpy_helper.from_array(w, "w"),
             numpy_helper.from_array(np.array(pads, np.int64), "pads"),
             numpy_helper.from_array(np.array(1.5, np.float32), "k")]
    conv_in = ["t", "w"]
    if with_bias:
        inits.append(numpy_helper.from_array(RNG.normal(size=w.shape[0]).astype(np.float32), "b"))
        conv_in.append("b")
    pad_in = ["image", "pads"]
    if pad_value is not None:
        inits.append(numpy_helper.from_array(np.array(pad_value, np.float32), "v"))
        pad_in.append("v")
    nodes = [helper.make_node("Transpose", ["p" if first else "image"], ["t"], perm=[0, 3, 1, 2]),
             helper.make_node("Conv", conv_in, ["out"], kernel_shape=[3, 3], **conv)]
    if first == "Pad":
        nodes.insert(0, helper.make_node("Pad", pad_in, ["p"], mode=pad_mode))
    elif first == "Mul":
        nodes.insert(0, helper.make_node("Mul", ["image", "k"], ["p"]))
    outputs = [helper.make_tensor_value_info("out", TensorProto.FLOAT, [None] * 4)]
    if also_read:
        nodes.append(helper.make_node("Identity", [also_read], ["also"]))
        outputs.append(helper.make_tensor_value_info("also", TensorProto.FLOAT, [None] * 4))
    graph = helper.make_graph(
        nodes, "tiny", [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 6, 6, 3])],
        outputs, inits)
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])


def edited_equals_float(model: onnx.ModelProto, pixels: PixelScaling) -> bool:
    """Edit a copy, check it against the float model on one crop; returns whether it folded."""
    edited = onnx.ModelProto()
    edited.CopyFrom(model)
    assert take_bgr8(edited, Path("tiny.onnx"), pixels)
    onnx.checker.check_model(edited, full_check=True)
    x = crop(6)
    for got, want in zip(run(edited, x), run(model, pixels.to_float(x)), strict=True):
        if got.dtype == np.uint8:  # the Identity of the image itself: the pixels, as given
            np.testing.assert_array_equal(got, x)
            continue
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-4)
    return not any(n.op_type == "Gather" for n in edited.graph.node)


@pytest.mark.parametrize("pixels", [PixelScaling(1 / 255, 0.0), PixelScaling(2 / 255, -1.0),
                                    PixelScaling(0.5, 3.0)])
@pytest.mark.parametrize(("first", "with_bias"), [("Pad", True), ("Pad", False), ("Mul", True)])
def test_folded_or_in_nodes_the_outputs_are_the_float_models(pixels, first, with_bias) -> None:
    """A zero Pad folds (its value moved to the pixel the offset maps to 0), with or without a
    bias; anything else before the Transpose gets the conversion in nodes of its own."""
    assert edited_equals_float(tiny(first, with_bias), pixels) == (first == "Pad")


OFFSET = PixelScaling(2 / 255, -1.0)


@pytest.mark.parametrize(("case", "options", "folds"), [
    ("a zero Pad value given", {"pad_value": 0.0}, True),
    ("a Pad value not zero", {"pad_value": 7.0}, False),
    ("a reflecting Pad", {"pad_mode": "reflect"}, False),
    ("the Conv pads with zeros itself", {"first": None, "conv": {"pads": [1, 1, 1, 1]}}, False),
    ("the Conv pads SAME itself", {"conv": {"auto_pad": "SAME_UPPER"}}, False),
    ("a depthwise first Conv", {"conv": {"group": 3}}, False),
    ("the image read twice", {"also_read": "image"}, False),
    ("the Pad's output read twice", {"also_read": "p"}, False),
    ("the Transpose's output read twice", {"also_read": "t"}, False),
    ("the weights read twice", {"also_read": "w"}, True),
])
def test_each_graph_the_fold_cannot_take_gets_nodes_and_the_same_answer(case, options,
                                                                        folds) -> None:
    assert edited_equals_float(tiny(**options), OFFSET) == folds, case


def test_a_pad_of_the_channels_is_not_a_zero_border() -> None:
    """(A whole graph padding its channels would not reach a 3-channel convolution.)"""
    from dipd.perception.pixel_input import _zero_pad

    model = tiny("Pad", pads=(0, 1, 1, 1, 0, 1, 1, 0))
    assert not _zero_pad(model.graph, model.graph.node[0])
    model = tiny("Pad")
    assert _zero_pad(model.graph, model.graph.node[0])


def test_a_conv_padding_itself_still_folds_without_an_offset() -> None:
    model = tiny("Pad", conv={"pads": [1, 1, 1, 1]})
    assert edited_equals_float(model, LANDMARK_PIXELS)


def test_new_names_do_not_collide_with_the_graphs() -> None:
    model = tiny("Pad")
    model.graph.node[0].output[0] = "image__float"  # the name the edit would take
    model.graph.node[1].input[0] = "image__float"
    assert edited_equals_float(model, OFFSET)


def test_a_uint8_input_is_taken_as_given_and_a_non_image_is_refused() -> None:
    model = tiny("Pad")
    assert take_bgr8(model, Path("tiny.onnx"), LANDMARK_PIXELS)
    again = model.SerializeToString()
    assert not take_bgr8(model, Path("tiny.onnx"), LANDMARK_PIXELS)
    assert model.SerializeToString() == again
    grey = tiny("Pad")
    grey.graph.input[0].type.tensor_type.shape.dim[3].dim_value = 1
    with pytest.raises(ModelError, match=r"grey\.onnx: input 'image' is not a float N×H×W×3"):
        take_bgr8(grey, Path("grey.onnx"), LANDMARK_PIXELS)
    two = tiny("Pad")
    two.graph.input.append(helper.make_tensor_value_info("extra", TensorProto.FLOAT, [1]))
    with pytest.raises(ModelError, match=r"two\.onnx: 2 inputs, expected one image"):
        take_bgr8(two, Path("two.onnx"), LANDMARK_PIXELS)
    echo = tiny("Pad")
    echo.graph.output.append(helper.make_tensor_value_info("image", TensorProto.FLOAT, None))
    with pytest.raises(ModelError, match=r"echo\.onnx: input 'image' is also an output"):
        take_bgr8(echo, Path("echo.onnx"), LANDMARK_PIXELS)


def test_the_pose_stages_refuse_a_session_that_takes_floats(tmp_path: Path) -> None:
    """Loaded without ``pixels=``, a network would be fed 8-bit crops it does not expect."""
    from dipd.config import Config
    from dipd.perception.blazepose import LandmarkModel, PoseDetector
    from dipd.perception.models import OnnxModel

    models = default_models_dir()
    runtime = Config().pose.runtime
    for name, stage in (("pose_landmark_full.onnx", LandmarkModel),
                        ("pose_detection.onnx", PoseDetector)):
        model = OnnxModel(models / name, runtime, models / "NOTICE")
        assert model.input_dtype == np.float32
        with pytest.raises(ModelError, match=rf"{name}: \w+ input float32 .* expected uint8"):
            stage(model)


def test_to_float_is_the_rgb_order_scaled_in_float32() -> None:
    x = crop(4)
    got = DETECTOR_PIXELS.to_float(x)
    assert got.dtype == np.float32
    np.testing.assert_allclose(got[..., 0], x[..., 2] * (2 / 255) - 1.0, atol=1e-6)
    np.testing.assert_allclose(got[..., 2], x[..., 0] * (2 / 255) - 1.0, atol=1e-6)
