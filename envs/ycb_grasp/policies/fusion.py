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
* ``covariance``: each camera's calibrated uncertainty (:class:`ViewUncertainty`, measured on
  held-out images by :mod:`ycb_grasp.tools.fusion_calibration`) decides. Translations: their
  inverse-covariance (information-weighted) mean. A monocular estimate is far less sure of its depth
  along the camera's ray than across it (the 120-minute recipe's network on ``val``: depth sigma 34 mm,
  lateral 7 mm), so each view's covariance is ``lateral^2 I + (depth^2 - lateral^2) r r^T`` with ``r``
  the unit ray from that camera to the estimate (:func:`ray_covariance`); two cameras that look from
  different directions take each other's precise directions, and the fused position is better than
  either view's, not a compromise between them. Rotation: the view whose camera has the smallest
  median rotation error (ties: the best score, then the later view), since a view's score says it
  found the object, not how well it reads the object's orientation. Every fused view needs an
  uncertainty (:func:`to_world` with ``uncertainty``).

The fused score is the best view's score. Units: metres; ``T_world_obj`` (4, 4) maps the object's
model frame to the world frame.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ycb_grasp.estimators.base import Estimate
from ycb_grasp.sim.camera import invert

FUSION_RULES = ("weighted", "best", "last", "covariance")


@dataclass(frozen=True)
class ViewUncertainty:
    """One camera's calibrated pose error (:mod:`ycb_grasp.tools.fusion_calibration`).

    Attributes:
        lateral: translation sigma across the camera ray, per axis, metres.
        depth: translation sigma along the ray, metres.
        rotation: median rotation error (symmetries reduced), radians.
    """

    lateral: float
    depth: float
    rotation: float

    def __post_init__(self) -> None:
        if not (self.lateral > 0.0 and self.depth > 0.0 and self.rotation >= 0.0):
            raise ValueError(f"a view's uncertainty needs lateral and depth sigmas > 0 (m) and a rotation error >= 0 "
                             f"(rad); got {self}")


@dataclass(frozen=True, eq=False)
class WorldEstimate:
    """An object's estimated pose in the world frame.

    Attributes:
        obj_id: YCB-V obj_id, 1..21.
        score: the estimator's confidence in [0, 1].
        T_world_obj: (4, 4) model frame -> world (table) frame, metres.
        cov: (3, 3) covariance of the translation in the world frame, m^2; None = unknown (the
            ``covariance`` rule refuses such a view).
        rotation_error: the camera's median rotation error, radians (None: unknown).
    """

    obj_id: int
    score: float
    T_world_obj: np.ndarray
    cov: np.ndarray | None = None
    rotation_error: float | None = None

    def in_camera(self, T_world_cam: np.ndarray) -> Estimate:
        """This pose as an :class:`Estimate` in the frame of the camera at ``T_world_cam`` ((4, 4) camera -> world)."""
        T = invert(np.asarray(T_world_cam, dtype=np.float64)) @ self.T_world_obj
        return Estimate(self.obj_id, self.score, T[:3, :3], T[:3, 3])


def ray_covariance(t_cam: np.ndarray, sigma_lateral: float, sigma_depth: float) -> np.ndarray:
    """(3, 3) covariance (m^2, camera frame) of a translation estimate at ``t_cam`` ((3,), m): ``sigma_depth``
    along the ray from the camera centre to it, ``sigma_lateral`` across it (metres, both > 0)."""
    if not (sigma_lateral > 0.0 and sigma_depth > 0.0):
        raise ValueError(f"translation sigmas are metres > 0, got lateral {sigma_lateral} and depth {sigma_depth}")
    t = np.asarray(t_cam, dtype=np.float64)
    norm = np.linalg.norm(t)
    if not norm > 0.0:
        raise ValueError(f"a translation at the camera centre has no ray: {t_cam}")
    r = t / norm
    return sigma_lateral ** 2 * np.eye(3) + (sigma_depth ** 2 - sigma_lateral ** 2) * np.outer(r, r)


def to_world(estimate: Estimate, T_world_cam: np.ndarray, uncertainty: ViewUncertainty | None = None) -> WorldEstimate:
    """``estimate`` (camera frame) in the world frame, for the camera at ``T_world_cam`` ((4, 4) camera -> world, m);
    ``uncertainty`` (that camera's) gives it the :func:`ray_covariance`, rotated to the world, and the rotation error."""
    T_wc = np.asarray(T_world_cam, dtype=np.float64)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = estimate.R, estimate.t
    if uncertainty is None:
        return WorldEstimate(estimate.obj_id, estimate.score, T_wc @ T)
    R = T_wc[:3, :3]
    cov = R @ ray_covariance(estimate.t, uncertainty.lateral, uncertainty.depth) @ R.T
    return WorldEstimate(estimate.obj_id, estimate.score, T_wc @ T, cov, uncertainty.rotation)


def check_rule(rule: str, rules: Sequence[str] = FUSION_RULES) -> str:
    """``rule``, or ValueError unless it is one of ``rules``."""
    if rule not in rules:
        raise ValueError(f"fusion rule must be one of {list(rules)}, got {rule!r}")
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
    positions = np.array([v.T_world_obj[:3, 3] for v in seen])
    if rule == "covariance":
        if any(v.cov is None or v.rotation_error is None for v in seen):
            raise ValueError("the covariance rule needs every view's uncertainty: build the views with "
                             "to_world(..., uncertainty=ViewUncertainty(...)), e.g. from `ycb-grasp calibrate-fusion`")
        information = [np.linalg.inv(v.cov) for v in seen]
        cov = np.linalg.inv(sum(information))
        # reversed: a tie goes to the later view
        oriented = min(reversed(seen), key=lambda v: (v.rotation_error, -v.score))
        T = oriented.T_world_obj.copy()
        T[:3, 3] = cov @ sum(info @ p for info, p in zip(information, positions))
        return WorldEstimate(best.obj_id, best.score, T, cov, oriented.rotation_error)
    T = best.T_world_obj.copy()
    weights = np.array([v.score for v in seen], dtype=np.float64)
    if weights.sum() <= 0.0:
        weights = np.ones(len(seen))
    T[:3, 3] = (weights[:, None] * positions).sum(0) / weights.sum()
    return WorldEstimate(best.obj_id, best.score, T)


def fuse_views(views: Sequence[Sequence[WorldEstimate]], rule: str = "weighted") -> dict[int, WorldEstimate]:
    """Every object seen in any view, fused by ``rule``: obj_id -> fused estimate. ``views``: per view (in the
    order taken), its estimates (at most one per obj_id)."""
    ids = sorted({e.obj_id for view in views for e in view})
    by_view = [{e.obj_id: e for e in view} for view in views]
    return {i: fuse([v.get(i) for v in by_view], rule) for i in ids}


def load_uncertainties(source: str | os.PathLike | Mapping[str, Any]) -> dict[str, ViewUncertainty]:
    """Per-camera :class:`ViewUncertainty`: a mapping camera -> ViewUncertainty (or its fields as a dict), or
    the JSON file `ycb-grasp calibrate-fusion` writes (its ``"uncertainty"`` entry holds that mapping)."""
    if isinstance(source, Mapping):
        table = source
    else:
        path = Path(source)
        if not path.is_file():
            raise FileNotFoundError(f"fusion calibration file {path} does not exist; write it with "
                                    "`ycb-grasp calibrate-fusion`")
        data = json.loads(path.read_text())
        if not isinstance(data, dict) or "uncertainty" not in data:
            raise ValueError(f"{path} has no 'uncertainty' entry; is it a file that `ycb-grasp calibrate-fusion` wrote?")
        table = data["uncertainty"]
    out = {}
    for camera, value in dict(table).items():
        if isinstance(value, ViewUncertainty):
            out[str(camera)] = value
            continue
        try:
            out[str(camera)] = ViewUncertainty(float(value["lateral"]), float(value["depth"]), float(value["rotation"]))
        except (KeyError, TypeError) as err:
            raise ValueError(f"camera {camera!r}: an uncertainty has the fields lateral, depth (m) and rotation (rad); "
                             f"got {value!r}") from err
    return out
