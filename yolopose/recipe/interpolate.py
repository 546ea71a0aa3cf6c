"""A fine-tune's weight interpolation: the trained weights blended with the ones it started from.

Fine-tuning the shipped checkpoint on a mix of harder views (piles, wrist views) trades some of its
accuracy on the nominal views for gains on the new ones. Interpolating in weight space between the
start and the fine-tuned weights, ``(1 - w) * init + w * trained`` (WiSE-FT: Wortsman et al.,
"Robust fine-tuning of zero-shot models", CVPR 2022), keeps most of both where the two networks lie
in one basin, which a short low-learning-rate fine-tune from the same weights does. The recipe scores
each candidate ``w`` and the base (``w = 0``: the init, or what ``--blend-with`` names, e.g. the start
of an earlier fine-tune this one continues) on development splits and keeps the best mean AUC among
the blends that lose at most ``max_drop`` points against the base on every split and metric, so a
release never gives up one scenario's accuracy for another's beyond that.

Every floating-point tensor is blended; integer buffers are the trained checkpoint's. The two
checkpoints must hold the same network (the same tensors and architecture; the loss settings may
differ, and the blend keeps the trained one's).
"""

from __future__ import annotations

import os
from pathlib import Path

from yolopose.checkpoint_format import CheckpointError, StoredCheckpoint, read_checkpoint, write_checkpoint

#: The AUCs (class means, %) a candidate is compared on, per split.
METRICS = ("auc_add_s", "auc_add_or_s")


def _architecture(stored: StoredCheckpoint) -> dict:
    return {k: v for k, v in stored.config.to_dict().items() if k != "loss"}


def blend(init: StoredCheckpoint, trained: StoredCheckpoint, weight: float) -> dict:
    """The state dict ``(1 - weight) * init + weight * trained`` (float32; integer tensors from ``trained``)."""
    if not 0.0 <= weight <= 1.0:
        raise ValueError(f"the trained share of a blend must be in [0, 1], got {weight}")
    if _architecture(init) != _architecture(trained):
        changed = sorted(k for k, v in _architecture(trained).items() if _architecture(init).get(k) != v)
        raise CheckpointError(f"{init.json_path} and {trained.json_path} hold different networks ({', '.join(changed)} "
                              "differ): only a fine-tune of a checkpoint blends with it")
    if init.tensors.keys() != trained.tensors.keys():
        raise CheckpointError(f"{init.weights_path} and {trained.weights_path} hold different tensors")
    out = {}
    for name, b in trained.tensors.items():
        a = init.tensors[name]
        if a.shape != b.shape:
            raise CheckpointError(f"tensor {name} is {tuple(a.shape)} in {init.weights_path}, {tuple(b.shape)} in "
                                  f"{trained.weights_path}")
        out[name] = a.float() * (1.0 - weight) + b.float() * weight if b.is_floating_point() else b
    return out


def write_blend(init: str | os.PathLike, trained: str | os.PathLike, weight: float, prefix: str | os.PathLike) -> Path:
    """Write the blend of two checkpoints to ``prefix``.{safetensors,json} (float32; ``trained``'s config,
    classes and metadata, with ``interpolation`` recording both sources and the weight); returns ``prefix``."""
    a, b = read_checkpoint(init), read_checkpoint(trained)
    if a.class_names != b.class_names or a.models_hash != b.models_hash:
        raise CheckpointError(f"{a.json_path} and {b.json_path} are for other objects (class names or models hash "
                              "differ)")
    metadata = {**b.metadata, "interpolation": {"init": str(a.weights_path), "trained": str(b.weights_path),
                                                "weight": weight}}
    write_checkpoint(prefix, blend(a, b, weight), b.config, b.class_names, b.models_hash, metadata)
    return Path(prefix)


def eligible(scores: dict[float, dict[str, dict]], max_drop: float) -> list[float]:
    """The weights whose every split's :data:`METRICS` are at most ``max_drop`` below the init's (weight 0)."""
    init = scores[0.0]
    return [w for w in sorted(scores)
            if all(scores[w][s][m] >= init[s][m] - max_drop for s in init for m in METRICS)]


def mean_score(row: dict[str, dict]) -> float:
    """The mean of a candidate's :data:`METRICS` over its splits."""
    values = [split[m] for split in row.values() for m in METRICS]
    return sum(values) / len(values)


def choose(scores: dict[float, dict[str, dict]], max_drop: float) -> float:
    """The weight to release: the best :func:`mean_score` among :func:`eligible` (the smaller weight on a tie).

    ``scores[w][split]`` holds a candidate's class-mean AUCs on a split; ``scores[0.0]`` is the init's,
    which is always eligible, so a fine-tune that helps nowhere releases its init.
    """
    if 0.0 not in scores:
        raise ValueError("the init's scores (weight 0) are what a blend is compared with; they are missing")
    splits = set(scores[0.0])
    uneven = sorted(w for w, row in scores.items() if set(row) != splits)
    if uneven:
        raise ValueError(f"weights {uneven} were not scored on the init's splits {sorted(splits)}")
    return max(eligible(scores, max_drop), key=lambda w: (round(mean_score(scores[w]), 6), -w))
