"""YOLOPose checkpoints on disk, and finding the checkpoint that a path names.

A checkpoint is ``<name>.safetensors`` (weights) + ``<name>.json`` (everything else): the format
tag and version, the model config, the class names in obj_id order, the hash of the object
models the network was trained for, the sha256 of the weights file, the storage dtype and
free-form metadata (iterations, a calibrated ``score_threshold`` ...). Nothing is ever unpickled.

A training run folder (``yolopose train --out RUN``) keeps its checkpoints as folders
``RUN/checkpoints/iter_NNNNNNN/yolopose.*`` and names the newest complete one in
``RUN/checkpoints/latest.txt`` (written by :mod:`yolopose.engine.run_state`).

:func:`resolve_checkpoint` turns any of these (a file of the pair, their prefix, a checkpoint
folder, a run folder) into the checkpoint's ``.safetensors`` path; every command and API that
takes a checkpoint goes through it. :func:`read_checkpoint` returns a checkpoint's validated
contents and :meth:`StoredCheckpoint.build` makes a network of a given class from them. This
module knows no network class, so the network (``YOLOPose.from_pretrained``) and the engine
(:func:`yolopose.engine.checkpoint.load`) both build on it without importing each other.
torch and safetensors are imported by the functions that read or write weights: resolving a
path does not load torch. Every problem raises :class:`CheckpointError` naming the file and
what is wrong.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from yolopose.config import YOLOPoseConfig

if TYPE_CHECKING:
    import torch

FORMAT = "yolopose-checkpoint"
FORMAT_VERSION = 1
DEFAULT_NAME = "yolopose"  # the file names of a checkpoint folder: <folder>/yolopose.{safetensors,json}
DTYPES = ("float32", "float16")  # storage dtypes of the weights (torch dtype names); loading gives float32
RUN_CHECKPOINTS = "checkpoints"  # RUN/checkpoints/ holds a training run's checkpoint folders
LATEST = "latest.txt"  # RUN/checkpoints/latest.txt names the newest complete one
HOW_TO_GET_ONE = ("a checkpoint is a .safetensors + .json pair, written by `yolopose train --out RUN` (pass RUN for "
                  "its newest checkpoint) and `yolopose convert`")


class CheckpointError(ValueError):
    """A checkpoint file is missing, corrupt or does not fit the model it describes."""


class CheckpointNotFoundError(CheckpointError, FileNotFoundError):
    """No checkpoint where a path points (also a ``FileNotFoundError``)."""


def checkpoint_paths(path: str | os.PathLike) -> tuple[Path, Path]:
    """A checkpoint folder, prefix or either file's path -> (``.safetensors`` path, ``.json`` path).

    Pure path arithmetic: nothing is read (:func:`resolve_checkpoint` also finds a run
    folder's newest checkpoint and checks that the files exist).
    """
    p = Path(path)
    if p.is_dir():
        p = p / DEFAULT_NAME
    elif p.suffix in (".safetensors", ".json"):
        p = p.with_suffix("")
    return Path(f"{p}.safetensors"), Path(f"{p}.json")


def checkpoints_dir(run_dir: str | os.PathLike) -> Path:
    """The folder of a training run's checkpoints, ``RUN/checkpoints``."""
    return Path(run_dir) / RUN_CHECKPOINTS


def latest_checkpoint(run_dir: str | os.PathLike) -> Path | None:
    """The newest complete checkpoint folder of a run, or None if the run has none yet."""
    pointer = checkpoints_dir(run_dir) / LATEST
    if not pointer.is_file():
        return None
    folder = checkpoints_dir(run_dir) / pointer.read_text().strip()
    if not folder.is_dir():
        raise CheckpointNotFoundError(f"{pointer} names {folder.name}, which does not exist; "
                                      "the run folder was edited by hand")
    return folder


def resolve_checkpoint(path: str | os.PathLike | None, default: str | os.PathLike | None = None) -> Path:
    """The ``.safetensors`` file of the checkpoint that ``path`` names; both files of the pair exist.

    Args:
        path: either file of a checkpoint (``runs/best.safetensors``, ``runs/best.json``), their
            prefix (``runs/best``), a checkpoint folder holding ``yolopose.safetensors`` +
            ``yolopose.json`` (``RUN/checkpoints/iter_0001000``), or a training run folder
            (``RUN``: the checkpoint its ``checkpoints/latest.txt`` names, the newest); None:
            ``default``.
        default: the checkpoint used for ``path=None`` (e.g. one an application ships).

    Raises:
        CheckpointNotFoundError: (a :class:`CheckpointError` and a ``FileNotFoundError``) no
            checkpoint there; the message names the files looked for.
    """
    if path is None:
        if default is None:
            raise CheckpointNotFoundError(f"no checkpoint given; {HOW_TO_GET_ONE}")
        given, path = f"the default checkpoint {default}", default
    else:
        given = str(path)
    where = Path(path)
    run_checkpoint = latest_checkpoint(where) if where.is_dir() else None
    weights, meta = checkpoint_paths(run_checkpoint or where)
    missing = [p for p in (weights, meta) if not p.is_file()]
    if not missing:
        return weights
    found = "; ".join(f"{p} does not exist" for p in missing)
    if run_checkpoint is not None:
        read_as = f"the newest checkpoint of a training run ({checkpoints_dir(where) / LATEST} names {run_checkpoint.name})"
    elif where.is_dir():
        read_as = f"a checkpoint folder ({DEFAULT_NAME}.safetensors + {DEFAULT_NAME}.json)"
        if len(missing) == 2:
            read_as += f"; it is no training run folder either ({checkpoints_dir(where) / LATEST} does not exist)"
    else:
        read_as = "a checkpoint file or prefix"
    raise CheckpointNotFoundError(f"no YOLOPose checkpoint at {given}: {found} (read as {read_as}); {HOW_TO_GET_ONE}")


@dataclass
class StoredCheckpoint:
    """The validated contents of a checkpoint (:func:`read_checkpoint`); :meth:`build` makes the network."""

    config: YOLOPoseConfig
    class_names: tuple[str, ...]
    models_hash: str
    metadata: dict
    dtype: str  # storage dtype of the floating-point weights, one of DTYPES
    weights_path: Path
    json_path: Path
    tensors: dict[str, torch.Tensor]

    def build(self, model_class: type, device: str | torch.device = "cpu"):
        """``model_class(config, class_names)`` holding these weights, on ``device``, in eval mode.

        The weights are checked against the new model's state dict first (names, shapes,
        dtype); float16 weights load into the float32 parameters.
        """
        model = model_class(self.config, self.class_names)
        _check_state(self.weights_path, self.tensors, model.state_dict(), self.dtype)
        model.load_state_dict(self.tensors)
        return model.to(device).eval()


def read_checkpoint(path: str | os.PathLike) -> StoredCheckpoint:
    """Read and validate the checkpoint that ``path`` names (any form :func:`resolve_checkpoint` takes)."""
    weights_path, json_path = checkpoint_paths(resolve_checkpoint(path))
    header = _read_header(json_path)
    config = _parse_config(header, json_path)
    class_names = _field(header, "class_names", list, json_path)
    if len(class_names) != config.num_classes or not all(isinstance(n, str) for n in class_names):
        raise CheckpointError(f"{json_path}: 'class_names' must be {config.num_classes} strings, got {class_names}")
    return StoredCheckpoint(config=config, class_names=tuple(class_names), models_hash=header["models_hash"],
                            metadata=header["metadata"], dtype=header["dtype"], weights_path=weights_path,
                            json_path=json_path, tensors=_read_weights(weights_path, header))


def write_checkpoint(path: str | os.PathLike, state_dict: Mapping[str, torch.Tensor], config: YOLOPoseConfig,
                     class_names: Sequence[str], models_hash: str, metadata: dict | None = None,
                     fp16: bool = False) -> tuple[Path, Path]:
    """Write ``state_dict`` and its description to ``<name>.safetensors`` + ``<name>.json``; returns both paths.

    Both files are written atomically (temporary name, then renamed). Arguments as
    :func:`yolopose.engine.checkpoint.save`.
    """
    import torch
    from safetensors.torch import save as save_safetensors

    weights_path, json_path = checkpoint_paths(path)
    if len(class_names) != config.num_classes or not all(isinstance(n, str) for n in class_names):
        raise CheckpointError(f"{json_path}: class_names must be {config.num_classes} strings in obj_id order, got {list(class_names)}")
    if not isinstance(models_hash, str) or not models_hash:
        raise CheckpointError(f"{json_path}: models_hash must be a non-empty string, got {models_hash!r}")
    dtype = "float16" if fp16 else "float32"
    tensors = {
        k: (v.to(getattr(torch, dtype)) if v.is_floating_point() else v).detach().cpu().contiguous()
        for k, v in state_dict.items()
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
    from safetensors import SafetensorError
    from safetensors.torch import load as load_safetensors

    blob = weights_path.read_bytes()
    if blob.startswith(b"version https://git-lfs.github.com/spec/"):
        raise CheckpointError(f"{weights_path}: a Git LFS pointer, not the weights; fetch them with `git lfs pull`")
    try:
        tensors = load_safetensors(blob)
    except SafetensorError as err:
        raise CheckpointError(f"{weights_path}: corrupt or truncated safetensors file ({len(blob)} bytes): {err}") from err
    if hashlib.sha256(blob).hexdigest() != header["weights_sha256"]:
        raise CheckpointError(f"{weights_path}: sha256 does not match 'weights_sha256' of the .json: the file was modified or belongs to another checkpoint")
    return tensors


def _check_state(weights_path: Path, tensors: dict, expected: dict, dtype: str) -> None:
    import torch

    missing, unexpected = sorted(set(expected) - set(tensors)), sorted(set(tensors) - set(expected))
    if missing:
        raise CheckpointError(f"{weights_path}: {len(missing)} missing tensor(s) for this config, e.g. {missing[:5]}")
    if unexpected:
        raise CheckpointError(f"{weights_path}: {len(unexpected)} unexpected tensor(s) for this config, e.g. {unexpected[:5]}")
    wrong = [f"{k}: {tuple(tensors[k].shape)} != {tuple(v.shape)}" for k, v in expected.items() if tensors[k].shape != v.shape]
    if wrong:
        raise CheckpointError(f"{weights_path}: {len(wrong)} tensor(s) have the wrong shape (file != config), e.g. {wrong[:5]}")
    bad_dtype = [k for k, v in tensors.items() if v.is_floating_point() and v.dtype != getattr(torch, dtype)]
    if bad_dtype:
        raise CheckpointError(f"{weights_path}: tensors {bad_dtype[:5]} are not {getattr(torch, dtype)} as the .json says")
