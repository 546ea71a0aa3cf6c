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
    return soup([init, trained], [1.0 - weight, weight])


def soup(members: list[StoredCheckpoint], weights: list[float]) -> dict:
    """The state dict ``sum_i weights[i] * members[i]`` (a weight-space "model soup", Wortsman et al., ICML
    2022): float32 tensors; integer tensors from the last member. ``weights`` are >= 0 and sum to 1; all
    members must hold the same network (fine-tunes of one checkpoint)."""
    if len(members) != len(weights) or not members:
        raise ValueError(f"a soup needs one weight per member, got {len(weights)} weights for {len(members)} members")
    if min(weights) < 0 or abs(sum(weights) - 1.0) > 1e-6:
        raise ValueError(f"soup weights must be >= 0 and sum to 1, got {list(weights)}")
    last = members[-1]
    for other in members[:-1]:
        if _architecture(other) != _architecture(last):
            changed = sorted(k for k, v in _architecture(last).items() if _architecture(other).get(k) != v)
            raise CheckpointError(f"{other.json_path} and {last.json_path} hold different networks "
                                  f"({', '.join(changed)} differ): only fine-tunes of one checkpoint blend")
        if other.tensors.keys() != last.tensors.keys():
            raise CheckpointError(f"{other.weights_path} and {last.weights_path} hold different tensors")
    out = {}
    for name, b in last.tensors.items():
        for other in members[:-1]:
            if other.tensors[name].shape != b.shape:
                raise CheckpointError(f"tensor {name} is {tuple(other.tensors[name].shape)} in {other.weights_path}, "
                                      f"{tuple(b.shape)} in {last.weights_path}")
        out[name] = sum(m.tensors[name].float() * w for m, w in zip(members, weights)) if b.is_floating_point() else b
    return out


def _check_objects(stored: list[StoredCheckpoint]) -> None:
    """Refuse checkpoints trained for other objects than the last one (class names or models hash)."""
    last = stored[-1]
    for other in stored[:-1]:
        if other.class_names != last.class_names or other.models_hash != last.models_hash:
            raise CheckpointError(f"{other.json_path} and {last.json_path} are for other objects (class names or "
                                  "models hash differ)")


def write_blend(init: str | os.PathLike, trained: str | os.PathLike, weight: float, prefix: str | os.PathLike) -> Path:
    """Write the blend of two checkpoints to ``prefix``.{safetensors,json} (float32; ``trained``'s config,
    classes and metadata, with ``interpolation`` recording both sources and the weight); returns ``prefix``."""
    a, b = read_checkpoint(init), read_checkpoint(trained)
    _check_objects([a, b])
    metadata = {**b.metadata, "interpolation": {"init": str(a.weights_path), "trained": str(b.weights_path),
                                                "weight": weight}}
    write_checkpoint(prefix, blend(a, b, weight), b.config, b.class_names, b.models_hash, metadata)
    return Path(prefix)


def write_soup(members: list[str | os.PathLike], weights: list[float], prefix: str | os.PathLike) -> Path:
    """Write :func:`soup` of checkpoints to ``prefix``.{safetensors,json} (the last member's config,
    classes and metadata, with ``soup`` recording the members and weights); returns ``prefix``."""
    stored = [read_checkpoint(m) for m in members]
    _check_objects(stored)
    last = stored[-1]
    metadata = {**last.metadata, "soup": [{"checkpoint": str(m.weights_path), "weight": w}
                                           for m, w in zip(stored, weights)]}
    write_checkpoint(prefix, soup(stored, list(weights)), last.config, last.class_names, last.models_hash, metadata)
    return Path(prefix)


def soup_label(weights: list[float] | tuple[float, ...]) -> str:
    """The candidate name of a soup in scores and folders: ``soup_0.4_0.3_0.3`` (base first, trained last)."""
    return "soup_" + "_".join(f"{w:g}" for w in weights)


def chosen_label(chosen: str | float) -> str:
    """The scores key of ``recipe.json``'s ``interpolation.chosen``: a blend's weight (a number) or a soup's label."""
    return chosen if isinstance(chosen, str) else f"{chosen:g}"


def trained_share(label: str | float) -> float:
    """The trained weights' share of a candidate: a blend's ``w`` (``"0.25"``, or a float), a soup's last weight."""
    if isinstance(label, str) and label.startswith("soup_"):
        return float(label.rsplit("_", 1)[1])
    return float(label)


def eligible(scores: dict, max_drop: float, base: str | float = 0.0) -> list:
    """The candidates whose every split's :data:`METRICS` are at most ``max_drop`` below the base's
    (``scores[base]``); keys are blend weights or candidate labels (:func:`trained_share`)."""
    reference = scores[base]
    return [k for k in sorted(scores, key=trained_share)
            if all(scores[k][s][m] >= reference[s][m] - max_drop for s in reference for m in METRICS)]


def mean_score(row: dict[str, dict]) -> float:
    """The mean of a candidate's :data:`METRICS` over its splits."""
    values = [split[m] for split in row.values() for m in METRICS]
    return sum(values) / len(values)


def choose(scores: dict, max_drop: float, base: str | float = 0.0):
    """The candidate to release: the best :func:`mean_score` among :func:`eligible` (on a tie, the one with
    the smaller trained share).

    ``scores[key][split]`` holds a candidate's class-mean AUCs on a split; ``scores[base]`` (the weight-0
    blend: the init or ``--blend-with``) is always eligible, so a fine-tune that helps nowhere releases it.
    """
    if base not in scores:
        raise ValueError("the init's scores (weight 0) are what a blend is compared with; they are missing")
    splits = set(scores[base])
    uneven = sorted((k for k, row in scores.items() if set(row) != splits), key=trained_share)
    if uneven:
        raise ValueError(f"weights {uneven} were not scored on the init's splits {sorted(splits)}")
    return max(eligible(scores, max_drop, base), key=lambda k: (round(mean_score(scores[k]), 6), -trained_share(k)))
