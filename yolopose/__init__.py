"""YOLOPose: Transformer-based multi-object 6D pose estimation (Amini, Periyasamy, Behnke 2022).

Public API (explicit; ONNX export lives in :mod:`yolopose.export` so that importing the package
does not load onnxruntime)::

    from yolopose import YOLOPose, get_config
    model = YOLOPose.from_pretrained("runs/best")        # .safetensors + .json checkpoint
    detections = model.predict(rgb_uint8, K, score_threshold=0.5)

Unless ``OMP_WAIT_POLICY`` is set, importing the package sets it to ``PASSIVE`` (before torch
loads OpenMP): idle OpenMP threads then sleep instead of spinning, which on a shared machine
(a simulator in the same process, a second process) otherwise slows a forward pass many times.
"""

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from yolopose.checkpoint import CheckpointError  # noqa: E402
from yolopose.checkpoint import load as load_checkpoint
from yolopose.checkpoint import save as save_checkpoint
from yolopose.config import LossConfig, YOLOPoseConfig, get_config
from yolopose.inference import Detection
from yolopose.model import OUTPUT_KEYS, YOLOPose
from yolopose.rotest import matrix_to_rotation_6d, rotation_6d_to_matrix

__all__ = [
    "CheckpointError",
    "Detection",
    "LossConfig",
    "OUTPUT_KEYS",
    "YOLOPose",
    "YOLOPoseConfig",
    "get_config",
    "load_checkpoint",
    "matrix_to_rotation_6d",
    "rotation_6d_to_matrix",
    "save_checkpoint",
]
