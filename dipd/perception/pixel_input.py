"""The pose networks take the warped 8-bit BGR crop itself: the conversion moves into the graph.

MediaPipe's networks want float RGB, ``pixel·scale + offset``.  Converting each crop in numpy
or OpenCV costs two passes (colour order, then scale into float) right after the network, when
the development host's caches are cold (docs/eval.md, section 5).  So at load, in memory (the
file and its hash stay MediaPipe's conversion), the graph is given the uint8 BGR crop:

* **folded** where the input reaches the first convolution through only a zero ``Pad`` and the
  NHWC→NCHW ``Transpose`` (both bundled models): a ``Cast`` to float, the colour order and the
  scale in that convolution's weights, the offset in its bias, and the ``Pad`` value moved to
  the pixel that the offset maps to zero, so the border is the float model's (to rounding);
* **in explicit nodes** otherwise (an int8 QDQ graph; a convolution that pads with zeros itself
  while the offset is not zero; anything read by more than the next node): ``Cast``, a channel
  ``Gather``, ``Mul`` and ``Add`` before whatever read the input.

A graph whose input is already uint8 is taken as given.  The outputs equal the float model's on
the same crop to float rounding (tests/test_pixel_input.py).  Readers inside subgraphs (If,
Loop) are not looked for: MediaPipe's networks have none.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dipd.errors import ModelError

log = logging.getLogger(__name__)

BGR_TO_RGB = (2, 1, 0)


@dataclass(frozen=True)
class PixelScaling:
    """How a network's float RGB input is made from 8-bit pixels: ``pixel·scale + offset``."""

    scale: float
    offset: float

    def to_float(self, crop_bgr: np.ndarray) -> np.ndarray:
        """The float RGB input the unedited network takes, from a uint8 BGR crop, in float32
        arithmetic (for offset 0, the landmark model's, what OpenCV's ``addWeighted`` gave
        before the conversion moved into the graph, bit for bit: tools/quantize_models.py
        calibrates on it; otherwise within one float32 ulp of it)."""
        rgb = crop_bgr[..., BGR_TO_RGB].astype(np.float32)
        return rgb * np.float32(self.scale) + np.float32(self.offset)


def data_inputs(graph: Any) -> list[Any]:
    """The graph's inputs that are not weights (an old IR lists initializers as inputs too)."""
    weights = {t.name for t in graph.initializer}
    return [i for i in graph.input if i.name not in weights]


def take_bgr8(proto: Any, path: Path, scaling: PixelScaling) -> bool:
    """Edit ``proto`` (an onnx ModelProto, in place) to take uint8 BGR pixels.

    Returns whether it changed (False: the input was uint8 already).  A ModelError names the
    file where the input is not one float N×H×W×3 tensor, or the graph cannot be read.
    """
    from onnx import TensorProto

    graph = proto.graph
    inputs = data_inputs(graph)
    if len(inputs) != 1:
        raise ModelError(f"{path}: {len(inputs)} inputs, expected one image")
    image = inputs[0]
    kind = image.type.tensor_type
    if kind.elem_type == TensorProto.UINT8:
        log.info("%s: input %r is uint8 already: fed the BGR crop as it is", path.name,
                 image.name)
        return False
    dims = [d.dim_value if d.HasField("dim_value") else None for d in kind.shape.dim]
    if kind.elem_type != TensorProto.FLOAT or len(dims) != 4 or dims[3] != 3:
        raise ModelError(f"{path}: input {image.name!r} is not a float N×H×W×3 image "
                         f"(type {kind.elem_type}, shape {dims})")
    if any(o.name == image.name for o in graph.output):
        raise ModelError(f"{path}: input {image.name!r} is also an output of the graph")
    names = _Names(graph)
    floats = names.new(f"{image.name}__float")
    try:
        if not _fold_into_first_conv(graph, image.name, floats, scaling, names):
            _convert_in_nodes(graph, image.name, floats, scaling, names)
    except (ValueError, TypeError, KeyError) as exc:  # numpy_helper on odd weights
        raise ModelError(f"{path}: cannot give it 8-bit input ({exc})") from None
    graph.node.insert(0, _node("Cast", [image.name], floats, to=TensorProto.FLOAT))
    kind.elem_type = TensorProto.UINT8
    return True


class _Names:
    """Fresh tensor names: none taken by the graph's tensors, weights, inputs or outputs."""

    def __init__(self, graph: Any) -> None:
        self._taken = {t.name for t in graph.initializer}
        self._taken |= {v.name for v in (*graph.input, *graph.output, *graph.value_info)}
        self._taken |= {n for node in graph.node for n in (*node.input, *node.output)}

    def new(self, wanted: str) -> str:
        name, n = wanted, 1
        while name in self._taken:
            name, n = f"{wanted}_{n}", n + 1
        self._taken.add(name)
        return name


def _node(op: str, inputs: list[str], output: str, **attrs: Any) -> Any:
    from onnx import helper

    return helper.make_node(op, inputs, [output], name=output, **attrs)


def _readers(graph: Any, name: str) -> list[Any]:
    return [n for n in graph.node if name in n.input]


def _sole_reader(graph: Any, name: str) -> Any | None:
    """The one node reading ``name``, once; None if more read it (a graph output counts)."""
    readers = _readers(graph, name)
    if any(o.name == name for o in graph.output) or len(readers) != 1:
        return None
    return readers[0] if list(readers[0].input).count(name) == 1 else None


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


def _zero_pad(graph: Any, node: Any) -> bool:
    """A constant-mode ``Pad`` of the spatial axes only, with 0 (opset ≥ 11: pads an input)."""
    if _attr(node, "mode", b"constant") != b"constant" or not 2 <= len(node.input) <= 3:
        return False
    pads = _constant(graph, node.input[1])
    value = _constant(graph, node.input[2]) if len(node.input) == 3 and node.input[2] else 0.0
    return (pads is not None and pads.shape == (8,) and value is not None and not np.any(value)
            and not pads[3] and not pads[7])


def _fold_into_first_conv(graph: Any, image: str, floats: str, scaling: PixelScaling,
                          names: _Names) -> bool:
    """The folded edit where the graph is ``image → [zero Pad] → Transpose → Conv``.

    Every check comes before the first change: a graph this declines is left as it was.
    """
    from onnx import numpy_helper

    node = _sole_reader(graph, image)
    pad = None
    if node is not None and node.op_type == "Pad" and node.input[0] == image:
        if not _zero_pad(graph, node):
            return False
        pad, node = node, _sole_reader(graph, node.output[0])
    if node is None or node.op_type != "Transpose" or list(_attr(node, "perm", [])) != [0, 3, 1, 2]:
        return False
    conv = _sole_reader(graph, node.output[0])
    if conv is None or conv.op_type != "Conv" or conv.input[0] != node.output[0]:
        return False
    if scaling.offset and (_attr(conv, "auto_pad", b"NOTSET") not in (b"NOTSET", b"VALID")
                           or any(_attr(conv, "pads", []))):
        return False  # its own zero padding is not the pixel the offset maps to 0
    w = _constant(graph, conv.input[1])
    has_bias = len(conv.input) > 2 and bool(conv.input[2])
    bias = _constant(graph, conv.input[2]) if has_bias else None
    if w is None or w.ndim != 4 or w.shape[1] != 3:  # 3 channels a group of 3: group 1
        return False
    if has_bias and bias is None:
        return False
    w64 = w.astype(np.float64)
    bias64 = bias.astype(np.float64) if bias is not None else np.zeros(w.shape[0])
    # conv(W, s·x + b) = conv(s·W, x) + b·ΣW; the colour order is W's input-channel order.
    new_w = w64[:, list(BGR_TO_RGB)] * scaling.scale
    new_bias = bias64 + scaling.offset * w64.sum(axis=(1, 2, 3))
    stem = conv.name or conv.output[0]
    w_name, b_name = names.new(f"{stem}__bgr8_weights"), names.new(f"{stem}__bgr8_bias")
    graph.initializer.extend([numpy_helper.from_array(new_w.astype(np.float32), w_name),
                              numpy_helper.from_array(new_bias.astype(np.float32), b_name)])
    old = [n for n in conv.input[1:3] if n]
    conv.input[1] = w_name
    if len(conv.input) > 2:
        conv.input[2] = b_name
    else:
        conv.input.append(b_name)
    if pad is not None and scaling.offset:
        # The float model padded with 0, which is the pixel −offset/scale.
        border = names.new(f"{pad.name or pad.output[0]}__bgr8_value")
        graph.initializer.append(numpy_helper.from_array(
            np.array(-scaling.offset / scaling.scale, np.float32), border))
        if len(pad.input) == 2:
            pad.input.append(border)
        else:
            pad.input[2] = border
    (pad or node).input[0] = floats
    for name in old:
        _drop_unread(graph, name)
    return True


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
    for field in (graph.initializer, graph.input):  # an old IR lists weights as inputs too
        for item in [t for t in field if t.name == name]:
            field.remove(item)


def _convert_in_nodes(graph: Any, image: str, floats: str, scaling: PixelScaling,
                      names: _Names) -> None:
    """The conversion as nodes of its own, before every reader of the image."""
    from onnx import numpy_helper

    readers = _readers(graph, image)
    channels, scale, offset = (names.new(f"{image}__{k}") for k in ("channels", "scale", "offset"))
    rgb, scaled, done = (names.new(f"{image}__{k}") for k in ("rgb", "scaled", "converted"))
    graph.initializer.extend([
        numpy_helper.from_array(np.array(BGR_TO_RGB, np.int64), channels),
        numpy_helper.from_array(np.array(scaling.scale, np.float32), scale),
        numpy_helper.from_array(np.array(scaling.offset, np.float32), offset),
    ])
    for i, node in enumerate([_node("Gather", [floats, channels], rgb, axis=3),
                              _node("Mul", [rgb, scale], scaled),
                              _node("Add", [scaled, offset], done)]):
        graph.node.insert(i, node)  # first, in this order (the Cast goes in front of them)
    for reader in readers:
        for i, name in enumerate(reader.input):
            if name == image:
                reader.input[i] = done
