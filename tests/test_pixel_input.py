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
    assert edited.graph.input[0].type.tensor_type.elem_type == TensorProto.UINT8
    pixels_in = crop(edited.graph.input[0].type.tensor_type.shape.dim[1].dim_value)
    want = run(float_model, pixels.to_float(pixels_in))
    got = run(edited, pixels_in)
    for w, g in zip(want, got, strict=True):
        np.testing.assert_allclose(g, w, rtol=1e-4, atol=1e-4 * max(1.0, np.abs(w).max()))


def tiny(first: str, with_bias: bool = True) -> onnx.ModelProto:
    """image (1×6×6×3 float) → ``first`` → Transpose → Conv(3×3, SAME by the Pad) → output."""
    w = RNG.normal(size=(4, 3, 3, 3)).astype(np.float32)
    inits = [numpy_helper.from_array(w, "w"),
             numpy_helper.from_array(np.array([0, 1, 1, 0, 0, 1, 1, 0], np.int64), "pads"),
             numpy_helper.from_array(np.array(1.5, np.float32), "k")]
    conv_in = ["t", "w"]
    if with_bias:
        inits.append(numpy_helper.from_array(RNG.normal(size=4).astype(np.float32), "b"))
        conv_in.append("b")
    lead = (helper.make_node("Pad", ["image", "pads"], ["p"]) if first == "Pad"
            else helper.make_node("Mul", ["image", "k"], ["p"]))
    nodes = [lead, helper.make_node("Transpose", ["p"], ["t"], perm=[0, 3, 1, 2]),
             helper.make_node("Conv", conv_in, ["out"], kernel_shape=[3, 3])]
    graph = helper.make_graph(
        nodes, "tiny", [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 6, 6, 3])],
        [helper.make_tensor_value_info("out", TensorProto.FLOAT, [1, 4, None, None])], inits)
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])


@pytest.mark.parametrize("pixels", [PixelScaling(1 / 255, 0.0), PixelScaling(2 / 255, -1.0),
                                    PixelScaling(0.5, 3.0)])
@pytest.mark.parametrize(("first", "with_bias"), [("Pad", True), ("Pad", False), ("Mul", True)])
def test_folded_or_in_nodes_the_outputs_are_the_float_models(pixels, first, with_bias) -> None:
    """A zero Pad folds (its value moved to the pixel the offset maps to 0), with or without a
    bias; anything else before the Transpose gets the conversion in nodes of its own."""
    model = tiny(first, with_bias)
    edited = onnx.ModelProto()
    edited.CopyFrom(model)
    assert take_bgr8(edited, Path("tiny.onnx"), pixels)
    onnx.checker.check_model(edited)
    folded = not any(n.op_type == "Gather" for n in edited.graph.node)
    assert folded == (first == "Pad")
    x = crop(6)
    np.testing.assert_allclose(run(edited, x)[0], run(model, pixels.to_float(x))[0],
                               rtol=1e-5, atol=1e-4)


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


def test_to_float_is_the_rgb_order_scaled_in_float32() -> None:
    x = crop(4)
    got = DETECTOR_PIXELS.to_float(x)
    assert got.dtype == np.float32
    np.testing.assert_allclose(got[..., 0], x[..., 2] * (2 / 255) - 1.0, atol=1e-6)
    np.testing.assert_allclose(got[..., 2], x[..., 0] * (2 / 255) - 1.0, atol=1e-6)
