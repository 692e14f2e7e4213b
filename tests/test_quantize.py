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
