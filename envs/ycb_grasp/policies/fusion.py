"""Fusing one object's pose estimates from several views (the fixed camera, the wrist camera) in the world frame.

Every view's estimate (:class:`~ycb_grasp.estimators.base.Estimate`, camera frame) is moved to the
world (= table) frame with the pose of the camera that took its image (:func:`to_world`); the rules of
:data:`FUSION_RULES` combine the views that saw the object:

* ``weighted``: the score-weighted mean of the translations, with the rotation of the best-scored
  view (ties: the later view). Rotations are not averaged: a symmetric object's views may differ by a
  symmetry of its shape, whose mean is no pose of it. With equal scores (the ground-truth estimators
  score 1) it is the plain mean: two independent errors of the same spread give a mean error
  ``1 / sqrt(2)`` as large.
* ``best``: the best-scored view's pose (ties: the later view).
* ``last``: the latest view that saw the object.

The fused score is the best view's score. Units: metres; ``T_world_obj`` (4, 4) maps the object's
model frame to the world frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ycb_grasp.estimators.base import Estimate
from ycb_grasp.sim.camera import invert

FUSION_RULES = ("weighted", "best", "last")


@dataclass(frozen=True, eq=False)
class WorldEstimate:
    """An object's estimated pose in the world frame.

    Attributes:
        obj_id: YCB-V obj_id, 1..21.
        score: the estimator's confidence in [0, 1].
        T_world_obj: (4, 4) model frame -> world (table) frame, metres.
    """

    obj_id: int
    score: float
    T_world_obj: np.ndarray

    def in_camera(self, T_world_cam: np.ndarray) -> Estimate:
        """This pose as an :class:`Estimate` in the frame of the camera at ``T_world_cam`` ((4, 4) camera -> world)."""
        T = invert(np.asarray(T_world_cam, dtype=np.float64)) @ self.T_world_obj
        return Estimate(self.obj_id, self.score, T[:3, :3], T[:3, 3])


def to_world(estimate: Estimate, T_world_cam: np.ndarray) -> WorldEstimate:
    """``estimate`` (camera frame) in the world frame, for the camera at ``T_world_cam`` ((4, 4) camera -> world, m)."""
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = estimate.R, estimate.t
    return WorldEstimate(estimate.obj_id, estimate.score, np.asarray(T_world_cam, dtype=np.float64) @ T)


def check_rule(rule: str) -> str:
    if rule not in FUSION_RULES:
        raise ValueError(f"fusion rule must be one of {list(FUSION_RULES)}, got {rule!r}")
    return rule


def fuse(views: Sequence[WorldEstimate | None], rule: str = "weighted") -> WorldEstimate | None:
    """One object's views (in the order they were taken; None = that view missed it) fused by ``rule``
    (module docstring); None when every view missed it.

    Raises:
        ValueError: an unknown rule, or views of different obj_ids.
    """
    check_rule(rule)
    seen = [v for v in views if v is not None]
    if not seen:
        return None
    if len({v.obj_id for v in seen}) > 1:
        raise ValueError(f"fuse() takes views of one object; got obj_ids {sorted({v.obj_id for v in seen})}")
    if rule == "last":
        return seen[-1]
    best = max(reversed(seen), key=lambda v: v.score)  # reversed: a tie goes to the later view
    if rule == "best" or len(seen) == 1:
        return best
    weights = np.array([v.score for v in seen], dtype=np.float64)
    if weights.sum() <= 0.0:
        weights = np.ones(len(seen))
    T = best.T_world_obj.copy()
    T[:3, 3] = (weights[:, None] * np.array([v.T_world_obj[:3, 3] for v in seen])).sum(0) / weights.sum()
    return WorldEstimate(best.obj_id, best.score, T)


def fuse_views(views: Sequence[Sequence[WorldEstimate]], rule: str = "weighted") -> dict[int, WorldEstimate]:
    """Every object seen in any view, fused by ``rule``: obj_id -> fused estimate. ``views``: per view (in the
    order taken), its estimates (at most one per obj_id)."""
    ids = sorted({e.obj_id for view in views for e in view})
    by_view = [{e.obj_id: e for e in view} for view in views]
    return {i: fuse([v.get(i) for v in by_view], rule) for i in ids}
