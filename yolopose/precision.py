"""Numeric precision of forward passes: float32 or bfloat16 autocast (``--precision``).

``auto`` picks bfloat16 where the hardware runs it natively: CUDA GPUs with bf16 support, and
CPUs with a bf16 matrix engine (Intel AMX) or AVX-512 BF16, where oneDNN's bf16 convolutions
and matmuls run several times faster than float32. Elsewhere ``auto`` is float32. Autocast
covers the backbone and the transformer; the heads, RotEst and the losses run in float32
(:class:`yolopose.models.model.YOLOPose` leaves autocast around them).

Inference (``yolopose eval``, the ycb-grasp ``yolopose`` estimators) also takes ``int8``
(:data:`INFERENCE_PRECISIONS`): the post-training quantised graph that ``yolopose quantize``
writes beside a checkpoint, run by the OpenVINO runtime only
(:mod:`yolopose.engine.int8`). Training and torch inference refuse it.

torch is imported by the functions that need it: the command line lists :data:`PRECISIONS`
(``--help``) without loading it.
"""

from __future__ import annotations

import contextlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import torch

PRECISIONS = ("auto", "fp32", "bf16")
INT8 = "int8"
#: ``--precision`` of inference: :data:`PRECISIONS` and, on the OpenVINO runtime, :data:`INT8`.
INFERENCE_PRECISIONS = (*PRECISIONS, INT8)
_INT8_ONLY_OPENVINO = ("precision int8 is inference on the OpenVINO runtime only (runtime openvino, or auto on the "
                       "CPU), from the int8 IR that `yolopose quantize` writes beside the checkpoint; torch trains "
                       "and runs in fp32 or bf16")


def cpu_has_bf16() -> bool:
    """True when this CPU has native bfloat16 arithmetic (AMX tiles or AVX-512 BF16)."""
    import torch

    return bool(torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported())


def resolve_precision(precision: str, device: str | torch.device) -> str:
    """``auto``/``fp32``/``bf16`` on ``device`` -> ``"fp32"`` or ``"bf16"``; ``ValueError`` otherwise."""
    if precision == INT8:
        raise ValueError(_INT8_ONLY_OPENVINO)
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    if precision != "auto":
        return precision
    import torch

    kind = torch.device(device).type
    if kind == "cuda":
        return "bf16" if torch.cuda.is_bf16_supported() else "fp32"
    return "bf16" if kind == "cpu" and cpu_has_bf16() else "fp32"


def resolve_inference_precision(precision: str, runtime: str, device: str | torch.device) -> str:
    """An inference ``precision`` on a resolved ``runtime`` (``"torch"``/``"openvino"``) -> ``"fp32"``,
    ``"bf16"`` or ``"int8"``; ``ValueError`` for int8 on torch or an unknown name."""
    if precision == INT8:
        if runtime != "openvino":
            raise ValueError(f"{_INT8_ONLY_OPENVINO}; got runtime {runtime!r}")
        return INT8
    return resolve_precision(precision, device)


def autocast(precision: str, device: str | torch.device) -> contextlib.AbstractContextManager:
    """Autocast context for a resolved ``precision`` (``"fp32"`` -> no autocast) on ``device``."""
    import torch

    kind = torch.device(device).type
    return torch.autocast(kind, dtype=torch.bfloat16, enabled=resolve_precision(precision, device) == "bf16")
