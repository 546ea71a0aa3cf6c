"""Saving, loading and converting YOLOPose networks as checkpoints.

The files (``<name>.safetensors`` + ``<name>.json``) and the paths that name a checkpoint (either
file, their prefix, a checkpoint folder, a training run folder) are those of
:mod:`yolopose.checkpoint_format`; this module adds the network: :func:`load` returns a
:class:`~yolopose.models.model.YOLOPose` with its metadata, :func:`save` writes one,
:func:`convert` copies one for release. Every problem raises :class:`CheckpointError` naming the
file and what is wrong.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import torch

from yolopose.checkpoint_format import (CheckpointError, CheckpointNotFoundError, checkpoint_paths, read_checkpoint,
                                        resolve_checkpoint, write_checkpoint)
from yolopose.config import YOLOPoseConfig
from yolopose.models.inference import DEFAULT_SCORE_THRESHOLD
from yolopose.models.model import YOLOPose

__all__ = ["SCORE_THRESHOLD_KEY", "Checkpoint", "CheckpointError", "CheckpointNotFoundError", "checkpoint_paths",
           "convert", "load", "resolve_checkpoint", "save"]

#: Metadata key of a checkpoint's calibrated detection threshold (``yolopose convert --score-threshold``).
SCORE_THRESHOLD_KEY = "score_threshold"


@dataclass
class Checkpoint:
    """What :func:`load` returns: the model (eval mode, on the requested device) and its metadata."""

    model: YOLOPose
    config: YOLOPoseConfig
    class_names: tuple[str, ...]
    models_hash: str
    metadata: dict
    weights_path: Path
    json_path: Path

    @property
    def score_threshold(self) -> float:
        """The detection threshold calibrated for this checkpoint (metadata ``score_threshold``), else
        :data:`~yolopose.models.inference.DEFAULT_SCORE_THRESHOLD`."""
        value = self.metadata.get(SCORE_THRESHOLD_KEY, DEFAULT_SCORE_THRESHOLD)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value < 1.0:
            raise CheckpointError(f"{self.json_path}: metadata {SCORE_THRESHOLD_KEY!r} must be a number in [0, 1), "
                                  f"got {value!r}")
        return float(value)


def save(path: str | os.PathLike, model: YOLOPose, config: YOLOPoseConfig, class_names: list[str] | tuple[str, ...],
         models_hash: str, metadata: dict | None = None, fp16: bool = False) -> tuple[Path, Path]:
    """Write ``model`` to ``<name>.safetensors`` + ``<name>.json``; returns both paths.

    Args:
        config: the model's config (must equal ``model.config``).
        class_names: object names in obj_id order (``len == config.num_classes``).
        models_hash: hash identifying the object models (meshes) the network was trained for.
        metadata: JSON-serialisable extra information.
        fp16: store floating-point tensors as float16 (half the size; loading restores float32).
    """
    if config.to_dict() != model.config.to_dict():
        raise CheckpointError(f"{checkpoint_paths(path)[1]}: the config passed to save() differs from model.config")
    return write_checkpoint(path, model.state_dict(), config, class_names, models_hash, metadata, fp16)


def convert(source: str | os.PathLike, dest: str | os.PathLike, fp16: bool = True,
            metadata: dict | None = None) -> tuple[Path, Path]:
    """Copy checkpoint ``source`` (e.g. a training run's ``checkpoints/iter_N``) to ``dest`` for release.

    The weights are stored as float16 with ``fp16`` (half the size); the metadata is the
    source's, updated with ``metadata`` and ``{"converted_from": str(source)}``.
    """
    ckpt = load(source)
    meta = {**ckpt.metadata, **(metadata or {}), "converted_from": str(source)}
    return save(dest, ckpt.model, ckpt.config, ckpt.class_names, ckpt.models_hash, meta, fp16=fp16)


def load(path: str | os.PathLike, device: str | torch.device = "cpu") -> Checkpoint:
    """Read a checkpoint written by :func:`save` into a new :class:`YOLOPose` in eval mode.

    ``path``: either file, their prefix, a checkpoint folder or a training run folder (its newest
    checkpoint); see :func:`~yolopose.checkpoint_format.resolve_checkpoint`.
    """
    stored = read_checkpoint(path)
    return Checkpoint(
        model=stored.build(YOLOPose, device),
        config=stored.config,
        class_names=stored.class_names,
        models_hash=stored.models_hash,
        metadata=stored.metadata,
        weights_path=stored.weights_path,
        json_path=stored.json_path,
    )
