"""YOLOPose checkpoints: ``<name>.safetensors`` (weights) + ``<name>.json`` (everything else).

The JSON holds the format tag and version, the model config, the class names in obj_id order,
the hash of the object models the network was trained for, the sha256 of the weights file,
the storage dtype and free-form metadata (epochs, metrics ...). Nothing is ever unpickled.

``path`` everywhere is either a directory (files ``<dir>/yolopose.*``), a prefix
(``runs/best`` -> ``runs/best.safetensors`` + ``runs/best.json``) or either file's path.
Every problem raises :class:`CheckpointError` naming the file and what is wrong.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load as load_safetensors
from safetensors.torch import save as save_safetensors

from yolopose.config import YOLOPoseConfig
from yolopose.models.model import YOLOPose

FORMAT = "yolopose-checkpoint"
FORMAT_VERSION = 1
DEFAULT_NAME = "yolopose"
DTYPES = {"float32": torch.float32, "float16": torch.float16}


class CheckpointError(ValueError):
    """A checkpoint file is missing, corrupt or does not fit the model it describes."""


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


def checkpoint_paths(path: str | os.PathLike) -> tuple[Path, Path]:
    """Resolve a directory, prefix or file path to (``.safetensors`` path, ``.json`` path)."""
    p = Path(path)
    if p.is_dir():
        p = p / DEFAULT_NAME
    elif p.suffix in (".safetensors", ".json"):
        p = p.with_suffix("")
    return Path(f"{p}.safetensors"), Path(f"{p}.json")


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
    weights_path, json_path = checkpoint_paths(path)
    if config.to_dict() != model.config.to_dict():
        raise CheckpointError(f"{json_path}: the config passed to save() differs from model.config")
    if len(class_names) != config.num_classes or not all(isinstance(n, str) for n in class_names):
        raise CheckpointError(f"{json_path}: class_names must be {config.num_classes} strings in obj_id order, got {list(class_names)}")
    if not isinstance(models_hash, str) or not models_hash:
        raise CheckpointError(f"{json_path}: models_hash must be a non-empty string, got {models_hash!r}")
    dtype = "float16" if fp16 else "float32"
    tensors = {
        k: (v.to(DTYPES[dtype]) if v.is_floating_point() else v).detach().cpu().contiguous()
        for k, v in model.state_dict().items()
    }
    blob = save_safetensors(tensors, metadata={"format": FORMAT, "format_version": str(FORMAT_VERSION)})
    header = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "weights_sha256": hashlib.sha256(blob).hexdigest(),
        "dtype": dtype,
        "config": config.to_dict(),
        "class_names": list(class_names),
        "models_hash": models_hash,
        "metadata": metadata or {},
    }
    try:
        text = json.dumps(header, indent=2)
    except TypeError as err:
        raise CheckpointError(f"{json_path}: metadata is not JSON-serialisable: {err}") from err
    weights_path.parent.mkdir(parents=True, exist_ok=True)
    _write_atomic(weights_path, blob)
    _write_atomic(json_path, text.encode())
    return weights_path, json_path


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
    """Read a checkpoint written by :func:`save` into a new :class:`YOLOPose` in eval mode."""
    weights_path, json_path = checkpoint_paths(path)
    header = _read_header(json_path)
    config = _parse_config(header, json_path)
    class_names = _field(header, "class_names", list, json_path)
    if len(class_names) != config.num_classes or not all(isinstance(n, str) for n in class_names):
        raise CheckpointError(f"{json_path}: 'class_names' must be {config.num_classes} strings, got {class_names}")
    tensors = _read_weights(weights_path, header)
    model = YOLOPose(config, class_names)
    _check_state(weights_path, tensors, model.state_dict(), DTYPES[header["dtype"]])
    model.load_state_dict(tensors)
    return Checkpoint(
        model=model.to(device).eval(),
        config=config,
        class_names=tuple(class_names),
        models_hash=header["models_hash"],
        metadata=header["metadata"],
        weights_path=weights_path,
        json_path=json_path,
    )


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _field(header: dict, key: str, kind: type, json_path: Path):
    if key not in header:
        raise CheckpointError(f"{json_path}: required field {key!r} is missing")
    if not isinstance(header[key], kind):
        raise CheckpointError(f"{json_path}: field {key!r} must be a {kind.__name__}, got {type(header[key]).__name__}")
    return header[key]


def _read_header(json_path: Path) -> dict:
    if not json_path.is_file():
        raise CheckpointError(f"{json_path}: checkpoint metadata file does not exist (a checkpoint is a .safetensors + .json pair)")
    try:
        header = json.loads(json_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise CheckpointError(f"{json_path}: not valid JSON: {err}") from err
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise CheckpointError(f"{json_path}: not a YOLOPose checkpoint (field 'format' must be {FORMAT!r})")
    version = _field(header, "format_version", int, json_path)
    if version != FORMAT_VERSION:
        raise CheckpointError(f"{json_path}: format_version {version} is not supported (this code reads {FORMAT_VERSION})")
    for key, kind in (("weights_sha256", str), ("dtype", str), ("models_hash", str), ("metadata", dict)):
        _field(header, key, kind, json_path)
    if header["dtype"] not in DTYPES:
        raise CheckpointError(f"{json_path}: dtype must be one of {sorted(DTYPES)}, got {header['dtype']!r}")
    return header


def _parse_config(header: dict, json_path: Path) -> YOLOPoseConfig:
    try:
        return YOLOPoseConfig.from_dict(_field(header, "config", dict, json_path))
    except (TypeError, ValueError) as err:
        raise CheckpointError(f"{json_path}: bad 'config': {err}") from err


def _read_weights(weights_path: Path, header: dict) -> dict[str, torch.Tensor]:
    if not weights_path.is_file():
        raise CheckpointError(f"{weights_path}: checkpoint weights file does not exist")
    blob = weights_path.read_bytes()
    try:
        tensors = load_safetensors(blob)
    except SafetensorError as err:
        raise CheckpointError(f"{weights_path}: corrupt or truncated safetensors file ({len(blob)} bytes): {err}") from err
    if hashlib.sha256(blob).hexdigest() != header["weights_sha256"]:
        raise CheckpointError(f"{weights_path}: sha256 does not match 'weights_sha256' of the .json: the file was modified or belongs to another checkpoint")
    return tensors


def _check_state(weights_path: Path, tensors: dict, expected: dict, dtype: torch.dtype) -> None:
    missing, unexpected = sorted(set(expected) - set(tensors)), sorted(set(tensors) - set(expected))
    if missing:
        raise CheckpointError(f"{weights_path}: {len(missing)} missing tensor(s) for this config, e.g. {missing[:5]}")
    if unexpected:
        raise CheckpointError(f"{weights_path}: {len(unexpected)} unexpected tensor(s) for this config, e.g. {unexpected[:5]}")
    wrong = [f"{k}: {tuple(tensors[k].shape)} != {tuple(v.shape)}" for k, v in expected.items() if tensors[k].shape != v.shape]
    if wrong:
        raise CheckpointError(f"{weights_path}: {len(wrong)} tensor(s) have the wrong shape (file != config), e.g. {wrong[:5]}")
    bad_dtype = [k for k, v in tensors.items() if v.is_floating_point() and v.dtype != dtype]
    if bad_dtype:
        raise CheckpointError(f"{weights_path}: tensors {bad_dtype[:5]} are not {dtype} as the .json says")
