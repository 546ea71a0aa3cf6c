"""From an estimator's raw output to what ``obs_mode="pose"`` shows: slots and the target's pose error."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np

from ycb_grasp.estimators.base import Estimate


def as_estimate(item: Any) -> Estimate:
    """An :class:`Estimate` from any object with ``obj_id``, ``score``, ``R``, ``t`` (e.g. a yolopose Detection)."""
    if isinstance(item, Estimate):
        return item
    try:
        return Estimate(item.obj_id, item.score, item.R, item.t)
    except AttributeError as err:
        raise TypeError(f"an estimator must return objects with obj_id, score, R (3, 3) and t (3,); "
                        f"got {type(item).__name__} ({err})") from err


def select_slots(estimates: Iterable[Any], max_slots: int) -> list[Estimate]:
    """The best-scoring estimate per obj_id, the ``max_slots`` best of those, sorted by obj_id."""
    if isinstance(estimates, (str, bytes)) or not isinstance(estimates, Iterable):
        raise TypeError(f"an estimator must return a list of estimates, got {type(estimates).__name__}")
    best: dict[int, Estimate] = {}
    for e in map(as_estimate, estimates):
        if e.obj_id not in best or e.score > best[e.obj_id].score:
            best[e.obj_id] = e
    kept = sorted(best.values(), key=lambda e: (-e.score, e.obj_id))[:max_slots]
    return sorted(kept, key=lambda e: e.obj_id)


def pose_errors(points: np.ndarray, R_gt: np.ndarray, t_gt: np.ndarray,
                estimate: Estimate | None) -> tuple[float, float]:
    """(ADD, ADD-S) in metres of an estimate against the ground truth; (inf, inf) when it is None (missed).

    ``points`` (P, 3) are model-frame surface points in metres; poses map model -> camera.
    """
    if estimate is None:
        return math.inf, math.inf
    from yolopose.geometry.metrics import add, add_s  # numpy/scipy only (no torch)

    return add(points, R_gt, t_gt, estimate.R, estimate.t), add_s(points, R_gt, t_gt, estimate.R, estimate.t)
