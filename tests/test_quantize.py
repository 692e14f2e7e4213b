"""tools/quantize_models.py's graph surgery, on the shipped landmark model (no calibration)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort

from dipd.perception.blazepose import LANDMARK_OUTPUTS
from dipd.perception.models import cut_to_outputs, default_models_dir

ROOT = Path(__file__).resolve().parents[1]


def _tool():
    spec = importlib.util.spec_from_file_location("quantize_models",
                                                  ROOT / "tools" / "quantize_models.py")
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    sys.modules["quantize_models"] = mod
    spec.loader.exec_module(mod)
    return mod


def test_folding_the_fp16_weights_changes_no_output_and_the_heads_are_found() -> None:
    q = _tool()
    data, _before, _after = cut_to_outputs(default_models_dir() / "pose_landmark_full.onnx",
                                           LANDMARK_OUTPUTS)
    model = onnx.load_model_from_string(data)
    fold_from = sum(n.op_type == "Cast" for n in model.graph.node)
    q.fold_fp16_weights(model)
    assert fold_from > 100 and not any(n.op_type == "Cast" for n in model.graph.node)
    heads = q.head_convs(model)
    assert len(heads) == 3 and len(set(heads)) == 3  # landmarks, flag, heatmap
    x = np.random.default_rng(1).random((1, 256, 256, 3), dtype=np.float32)
    a = ort.InferenceSession(data).run(None, {"image": x})
    b = ort.InferenceSession(model.SerializeToString()).run(None, {"image": x})
    for u, v in zip(a, b, strict=True):
        np.testing.assert_array_equal(u, v)


def test_the_notice_section_is_replaced_not_appended(tmp_path: Path) -> None:
    q = _tool()
    notice = tmp_path / "NOTICE"
    notice.write_text("head\nLicence of the MediaPipe models\nlicence text\n", encoding="utf-8")
    for digest in ("a" * 64, "b" * 64):
        q.write_notice(notice, q.notice_section(digest, "c" * 64, 3, {"onnx": "1"}, "recipe"))
    text = notice.read_text(encoding="utf-8")
    assert text.count(q.BEGIN) == 1 and f"sha256 {'b' * 64}  {q.TARGET}" in text
    assert "a" * 64 not in text and text.endswith("licence text\n")


def test_an_int8_qdq_model_takes_the_8_bit_crop_through_explicit_nodes(tmp_path: Path) -> None:
    """The int8 file (QDQ first, nothing to fold) gets the conversion as nodes of its own, and
    answers the 8-bit crop exactly as it answers the float input it was quantized for."""
    from onnxruntime.quantization import QuantFormat, QuantType, quantize_static

    from dipd.perception.blazepose import LANDMARK_PIXELS
    from dipd.perception.pixel_input import take_bgr8

    q = _tool()
    data, _before, _after = cut_to_outputs(default_models_dir() / "pose_landmark_full.onnx",
                                           LANDMARK_OUTPUTS)
    model = onnx.load_model_from_string(data)
    q.fold_fp16_weights(model)
    fp32, int8 = tmp_path / "fp32.onnx", tmp_path / "int8.onnx"
    onnx.save(model, fp32)
    rng = np.random.default_rng(2)
    crops = [rng.integers(0, 256, (1, 256, 256, 3), dtype=np.uint8) for _ in range(3)]
    quantize_static(str(fp32), str(int8), q.Reader("image", [LANDMARK_PIXELS.to_float(c)
                                                             for c in crops[:2]]),
                    quant_format=QuantFormat.QDQ, per_channel=True,
                    weight_type=QuantType.QInt8, activation_type=QuantType.QUInt8)
    edited = onnx.load(str(int8))
    assert take_bgr8(edited, int8, LANDMARK_PIXELS)
    assert [n.op_type for n in edited.graph.node[:4]] == ["Cast", "Gather", "Mul", "Add"]
    as_float = LANDMARK_PIXELS.to_float(crops[2])
    float_in = ort.InferenceSession(str(int8)).run(None, {"image": as_float})
    pixels_in = ort.InferenceSession(edited.SerializeToString()).run(None, {"image": crops[2]})
    for u, v in zip(float_in, pixels_in, strict=True):
        np.testing.assert_array_equal(u, v)
