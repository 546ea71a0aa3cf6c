"""Which engine runs a trained network for inference (``--runtime``): torch, or OpenVINO on the CPU.

``auto`` is OpenVINO on the CPU (on a 2-core AMX CPU it runs the shipped ``cpu``-preset network in
about a third of torch's time, docs/yolopose.md#speed) and torch on a GPU. Training always runs torch.
Precision ``int8`` (a graph quantised by ``yolopose quantize``) runs on OpenVINO only.
torch is imported by the functions: the command line lists :data:`RUNTIMES` without loading it.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import torch

    from yolopose.models.model import YOLOPose

RUNTIMES = ("auto", "torch", "openvino")


def resolve_runtime(runtime: str, device: str | torch.device) -> str:
    """``auto``/``torch``/``openvino`` on ``device`` -> ``"torch"`` or ``"openvino"``; ``ValueError`` otherwise."""
    if runtime not in RUNTIMES:
        raise ValueError(f"runtime must be one of {RUNTIMES}, got {runtime!r}")
    import torch

    kind = torch.device(device).type
    if runtime == "auto":
        return "openvino" if kind == "cpu" else "torch"
    if runtime == "openvino" and kind != "cpu":
        raise ValueError(f"runtime openvino runs on the CPU only, not device {kind!r}; use runtime torch there")
    return runtime


def build_runtime(model: "YOLOPose", runtime: str = "auto", precision: str = "auto", num_threads: int | None = None,
                  checkpoint: str | os.PathLike | None = None):
    """``model`` itself for torch, else an :class:`~yolopose.engine.openvino_runtime.OpenVINOYOLOPose` of it.

    Either result goes to :func:`yolopose.models.inference.predict`; ``num_threads`` is OpenVINO's
    (torch's come from :func:`torch.set_num_threads`). ``precision`` ``int8`` needs the OpenVINO
    runtime and ``checkpoint``, the checkpoint ``model`` was loaded from (its int8 IR lies beside it).
    """
    from yolopose.precision import resolve_inference_precision

    resolved = resolve_runtime(runtime, next(model.parameters()).device)
    resolve_inference_precision(precision, resolved, next(model.parameters()).device)  # int8 on torch: refused
    if resolved == "torch":
        return model
    from yolopose.engine.openvino_runtime import OpenVINOYOLOPose

    return OpenVINOYOLOPose(model, precision=precision, num_threads=num_threads, checkpoint=checkpoint)
