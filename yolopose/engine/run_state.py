"""Training-run checkpoints: model (safetensors + JSON) plus the state that makes resume exact.

A run folder looks like::

    RUN/checkpoints/iter_0001000/yolopose.safetensors   model weights   (yolopose.engine.checkpoint)
    RUN/checkpoints/iter_0001000/yolopose.json          config, classes, models hash
    RUN/checkpoints/iter_0001000/train_state.pt         optimiser, per-rank RNG, iteration
                                                        (with --ema: the trained weights; the model file holds their average)
    RUN/checkpoints/latest.txt                          name of the newest complete checkpoint

Writes are atomic: a checkpoint is assembled in a temporary folder that is renamed into place,
and ``latest.txt`` is replaced only afterwards, so a crash at any moment leaves the previous
checkpoint usable. Reading ``latest.txt`` is
:func:`yolopose.checkpoint_format.latest_checkpoint`, which every command that takes a checkpoint
uses, so each takes a run folder too. ``train_state.pt`` holds only tensors, numbers, strings, lists and dicts
and is read with ``torch.load(weights_only=True)``: nothing is unpickled.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import torch

from yolopose.checkpoint_format import LATEST, checkpoint_paths, checkpoints_dir, latest_checkpoint
from yolopose.engine import checkpoint as model_checkpoint

STATE_FILE = "train_state.pt"
PREFIX = "iter_"
#: checkpoint metadata: the run's wall seconds of training up to that checkpoint (``Trainer.train_seconds``)
TRAIN_SECONDS_KEY = "train_seconds"


@dataclass
class TrainState:
    """Everything besides the weights that a resumed run needs.

    Attributes:
        iteration: number of completed iterations.
        optimizer: ``optimizer.state_dict()``.
        rng_cpu: (world, L) uint8, ``torch.get_rng_state()`` of every rank.
        rng_cuda: (world, L') uint8 CUDA generator states, or None on CPU runs.
        run: the settings that must match on resume (seed, batch, world size, iterations, ...).
        ema: with weight averaging (``--ema``), whose average is the checkpoint's model:
            ``{"training_weights": state dict of the trained weights, "updates": int}``; else None.
    """

    iteration: int
    optimizer: dict
    rng_cpu: torch.Tensor
    rng_cuda: torch.Tensor | None
    run: dict
    ema: dict | None = None

    def to_dict(self) -> dict:
        return {"iteration": self.iteration, "optimizer": self.optimizer, "rng_cpu": self.rng_cpu,
                "rng_cuda": self.rng_cuda, "run": self.run, **({"ema": self.ema} if self.ema is not None else {})}


def checkpoint_name(iteration: int) -> str:
    return f"{PREFIX}{iteration:07d}"


def checkpoint_iteration(folder: Path) -> int:
    """The completed iterations of a checkpoint folder ``iter_NNNNNNN``."""
    return int(Path(folder).name.removeprefix(PREFIX))


def save_train_checkpoint(run_dir: Path, model, config, class_names, models_hash: str, state: TrainState,
                    metadata: dict, keep: int) -> Path:
    """Write checkpoint ``iter_<state.iteration>`` atomically, point ``latest.txt`` at it, prune old ones.

    Args:
        model: the bare (not DDP-wrapped) YOLOPose.
        keep: number of newest checkpoints to keep (>= 1).
    Returns:
        The checkpoint folder (loadable by :func:`yolopose.engine.checkpoint.load`).
    """
    if keep < 1:
        raise ValueError(f"keep must be >= 1 checkpoints, got {keep}")
    root = checkpoints_dir(run_dir)
    root.mkdir(parents=True, exist_ok=True)
    final = root / checkpoint_name(state.iteration)
    tmp = root / f".tmp_{final.name}_{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    model_checkpoint.save(tmp, model, config, class_names, models_hash, metadata=metadata)
    torch.save(state.to_dict(), tmp / STATE_FILE)
    if final.exists():
        shutil.rmtree(tmp)
        raise FileExistsError(f"checkpoint {final} already exists; resume the run with --resume or train into a new --out")
    os.replace(tmp, final)
    latest_tmp = root / f".{LATEST}.tmp"
    latest_tmp.write_text(final.name + "\n")
    os.replace(latest_tmp, root / LATEST)
    for old in sorted(p for p in root.glob(f"{PREFIX}*") if p.is_dir())[:-keep]:
        shutil.rmtree(old)
    return final


def train_seconds(run_dir: str | os.PathLike) -> float:
    """The training seconds recorded by the run's newest checkpoint (metadata :data:`TRAIN_SECONDS_KEY`);
    0 without a checkpoint, or for a checkpoint written before runs recorded them."""
    folder = latest_checkpoint(run_dir)
    if folder is None:
        return 0.0
    header = json.loads(checkpoint_paths(folder)[1].read_text())
    return float(header.get("metadata", {}).get(TRAIN_SECONDS_KEY, 0.0))


def load_train_state(folder: Path) -> TrainState:
    """Read ``train_state.pt`` of a checkpoint folder (weights_only: no code is unpickled)."""
    path = Path(folder) / STATE_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist: {folder} is a model checkpoint without training state")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises several types for corrupt or code-carrying files
        raise ValueError(f"{path} is corrupt or not a YOLOPose training state: {err}") from err
    missing = [k for k in ("iteration", "optimizer", "rng_cpu", "rng_cuda", "run") if k not in data]
    if missing:
        raise ValueError(f"{path} lacks the fields {missing}; it was not written by yolopose train")
    return TrainState(**data)
