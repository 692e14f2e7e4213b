#!/usr/bin/env python3
"""Build the int8 landmark model (``pose.runtime.precision: int8``) from the shipped fp32 one.

Why int8 and why only the landmark model: in video mode the landmark network runs on every
frame and the detector only to (re)acquire a diver, so the landmark network is the cost.

How (reproducible: same inputs, same pinned tools, same bytes; tools/requirements-quantize.txt):

1. the shipped ``pose_landmark_full.onnx`` (hash-checked against models/NOTICE), cut to the
   outputs dipd reads exactly as the daemon cuts it at load, its fp16-stored weights folded
   to fp32 initialisers (the quantiser only quantises weights it can see as initialisers);
2. calibration on real frames: the landmark inputs dipd's own fp32 pipeline feeds the network
   on the shared dance video (video mode, every frame, plus the same frames mirrored) and on
   the shared photos (static mode); their sha256 is recorded;
3. ``onnxruntime.quantization.quantize_static``: QDQ, per-channel QInt8 weights, QUInt8
   activations, MinMax calibration; the three output heads (the last Conv of landmarks, flag
   and heatmap) stay float, so the coordinates are not rounded to 8 bits at the end
   (``--ops``, ``--calibrate`` and ``--min-sqnr`` try other recipes);
4. writes ``models/pose_landmark_full.int8.onnx`` and its ``sha256`` line (with provenance)
   into models/NOTICE, replacing the previous int8 section.

Run from the repository root: ``make models-int8`` (or ``.venv/bin/python
tools/quantize_models.py``).  It reads ``../shared/data/real/`` (the licence-clean video and
photos); nothing is downloaded.

Measured (docs/eval.md, "int8"): every recipe tried loses the pose (landmarks 30–100 px off
in the 256 px input, the presence flag falls below 0.5) and none is faster than fp32 on an
AVX2 CPU without VNNI, so the int8 file is not shipped and fp32 stays the default.
"""

from __future__ import annotations

import argparse
import hashlib
import platform
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # dipd from this checkout
REAL = REPO.parent / "shared" / "data" / "real"
VIDEO = "dance_pose_1.mp4"
PHOTOS = ("frisbee.jpg", "tennis_in_crowd.jpg", "ski.jpg", "diver_arms_out.jpg")
SOURCE = "pose_landmark_full.onnx"
TARGET = "pose_landmark_full.int8.onnx"
BEGIN = "int8 models (tools/quantize_models.py)"
END = "end of int8 models"


def read_video(path: Path) -> list[np.ndarray]:
    """Every decodable frame of the video, through dipd's own file source."""
    from dipd.errors import InputError
    from dipd.sources.files import BadFrame, FileSource

    try:
        frames = [f.image for f in FileSource(path) if not isinstance(f, BadFrame)]
    except InputError as exc:
        raise SystemExit(f"quantize: {exc}") from None
    if not frames:
        raise SystemExit(f"quantize: {path}: no frames (is ../shared/data/real/ beside the repo?)")
    return frames


def calibration_inputs(real: Path) -> list[np.ndarray]:
    """The fp32 landmark network's float inputs, from the crops dipd's pipeline makes on real
    frames (the int8 model is quantized from the unedited, float-input graph)."""
    from dipd.config import Config
    from dipd.perception.blazepose import LANDMARK_PIXELS
    from dipd.perception.pose import BlazePose

    pose = BlazePose(Config().pose, warm_up=False)
    inputs: list[np.ndarray] = []
    original = pose.landmarker.preprocess

    def keep(frame: np.ndarray, roi) -> np.ndarray:  # type: ignore[no-untyped-def]
        crop = original(frame, roi)
        inputs.append(LANDMARK_PIXELS.to_float(crop))
        return crop

    pose.landmarker.preprocess = keep  # type: ignore[method-assign]
    frames = read_video(real / VIDEO)
    for clip in (frames, [np.ascontiguousarray(f[:, ::-1]) for f in frames]):
        pose.reset()
        for i, frame in enumerate(clip):
            pose.process(frame, i / 30.0)
    pose.static = True
    for name in PHOTOS:
        image = cv2.imread(str(real / name), cv2.IMREAD_COLOR)
        if image is None:
            raise SystemExit(f"quantize: cannot read {real / name}")
        pose.reset()
        pose.process(image)
    return inputs


def fold_fp16_weights(model) -> None:  # type: ignore[no-untyped-def]
    """Replace each fp16 initialiser → Cast(fp32) pair by one fp32 initialiser, in place."""
    from onnx import TensorProto, numpy_helper

    inits = {t.name: t for t in model.graph.initializer}
    keep_nodes, new_inits = [], []
    for node in model.graph.node:
        src = node.input[0] if node.op_type == "Cast" and node.input else None
        to = next((a.i for a in node.attribute if a.name == "to"), None)
        if src in inits and inits[src].data_type == TensorProto.FLOAT16 and to == TensorProto.FLOAT:
            value = numpy_helper.to_array(inits[src]).astype(np.float32)
            new_inits.append(numpy_helper.from_array(value, node.output[0]))
        else:
            keep_nodes.append(node)
    used = {i for n in keep_nodes for i in n.input}
    kept = [t for t in model.graph.initializer if t.name in used]
    del model.graph.node[:]
    model.graph.node.extend(keep_nodes)
    del model.graph.initializer[:]
    model.graph.initializer.extend(kept + new_inits)


def head_convs(model) -> list[str]:  # type: ignore[no-untyped-def]
    """The last Conv before each graph output: kept float so outputs are not 8-bit rounded."""
    producer = {o: n for n in model.graph.node for o in n.output}
    names = []
    for out in model.graph.output:
        node = producer[out.name]
        while node.op_type != "Conv":
            node = producer[next(i for i in node.input if i in producer)]
        names.append(node.name)
    return names


def weak_layers(fp32: Path, qdq: Path, name: str, inputs: list[np.ndarray],
                min_sqnr: float) -> list[str]:
    """The Conv nodes whose own int8 error (SQNR, dB, on ``inputs``) is below ``min_sqnr``."""
    import onnx
    from onnxruntime.quantization.qdq_loss_debug import (
        collect_activations,
        compute_activation_error,
        create_activation_matching,
        modify_model_output_intermediate_tensors,
    )

    aug_f, aug_q = fp32.with_suffix(".aug.onnx"), qdq.with_suffix(".aug.onnx")
    modify_model_output_intermediate_tensors(str(fp32), str(aug_f))
    modify_model_output_intermediate_tensors(str(qdq), str(aug_q))
    feeds = [{name: t} for t in inputs]
    errors = compute_activation_error(create_activation_matching(
        collect_activations(str(aug_q), iter(feeds)), collect_activations(str(aug_f), iter(feeds))))
    producer = {o: n for n in onnx.load(str(fp32)).graph.node for o in n.output}
    return [producer[t].name for t, e in errors.items()
            if t in producer and producer[t].op_type == "Conv" and e.get("qdq_err", 1e9) < min_sqnr]


class Reader:
    """onnxruntime's CalibrationDataReader over a list of input tensors."""

    def __init__(self, name: str, tensors: list[np.ndarray]) -> None:
        self._it: Iterator[np.ndarray] = iter(tensors)
        self.name = name

    def get_next(self) -> dict[str, np.ndarray] | None:
        t = next(self._it, None)
        return None if t is None else {self.name: t}


def notice_section(digest: str, calib_sha: str, n: int, versions: dict[str, str],
                   recipe: str) -> str:
    lines = [
        BEGIN,
        "-" * len(BEGIN),
        f"{TARGET}: {SOURCE} cut to landmarks, pose_flag and heatmap, its weights",
        "quantized to int8 with onnxruntime.quantization (QDQ, per-channel QInt8 weights,",
        f"QUInt8 activations, the three output heads float; {recipe}).",
        f"calibration: {n} landmark inputs from ../shared/data/real/{VIDEO} (video mode,",
        f"as is and mirrored) and {', '.join(PHOTOS)}; sha256 {calib_sha}",
        "tools: " + ", ".join(f"{k} {v}" for k, v in versions.items()),
        f"sha256 {digest}  {TARGET}",
        END,
    ]
    return "\n".join(lines) + "\n"


def write_notice(notice: Path, section: str) -> None:
    text = notice.read_text(encoding="utf-8")
    if BEGIN in text:
        head, rest = text.split(BEGIN, 1)
        tail = rest.split(END + "\n", 1)[1] if END + "\n" in rest else ""
        text = head + section + tail
    else:
        marker = "Licence of the MediaPipe models"
        head, tail = text.split(marker, 1) if marker in text else (text, "")
        text = head + section + "\n" + (marker + tail if tail else "")
    notice.write_text(text, encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", type=Path, default=REPO / "models", help="models/ folder")
    ap.add_argument("--real", type=Path, default=REAL, help="folder of the real video and photos")
    # Percentile and entropy keep every activation of every input in memory (19 GB and
    # growing here for 244 inputs), so only the MinMax family is offered.
    ap.add_argument("--calibrate", choices=("minmax", "moving-average"), default="minmax",
                    help="activation ranges: the extremes over all inputs (default), or their "
                    "moving average (fewer outliers)")
    ap.add_argument("--ops", default="",
                    help="comma-separated op types to quantize (default: every op the quantizer "
                    "supports; e.g. Conv leaves the residual Adds, Resizes and pads float)")
    ap.add_argument("--min-sqnr", type=float, default=0.0,
                    help="a Conv whose own int8 error is under this SQNR (dB, on 8 of the "
                    "calibration inputs) stays float, and it quantizes again (default 0: off)")
    ap.add_argument("--out", type=Path, help="write here instead (an experiment: NOTICE kept)")
    args = ap.parse_args(argv)

    import onnx
    import onnxruntime
    from onnxruntime.quantization import (
        CalibrationMethod,
        QuantFormat,
        QuantType,
        quantize_static,
    )

    from dipd.perception.blazepose import LANDMARK_OUTPUTS
    from dipd.perception.models import cut_to_outputs, verify_model

    src = args.models / SOURCE
    verify_model(src, args.models / "NOTICE")
    data, _before, _after = cut_to_outputs(src, LANDMARK_OUTPUTS)
    model = onnx.load_model_from_string(data)
    fold_fp16_weights(model)
    excluded = head_convs(model)
    inputs = calibration_inputs(args.real)
    calib = hashlib.sha256()
    for t in inputs:
        calib.update(t.tobytes())
    name = model.graph.input[0].name
    with tempfile.TemporaryDirectory() as tmp:
        fp32 = Path(tmp) / "fp32.onnx"
        onnx.save(model, fp32)
        out = Path(tmp) / TARGET

        def quantize(exclude: list[str]) -> None:
            quantize_static(
                str(fp32), str(out), Reader(name, inputs),
                quant_format=QuantFormat.QDQ, per_channel=True, weight_type=QuantType.QInt8,
                activation_type=QuantType.QUInt8, calibrate_method=CalibrationMethod.MinMax,
                op_types_to_quantize=args.ops.split(",") if args.ops else None,
                nodes_to_exclude=exclude,
                extra_options={"CalibMovingAverage": args.calibrate == "moving-average"},
            )

        quantize(excluded)
        if args.min_sqnr > 0:  # keep float the layers that int8 hurts most, then again
            weak = weak_layers(fp32, out, name, inputs[:: max(1, len(inputs) // 8)],
                               args.min_sqnr)
            print(f"quantize: {len(weak)} layers under {args.min_sqnr} dB stay float")
            excluded += weak
            quantize(excluded)
        blob = out.read_bytes()
    digest = hashlib.sha256(blob).hexdigest()
    if args.out:
        args.out.write_bytes(blob)
        print(f"quantize: wrote {args.out} (sha256 {digest[:16]}…), NOTICE unchanged")
        return 0
    (args.models / TARGET).write_bytes(blob)
    versions = {"python": platform.python_version(), "onnxruntime": onnxruntime.__version__,
                "onnx": onnx.__version__, "numpy": np.__version__, "opencv": cv2.__version__}
    recipe = (f"calibration {args.calibrate}, ops {args.ops or 'all'}, "
              f"min SQNR {args.min_sqnr:g} dB")
    write_notice(args.models / "NOTICE",
                 notice_section(digest, calib.hexdigest(), len(inputs), versions, recipe))
    print(f"quantize: wrote {args.models / TARGET} ({len(blob) / 1e6:.1f} MB, sha256 "
          f"{digest[:16]}…) from {len(inputs)} calibration inputs; float heads: {excluded}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
