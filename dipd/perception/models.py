"""Loading ONNX models: where they live, that they are the files we shipped, how they run.

Every model file is checked against the sha256 recorded in ``models/NOTICE`` before it is
loaded, so a truncated copy or a wrong file on the vehicle fails loudly at start-up instead of
producing plausible garbage in the water.  Sessions get their execution providers from the
configuration, falling back to the CPU with a log line, each with the options
``pose.runtime.tensorrt`` / ``pose.runtime.cuda`` give it, and one warm-up inference so the
first real frame is not the slow one (with TensorRT, that is where the engine is built, or read
from its cache).

A caller may name the outputs it reads (``keep``): the graph is then cut, in memory, to what
those outputs need before onnxruntime sees it, so a network's unread heads (the landmark model's
256×256 person segmentation is half its time) are never computed.  A caller may also say how
the network's float input is made from pixels (``pixels``): the session then takes the uint8
BGR crop, the conversion folded into the graph (:mod:`dipd.perception.pixel_input`).  The file
on disk, and so its hash, stays the converted MediaPipe model.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import re
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dipd.config import RuntimeConfig
from dipd.errors import ModelError
from dipd.perception.pixel_input import PixelScaling, data_inputs, take_bgr8

log = logging.getLogger(__name__)

# An output the caller reads: a description for errors, and a test of its shape.
OutputSpec = tuple[str, Callable[[tuple[object, ...]], bool]]

# The input types a session is fed with (onnxruntime's names → numpy's).
INPUT_TYPES = {"tensor(uint8)": np.uint8, "tensor(float)": np.float32,
               "tensor(float16)": np.float16}
NOTICE_LINE = re.compile(r"^sha256 ([0-9a-f]{64})  (\S+\.onnx)\s*$")


def default_models_dir() -> Path:
    """The bundled models: the source checkout's ``models/``, else the installed data files."""
    candidates = [
        Path(__file__).resolve().parents[2] / "models",
        Path(sys.prefix) / "share" / "dipd" / "models",
    ]
    for c in candidates:
        if (c / "NOTICE").is_file():
            return c
    return candidates[0]


def resolve_models_dir(configured: str) -> Path:
    return Path(configured).expanduser() if configured else default_models_dir()


def model_file(name: str, precision: str) -> str:
    """The file of model ``name`` at ``precision``: int8 lives beside it as ``<stem>.int8.onnx``."""
    if precision == "fp32":
        return name
    stem = name[: -len(".onnx")] if name.endswith(".onnx") else name
    return f"{stem}.{precision}.onnx"


def read_notice_hashes(notice: Path) -> dict[str, str]:
    """``{file name: sha256}`` from the NOTICE lines ``sha256 <hex>  <name>.onnx``."""
    try:
        text = notice.read_text(encoding="utf-8")
    except OSError as exc:
        reason = exc.strerror or exc
        raise ModelError(f"{notice}: cannot read the model NOTICE ({reason})") from None
    hashes = {}
    for line in text.splitlines():
        m = NOTICE_LINE.match(line)
        if m:
            hashes[m.group(2)] = m.group(1)
    if not hashes:
        raise ModelError(f"{notice}: no 'sha256 <hex>  <file>.onnx' lines found")
    return hashes


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def verify_model(path: Path, notice: Path) -> None:
    """Raise :class:`ModelError` unless ``path`` has the hash NOTICE records for it."""
    if not path.is_file():
        raise ModelError(f"{path}: model file not found")
    expected = read_notice_hashes(notice).get(path.name)
    if expected is None:
        raise ModelError(f"{path}: no sha256 recorded for {path.name} in {notice}")
    try:
        actual = sha256_file(path)
    except OSError as exc:
        raise ModelError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if actual != expected:
        raise ModelError(
            f"{path}: sha256 {actual[:16]}… does not match {expected[:16]}… recorded in {notice} "
            "(corrupt or replaced model; regenerate it with tools/export_models.py)"
        )


def choose_providers(wanted: Sequence[str], available: Sequence[str]) -> list[str]:
    """The configured providers that this onnxruntime offers, CPU always last."""
    chosen = []
    for p in wanted:
        if p in available:
            if p not in chosen:
                chosen.append(p)
        else:
            log.warning("execution provider %s is not available here (have: %s); skipping it",
                        p, ", ".join(available))
    if "CPUExecutionProvider" not in chosen:
        if wanted and "CPUExecutionProvider" not in wanted:
            log.info("falling back to CPUExecutionProvider after %s", ", ".join(chosen) or "none")
        chosen.append("CPUExecutionProvider")
    return chosen


def _option_text(value: object) -> str:
    return ("True" if value else "False") if isinstance(value, bool) else str(value)


def provider_options(runtime: RuntimeConfig) -> dict[str, dict[str, str]]:
    """onnxruntime's options per provider, from the config: empty and zero values left out.

    Left out rather than passed as "" or 0, so onnxruntime keeps its own default for them.
    """
    out = {}
    for name, opts in (("TensorrtExecutionProvider", runtime.tensorrt),
                       ("CUDAExecutionProvider", runtime.cuda)):
        values = {f.name: getattr(opts, f.name) for f in dataclasses.fields(opts)}
        out[name] = {k: _option_text(v) for k, v in values.items()
                     if v not in ("", 0) or isinstance(v, bool) or k == "device_id"}
    return out


def _session_providers(chosen: Sequence[str], runtime: RuntimeConfig) -> list[Any]:
    """``chosen`` as onnxruntime takes it: ``(name, options)`` where options are configured."""
    options = provider_options(runtime)
    cache = runtime.tensorrt.trt_engine_cache_path
    if "TensorrtExecutionProvider" in chosen and runtime.tensorrt.trt_engine_cache_enable:
        try:
            Path(cache).mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ModelError(f"pose.runtime.tensorrt.trt_engine_cache_path {cache}: cannot "
                             f"create ({exc.strerror or exc})") from None
    return [(p, options[p]) if p in options else p for p in chosen]


def _shape(value_info: Any) -> tuple[object, ...]:
    """An ONNX ValueInfo's shape as onnxruntime reports it (ints, names for free dimensions)."""
    dims = value_info.type.tensor_type.shape.dim
    return tuple(d.dim_value if d.HasField("dim_value") else (d.dim_param or None) for d in dims)


def pick_output(path: Path, outputs: Sequence[tuple[str, tuple[object, ...]]],
                spec: OutputSpec) -> int:
    """Index of the single output whose shape satisfies the spec's test, else a ModelError."""
    shape_test, predicate = spec
    hits = [i for i, (_n, s) in enumerate(outputs) if predicate(s)]
    if len(hits) != 1:
        raise ModelError(
            f"{path}: expected one output with {shape_test}, found "
            f"{[outputs[i] for i in hits] or 'none'} among {list(outputs)}"
        )
    return hits[0]


def load_proto(path: Path) -> Any:
    """The onnx ModelProto at ``path``, else a ModelError naming the file."""
    import onnx

    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ModelError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        return onnx.load_model_from_string(data)
    except Exception as exc:  # onnx raises protobuf's DecodeError and its own types
        raise ModelError(f"{path}: onnx cannot load it: not an ONNX model ({exc})") from None


def cut_proto(proto: Any, path: Path, keep: Sequence[OutputSpec]) -> Any:
    """``proto`` cut to the outputs ``keep`` names, in ``keep``'s order: every node and weight
    that only an unkept output needs is gone (``proto`` itself when nothing is cut)."""
    import onnx.utils

    graph = proto.graph
    outputs = [(o.name, _shape(o)) for o in graph.output]
    names = [outputs[pick_output(path, outputs, spec)][0] for spec in keep]
    if names == [n for n, _s in outputs]:
        return proto
    inputs = [i.name for i in data_inputs(graph)]
    return onnx.utils.Extractor(proto).extract_model(inputs, names)


def cut_to_outputs(path: Path, keep: Sequence[OutputSpec]) -> tuple[bytes, int, int]:
    """The model at ``path`` cut by :func:`cut_proto`, as bytes for onnxruntime.

    Returns (model bytes, nodes before, nodes after).
    """
    proto = load_proto(path)
    cut = cut_proto(proto, path, keep)
    return cut.SerializeToString(), len(proto.graph.node), len(cut.graph.node)


class OnnxModel:
    """One onnxruntime session with its input name and outputs identified by shape.

    ``keep``: the outputs the caller reads, in the order it wants them; the graph is cut to
    them at load (see the module's docstring).  ``None`` loads every output.  ``pixels``: the
    network's float RGB input is ``pixel·scale + offset``; the session then takes the uint8
    BGR crop instead (:mod:`dipd.perception.pixel_input`).  ``full``: the file :meth:`uncut`
    opens (default ``path``; an int8 model, built already cut, names its fp32 source).
    """

    def __init__(self, path: Path, runtime: RuntimeConfig, notice: Path | None = None,
                 *, keep: Sequence[OutputSpec] | None = None, pixels: PixelScaling | None = None,
                 full: Path | None = None) -> None:
        import onnxruntime as ort  # imported here: `dipd --help` should not pay for it

        self.path = path
        self.nodes: tuple[int, int] | None = None  # (in the file, after the cut) when cut
        self._load_args = (runtime, notice)
        self._pixels = pixels
        self._full = full or path  # the file with every output (an int8 file's fp32 source)
        self._uncut: OnnxModel | None = None
        if runtime.verify_hashes:
            verify_model(path, notice or path.parent / "NOTICE")
        elif not path.is_file():
            raise ModelError(f"{path}: model file not found")
        so = ort.SessionOptions()
        so.intra_op_num_threads = runtime.intra_op_threads
        so.inter_op_num_threads = runtime.inter_op_threads
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        # Two sessions share two cores: spinning threads would steal the other's time.
        so.add_session_config_entry("session.intra_op.allow_spinning", "0")
        so.add_session_config_entry("session.inter_op.allow_spinning", "0")
        so.log_severity_level = 3
        providers = choose_providers(runtime.providers, ort.get_available_providers())
        self.warm_up_ms: float | None = None
        model: str | bytes = str(path)
        if keep is not None or pixels is not None:
            proto = load_proto(path)
            if keep is not None:
                before = len(proto.graph.node)
                proto = cut_proto(proto, path, keep)
                self.nodes = (before, len(proto.graph.node))
            if pixels is not None:
                take_bgr8(proto, path, pixels)
            model = proto.SerializeToString()
        try:
            self.session = ort.InferenceSession(model, sess_options=so,
                                                providers=_session_providers(providers, runtime))
        except Exception as exc:  # onnxruntime raises its own, unexported exception types
            raise ModelError(f"{path}: onnxruntime cannot load it: {exc}") from None
        self.providers = self.session.get_providers()
        if self.providers and providers and self.providers[0] != providers[0]:
            # Listed by onnxruntime but failed to start (e.g. CUDA libraries missing).
            log.warning("%s: %s did not start; running on %s", path.name, providers[0],
                        ", ".join(self.providers))
        inp = self.session.get_inputs()[0]
        self.input_name = inp.name
        self.input_shape = tuple(d if isinstance(d, int) else 1 for d in inp.shape)
        if inp.type not in INPUT_TYPES:
            raise ModelError(f"{path}: input {inp.name!r} of type {inp.type}, expected one of "
                             f"{', '.join(INPUT_TYPES)}")
        self.input_dtype = np.dtype(INPUT_TYPES[inp.type])
        self.outputs = [(o.name, tuple(o.shape)) for o in self.session.get_outputs()]
        cut = ""
        if self.nodes and self.nodes[1] < self.nodes[0]:
            cut = f" (cut to {len(self.outputs)} outputs, {self.nodes[1]} of {self.nodes[0]} nodes)"
        elif self.nodes:
            cut = f" (all {len(self.outputs)} outputs read)"
        log.info("loaded %s on %s%s", path.name, ", ".join(self.providers), cut)

    def output_index(
        self, shape_test: str, predicate: Callable[[tuple[object, ...]], bool]
    ) -> int:
        """Index of the single output whose shape satisfies ``predicate``."""
        return pick_output(self.path, self.outputs, (shape_test, predicate))

    def uncut(self) -> OnnxModel:
        """The model with every output (its own session, opened on first use, then kept).

        For the tools that read what the daemon's session no longer computes (the eval reads
        the landmark model's person segmentation).
        """
        if self._full == self.path and (self.nodes is None or self.nodes[0] == self.nodes[1]):
            return self
        if self._uncut is None:
            self._uncut = OnnxModel(self._full, *self._load_args, pixels=self._pixels)
        return self._uncut

    def run(self, tensor: np.ndarray) -> list[np.ndarray]:
        return self.session.run(None, {self.input_name: tensor})

    def warm_up(self) -> float:
        """One inference on zeros; returns (and keeps) how long it took, in ms."""
        t0 = time.perf_counter()
        self.run(np.zeros(self.input_shape, dtype=self.input_dtype))
        self.warm_up_ms = (time.perf_counter() - t0) * 1e3
        return self.warm_up_ms
