"""YOLOPose: Transformer-based multi-object 6D pose estimation (Amini, Periyasamy, Behnke 2022).

Public API (explicit; ONNX export lives in :mod:`yolopose.engine.export` so that importing the package
does not load onnxruntime)::

    from yolopose import YOLOPose, get_config
    model = YOLOPose.from_pretrained("runs/best")        # .safetensors + .json checkpoint, or a run folder
    detections = model.predict(rgb_uint8, K)             # score_threshold: DEFAULT_SCORE_THRESHOLD

Layout, each layer importing only those before it (tests/test_yolopose_layering.py): the shared
base (:mod:`yolopose.config`, :mod:`~yolopose.precision`, :mod:`~yolopose.paths`, image input
:mod:`~yolopose.imaging`, box and translation codings :mod:`~yolopose.box_ops` and
:mod:`~yolopose.pose_coding`, the checkpoint files :mod:`~yolopose.checkpoint_format`, the
torch-free :mod:`yolopose.geometry`: keypoints, metrics, EPnP); :mod:`yolopose.models` (the
network and its inference); :mod:`yolopose.losses` (matcher, criterion) and :mod:`yolopose.data`
(BOP reader, YCB-V catalogue, dataset and targets); :mod:`yolopose.engine` (training,
evaluation, checkpoints, export) and :mod:`yolopose.cli`.

OpenMP's wait policy is left as it is: libgomp's default (idle threads spin briefly, then
sleep) trains 1.4x faster than ``PASSIVE`` on a 2-core CPU (measured; docs/training.md). The
closed loop, where MuJoCo and evaluation workers share the cores, sets ``PASSIVE`` when
``ycb_grasp`` is imported, and the estimators run on OpenVINO's threads there by default.
"""

# Lazy public API (PEP 562): ``import yolopose.paths`` or ``yolopose.geometry.metrics`` does not load torch.
_EXPORTS = {
    "CheckpointError": ("yolopose.checkpoint_format", "CheckpointError"),
    "DEFAULT_SCORE_THRESHOLD": ("yolopose.models.inference", "DEFAULT_SCORE_THRESHOLD"),
    "Detection": ("yolopose.models.inference", "Detection"),
    "LossConfig": ("yolopose.config", "LossConfig"),
    "OUTPUT_KEYS": ("yolopose.models.model", "OUTPUT_KEYS"),
    "YOLOPose": ("yolopose.models.model", "YOLOPose"),
    "YOLOPoseConfig": ("yolopose.config", "YOLOPoseConfig"),
    "get_config": ("yolopose.config", "get_config"),
    "load_checkpoint": ("yolopose.engine.checkpoint", "load"),
    "matrix_to_rotation_6d": ("yolopose.models.rotest", "matrix_to_rotation_6d"),
    "resolve_checkpoint": ("yolopose.checkpoint_format", "resolve_checkpoint"),
    "rotation_6d_to_matrix": ("yolopose.models.rotest", "rotation_6d_to_matrix"),
    "save_checkpoint": ("yolopose.engine.checkpoint", "save"),
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'yolopose' has no attribute {name!r}")
    import importlib

    module, attr = _EXPORTS[name]
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
