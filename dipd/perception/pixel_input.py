"""The pose networks take the warped 8-bit BGR crop itself: the conversion moves into the graph.

MediaPipe's networks want float RGB, ``pixel·scale + offset``.  Converting each crop in numpy
or OpenCV costs two passes (colour order, then scale into float) right after the network, when
the development host's caches are cold (docs/eval.md, section 5).  So at load, in memory (the
file and its hash stay MediaPipe's conversion), the graph is given the uint8 BGR crop:

* **folded** where the input reaches the first convolution through only a zero ``Pad`` and the
  NHWC→NCHW ``Transpose`` (both bundled models): a ``Cast`` to float, the colour order and the
  scale in that convolution's weights, the offset in its bias, and the ``Pad`` value moved to
  the pixel that the offset maps to zero, so the border is what it was, exactly;
* **in explicit nodes** otherwise (an int8 QDQ graph): ``Cast``, a channel ``Gather``, ``Mul``
  and ``Add`` before whatever read the input.

A graph whose input is already uint8 is taken as given.  The outputs equal the float model's on
the same crop to float rounding (tests/test_pixel_input.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dipd.errors import ModelError

BGR_TO_RGB = (2, 1, 0)


@dataclass(frozen=True)
class PixelScaling:
    """How a network's float RGB input is made from 8-bit pixels: ``pixel·scale + offset``."""

    scale: float
    offset: float

    def to_float(self, crop_bgr: np.ndarray) -> np.ndarray:
        """The float RGB input the unedited network takes, from a uint8 BGR crop (in float32
        arithmetic, as OpenCV's ``addWeighted`` computed it before the conversion moved into
        the graph: tools/quantize_models.py calibrates on it)."""
        rgb = crop_bgr[..., BGR_TO_RGB].astype(np.float32)
        return rgb * np.float32(self.scale) + np.float32(self.offset)


def take_bgr8(proto: Any, path: Path, scaling: PixelScaling) -> bool:
    """Edit ``proto`` (an onnx ModelProto, in place) to take uint8 BGR pixels.

    Returns whether it changed (False: the input was uint8 already).  A ModelError names the
    file where the input is not one float N×H×W×3 tensor.
    """
    from onnx import TensorProto

    graph = proto.graph
    weights = {t.name for t in graph.initializer}
    inputs = [i for i in graph.input if i.name not in weights]
    if len(inputs) != 1:
        raise ModelError(f"{path}: {len(inputs)} inputs, expected one image")
    image = inputs[0]
    kind = image.type.tensor_type
    if kind.elem_type == TensorProto.UINT8:
        return False
    dims = [d.dim_value if d.HasField("dim_value") else None for d in kind.shape.dim]
    if kind.elem_type != TensorProto.FLOAT or len(dims) != 4 or dims[3] != 3:
        raise ModelError(f"{path}: input {image.name!r} is not a float N×H×W×3 image "
                         f"(type {kind.elem_type}, shape {dims})")
    floats = f"{image.name}__float"
    if not _fold_into_first_conv(graph, image.name, floats, scaling):
        _convert_in_nodes(graph, image.name, floats, scaling)
    graph.node.insert(0, _node("Cast", [image.name], floats, to=TensorProto.FLOAT))
    kind.elem_type = TensorProto.UINT8
    return True


def _node(op: str, inputs: list[str], output: str, **attrs: Any) -> Any:
    from onnx import helper

    return helper.make_node(op, inputs, [output], name=output, **attrs)


def _readers(graph: Any, name: str) -> list[Any]:
    return [n for n in graph.node if name in n.input]


def _constant(graph: Any, name: str) -> np.ndarray | None:
    """An initializer's value, or a Cast of one (the fp16-stored weights); else None."""
    from onnx import numpy_helper

    for t in graph.initializer:
        if t.name == name:
            return numpy_helper.to_array(t)
    producer = next((n for n in graph.node if name in n.output), None)
    if producer is not None and producer.op_type == "Cast" and producer.input:
        value = _constant(graph, producer.input[0])
        return None if value is None else value.astype(np.float32)
    return None


def _attr(node: Any, name: str, default: Any) -> Any:
    from onnx import helper

    found = [a for a in node.attribute if a.name == name]
    return helper.get_attribute_value(found[0]) if found else default


def _fold_into_first_conv(graph: Any, image: str, floats: str, scaling: PixelScaling) -> bool:
    """The folded edit where the graph is ``image → [zero Pad] → Transpose → Conv``."""
    from onnx import numpy_helper

    node = _sole_reader(graph, image)
    pad = None
    if node is not None and node.op_type == "Pad" and node.input[0] == image:
        pads = _constant(graph, node.input[1]) if len(node.input) > 1 else None
        value = _constant(graph, node.input[2]) if len(node.input) > 2 and node.input[2] else 0.0
        if (_attr(node, "mode", b"constant") not in (b"constant", "constant") or pads is None
                or len(node.input) > 3 or value is None or np.any(value) or pads[3] or pads[7]):
            return False
        pad, node = node, _sole_reader(graph, node.output[0])
    if node is None or node.op_type != "Transpose" or list(_attr(node, "perm", [])) != [0, 3, 1, 2]:
        return False
    conv = _sole_reader(graph, node.output[0])
    if conv is None or conv.op_type != "Conv" or conv.input[0] != node.output[0]:
        return False
    w = _constant(graph, conv.input[1])
    bias = _constant(graph, conv.input[2]) if len(conv.input) > 2 and conv.input[2] else None
    if w is None or w.ndim != 4 or w.shape[1] != 3 or _attr(conv, "group", 1) != 1:
        return False
    if bias is None and len(conv.input) > 2 and conv.input[2]:
        return False
    w64 = w.astype(np.float64)
    bias64 = np.zeros(w.shape[0]) if bias is None else bias.astype(np.float64)
    # conv(W, s·x + b) = conv(s·W, x) + b·ΣW; the colour order is W's input-channel order.
    new_w = w64[:, list(BGR_TO_RGB)] * scaling.scale
    new_bias = bias64 + scaling.offset * w64.sum(axis=(1, 2, 3))
    stem = conv.name or conv.output[0]
    names = (f"{stem}__bgr8_weights", f"{stem}__bgr8_bias")
    graph.initializer.extend([numpy_helper.from_array(new_w.astype(np.float32), names[0]),
                              numpy_helper.from_array(new_bias.astype(np.float32), names[1])])
    old = [n for n in conv.input[1:3] if n]
    conv.input[1] = names[0]
    if len(conv.input) > 2:
        conv.input[2] = names[1]
    else:
        conv.input.append(names[1])
    if pad is not None and scaling.offset:
        # The float model padded with 0, which is the pixel −offset/scale.
        border = f"{pad.name or pad.output[0]}__bgr8_value"
        graph.initializer.append(numpy_helper.from_array(
            np.array(-scaling.offset / scaling.scale, np.float32), border))
        while len(pad.input) < 2:
            pad.input.append("")
        if len(pad.input) == 2:
            pad.input.append(border)
        else:
            pad.input[2] = border
    (pad or node).input[0] = floats
    for name in old:
        _drop_unread(graph, name)
    return True


def _sole_reader(graph: Any, name: str) -> Any | None:
    readers = _readers(graph, name)
    return readers[0] if len(readers) == 1 and list(readers[0].input).count(name) == 1 else None


def _drop_unread(graph: Any, name: str) -> None:
    """Remove what produced ``name`` (a weight or its Cast) once nothing reads it."""
    if _readers(graph, name) or any(o.name == name for o in graph.output):
        return
    producer = next((n for n in graph.node if name in n.output), None)
    if producer is not None:
        graph.node.remove(producer)
        for src in producer.input:
            _drop_unread(graph, src)
        return
    for t in list(graph.initializer):
        if t.name == name:
            graph.initializer.remove(t)


def _convert_in_nodes(graph: Any, image: str, floats: str, scaling: PixelScaling) -> None:
    """The conversion as nodes of its own, before every reader of the image."""
    from onnx import numpy_helper

    readers = _readers(graph, image)
    rgb, scaled, done = f"{image}__rgb", f"{image}__scaled", f"{image}__converted"
    graph.initializer.extend([
        numpy_helper.from_array(np.array(BGR_TO_RGB, np.int64), f"{image}__channels"),
        numpy_helper.from_array(np.array(scaling.scale, np.float32), f"{image}__scale"),
        numpy_helper.from_array(np.array(scaling.offset, np.float32), f"{image}__offset"),
    ])
    graph.node.insert(0, _node("Add", [scaled, f"{image}__offset"], done))
    graph.node.insert(0, _node("Mul", [rgb, f"{image}__scale"], scaled))
    graph.node.insert(0, _node("Gather", [floats, f"{image}__channels"], rgb, axis=3))
    for reader in readers:
        for i, name in enumerate(reader.input):
            if name == image:
                reader.input[i] = done
