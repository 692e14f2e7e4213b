"""``pose.runtime``: how onnxruntime runs the models, with its providers' own options.

The TensorRT and CUDA options exist only inside it (docs/jetson.md), so the three are one module.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from dipd.config.base import setting


@dataclass(frozen=True)
class TensorrtOptions:
    """TensorrtExecutionProvider options, under onnxruntime's own names (docs/jetson.md)."""

    device_id: int = setting(0, "GPU index", min=0, max=15)
    trt_fp16_enable: bool = setting(
        False, "let TensorRT run layers in fp16 (faster on a Jetson; check accuracy with dipd "
        "eval)"
    )
    trt_engine_cache_enable: bool = setting(
        False, "keep built TensorRT engines on disk, so they are built once, not at every start"
    )
    trt_engine_cache_path: str = setting(
        "", "folder for the engine cache, writable by the service (e.g. "
        "/var/lib/dipd/trt-cache); required when trt_engine_cache_enable is true"
    )
    trt_max_workspace_size: int = setting(
        0, "bytes TensorRT may use to build an engine (0 = onnxruntime's default)", min=0,
        max=64 * 1024**3,
    )


@dataclass(frozen=True)
class CudaOptions:
    """CUDAExecutionProvider options, under onnxruntime's own names."""

    device_id: int = setting(0, "GPU index", min=0, max=15)
    cudnn_conv_algo_search: Literal["EXHAUSTIVE", "HEURISTIC", "DEFAULT"] = setting(
        "EXHAUSTIVE", "how cuDNN picks convolution algorithms: EXHAUSTIVE (onnxruntime's "
        "default: fastest inference, slowest start), HEURISTIC or DEFAULT",
    )
    gpu_mem_limit: int = setting(0, "bytes of GPU memory onnxruntime's arena may take (0 = no "
                                 "limit)", min=0, max=64 * 1024**3)


@dataclass(frozen=True)
class RuntimeConfig:
    """How onnxruntime runs the models."""

    providers: tuple[str, ...] = setting(
        ("CPUExecutionProvider",),
        "execution providers in order of preference (e.g. TensorrtExecutionProvider, "
        "CUDAExecutionProvider, CPUExecutionProvider); unavailable ones are skipped with a log "
        "line and CPU is always the last resort",
    )
    intra_op_threads: int = setting(
        2, "threads inside one operator (0 = onnxruntime's choice)", min=0
    )
    inter_op_threads: int = setting(1, "threads across operators", min=1)
    verify_hashes: bool = setting(True, "check each model's sha256 against models/NOTICE at load")
    precision: Literal["fp32", "int8"] = setting(
        "fp32",
        "landmark network weights and activations: fp32 (MediaPipe's model) or int8 (its "
        "<name>.int8.onnx beside it, built by make models-int8; docs/eval.md has its parity)",
    )
    tensorrt: TensorrtOptions = field(
        default_factory=TensorrtOptions,
        metadata={"doc": "options for TensorrtExecutionProvider, when it is in providers"},
    )
    cuda: CudaOptions = field(
        default_factory=CudaOptions,
        metadata={"doc": "options for CUDAExecutionProvider, when it is in providers"},
    )
