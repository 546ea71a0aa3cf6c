"""ONNX export of the YOLOPose network and inference with onnxruntime.

The graph takes ``images`` (B, 3, H, W) float32, ImageNet-normalised, at the fixed H, W of the
export (default ``config.image_size``; the batch size is dynamic), and returns the five final
outputs of :class:`yolopose.models.model.YOLOPose` without the auxiliary decoder layers, in the
order of :data:`yolopose.models.model.OUTPUT_KEYS`. Uses the TorchScript-based exporter
(``dynamo=False``), which needs no extra package.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch
from torch import nn

from yolopose.models.model import OUTPUT_KEYS, YOLOPose

MIN_OPSET = 17


class _Outputs(nn.Module):
    """Wraps YOLOPose to return the tuple of final outputs (no aux) that ONNX needs."""

    def __init__(self, model: YOLOPose):
        super().__init__()
        self.model = model

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, ...]:
        out = self.model(images)
        return tuple(out[k] for k in OUTPUT_KEYS)


def export_onnx(model: YOLOPose, path: str | os.PathLike, image_hw: tuple[int, int] | None = None, opset: int = MIN_OPSET) -> Path:
    """Export ``model`` (traced in eval mode, float32) to ``path`` with input size ``image_hw``; returns the path."""
    if opset < MIN_OPSET:
        raise ValueError(f"opset must be >= {MIN_OPSET}, got {opset}")
    h, w = image_hw or model.config.image_size
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    was_training = model.training
    wrapper = _Outputs(model).eval()
    dummy = torch.zeros(1, 3, h, w, device=next(model.parameters()).device)
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", category=DeprecationWarning, module=r"torch\.onnx")
            torch.onnx.export(
                wrapper,
                (dummy,),
                str(path),
                dynamo=False,
                opset_version=opset,
                input_names=["images"],
                output_names=list(OUTPUT_KEYS),
                dynamic_axes={"images": {0: "batch"}, **{k: {0: "batch"} for k in OUTPUT_KEYS}},
            )
    finally:
        model.train(was_training)
    return path


class OnnxYOLOPose:
    """onnxruntime session of an exported YOLOPose: (B, 3, H, W) float32 array -> dict of output arrays."""

    def __init__(self, path: str | os.PathLike, num_threads: int | None = None):
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"ONNX model {path} does not exist; "
                                    "create it with yolopose.engine.export.export_onnx")
        options = ort.SessionOptions()
        if num_threads is not None:
            options.intra_op_num_threads = num_threads
            options.inter_op_num_threads = 1
        self.session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        self.input_hw = tuple(self.session.get_inputs()[0].shape[2:])

    def __call__(self, images: np.ndarray) -> dict[str, np.ndarray]:
        if images.dtype != np.float32 or images.ndim != 4 or tuple(images.shape[1:]) != (3, *self.input_hw):
            raise ValueError(f"images must be float32 (B, 3, {self.input_hw[0]}, {self.input_hw[1]}), got {images.dtype} {images.shape}")
        return dict(zip(OUTPUT_KEYS, self.session.run(list(OUTPUT_KEYS), {"images": images})))
