"""The second look's decisions: which views to fuse, when to look again, where from, and when to defer.

A :class:`AttemptViews` holds one attempt's views of the scene in the world (= table) frame: first the
fixed camera's estimates, then each wrist-camera look's (:mod:`ycb_grasp.policies.fusion` moves them to
the world frame and fuses them per object). It sees estimates only, never the simulator's state.

* **Consistency**: a wrist look's estimate of an object whose position lies more than
  :attr:`SecondLookConfig.max_disagreement` from the fixed camera's estimate of it is left out of the
  fusion (for the target it counts as a miss). The shipped YOLOPose network, trained on the fixed
  camera's views only, puts objects seen by the wrist camera about 0.5 m off (mostly in depth: the
  wrist lens is 0.4x the YCB-V focal length) with scores of 0.7-0.9; averaged in, such an estimate
  would move the grasp by decimetres.
* **Another look**: when the target's score in the latest wrist look is below
  :attr:`SecondLookConfig.min_score` (a missed target scores 0) and fewer than
  :attr:`SecondLookConfig.max_looks` wrist looks were taken, the hand looks again from
  :meth:`AttemptViews.relook_pose`: straight above the fused estimate of the target's centre, the TCP at
  :attr:`SecondLookConfig.relook_height` above the table, raised until the open fingertips clear the
  highest estimated object within :data:`RELOOK_REACH` of that point by :attr:`SecondLookConfig.clearance`.
* **Rescue** (:attr:`SecondLookConfig.rescue`): where the fixed camera's estimates give no plan (the
  target missed, or no grasp fits its estimate), the first wrist look is taken from
  :meth:`AttemptViews.search_pose`: above the target's estimate, or, when the fixed camera missed it,
  above the centroid of the objects it did estimate on the workspace's spawn box (a hidden target lies
  behind or under its neighbours; from the look height the wrist image spans about 0.43 x 0.34 m of the
  table, more than a ``clutter`` pile), or above the box's centre when it estimated none there, at the
  height of another look.
* **Defer** (clear the table): when after the looks the fused target's score is still below
  ``min_score`` (no view was confident), the object may be put behind the others
  (:meth:`AttemptViews.confident`).

* **Compare** (``fusion="compare"``; an estimator that refines by render-and-compare, ``yolopose`` with
  ``refine=True``): each wrist look hands the estimator the fused target so far
  (:meth:`AttemptViews.hypotheses`); it refines both that pose and its own estimate of the target in the
  wrist image and keeps the one that matches the image better. The target's fused estimate is then the
  latest wrist look's (a look that missed the target leaves the earlier one); the other objects are fused
  by ``weighted``. The close, unoccluded wrist view judges between the fixed camera's pose and the wrist
  network's, rather than averaging them.

The ground-truth estimators score every estimate 1, so with them the hand looks again only when a wrist
look missed the target (``noisy`` with ``miss_rate`` > 0), and never defers. Units: metres, radians.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ycb_grasp.choices import CAMERAS
from ycb_grasp.policies.fusion import (FUSION_RULES, ViewUncertainty, WorldEstimate, check_rule, fuse_views,
                                       load_uncertainties)
from ycb_grasp.sim.objects import ObjectModel

RELOOK_REACH = 0.15  # m: objects whose centre lies this close (table plane) to the look point count for its height
#: The fusion rules of a second look: :data:`~ycb_grasp.policies.fusion.FUSION_RULES`, and ``compare``
#: (the estimator weighs the fused target against each wrist image; module docstring).
LOOK_FUSION_RULES = (*FUSION_RULES, "compare")


@dataclass(frozen=True)
class SecondLookConfig:
    """How the scripted policy takes its second look.

    Attributes:
        fusion: the fusion rule (:data:`LOOK_FUSION_RULES`).
        min_score: the target's score below which a wrist look counts as unsure (look again) and a
            fused estimate as not confident (defer), in [0, 1].
        max_looks: wrist looks per attempt at most (1 = the second look only), >= 1.
        relook_height: TCP height above the table of a look after the first wrist look, metres.
        clearance: room kept between the open fingertips and the estimated tops below them, metres.
        defer: in the clear-the-table env, defer an object whose fused estimate is not confident
            (once per object).
        rescue: look from the wrist also where the fixed camera's estimates give no plan (module docstring).
        max_disagreement: a wrist look's estimate farther than this (metres, model origins in the
            world frame) from the fixed camera's estimate of the same object is not fused; None = fuse
            every view.
        uncertainty: camera name (``"scene"``: the fixed camera; ``"wrist"``) ->
            :class:`~ycb_grasp.policies.fusion.ViewUncertainty`, the ``covariance`` rule's per-camera errors,
            or the file `ycb-grasp calibrate-fusion` wrote
            (:func:`~ycb_grasp.policies.fusion.load_uncertainties`); needed by that rule, unused by the others.
    """

    fusion: str = "weighted"
    min_score: float = 0.5
    max_looks: int = 2
    relook_height: float = 0.22
    clearance: float = 0.05
    defer: bool = True
    max_disagreement: float | None = 0.10
    uncertainty: Mapping[str, ViewUncertainty] | str | os.PathLike | None = None
    rescue: bool = False

    def __post_init__(self) -> None:
        check_rule(self.fusion, LOOK_FUSION_RULES)
        if self.fusion == "covariance" and self.uncertainty is None:
            raise ValueError("fusion='covariance' needs each camera's calibrated uncertainty: --policy-arg "
                             "fusion_calibration=FILE.json (written by `ycb-grasp calibrate-fusion`)")
        if self.uncertainty is not None:  # a mapping or a calibration file: kept as camera -> ViewUncertainty
            object.__setattr__(self, "uncertainty", load_uncertainties(self.uncertainty))
            missing = sorted(set(CAMERAS) - set(self.uncertainty))
            if missing:
                raise ValueError(f"the fusion calibration needs the cameras {list(CAMERAS)}; missing {missing}")
        if not 0.0 <= self.min_score <= 1.0:
            raise ValueError(f"min_score must be a score in [0, 1], got {self.min_score}")
        if int(self.max_looks) != self.max_looks or self.max_looks < 1:
            raise ValueError(f"max_looks must be an integer >= 1 (wrist looks per attempt), got {self.max_looks}")
        if self.max_disagreement is not None and not 0.0 < self.max_disagreement < 1.0:
            raise ValueError(f"max_disagreement is metres in (0, 1) or None (fuse every view), got {self.max_disagreement}")
        if not (0.0 < self.relook_height < 1.0 and 0.0 <= self.clearance < 0.5):
            raise ValueError(f"relook_height (m above the table, in (0, 1)) and clearance (m, in [0, 0.5)) are metres; "
                             f"got {self.relook_height} and {self.clearance}")

    def view_uncertainty(self, camera: str) -> ViewUncertainty | None:
        """``camera``'s calibrated errors; None when the rule does not use them."""
        if self.uncertainty is None or self.fusion != "covariance":
            return None
        if camera not in self.uncertainty:
            raise ValueError(f"no calibrated uncertainty for camera {camera!r}; the calibration has "
                             f"{sorted(self.uncertainty)}")
        return self.uncertainty[camera]


class AttemptViews:
    """One attempt's views, fused (module docstring).

    Args:
        config: the second look's settings.
        target_obj_id: the attempt's target.
        first: the fixed camera's estimates in the world frame.
        reason: why the wrist looks: ``pre_grasp`` (the second look), or a rescue's ``missed`` / ``no_grasp``.
    """

    def __init__(self, config: SecondLookConfig, target_obj_id: int, first: Sequence[WorldEstimate],
                 reason: str = "pre_grasp") -> None:
        self.config, self.target_obj_id, self.reason = config, int(target_obj_id), reason
        self.views: list[list[WorldEstimate]] = [list(first)]
        self.look_indices: list[int] = []  # the env's numbers of the wrist looks (Perception.looks)
        self.target_fused: list[bool] = []  # per wrist look: its estimate of the target entered the fusion

    def add(self, look_index: int, estimates: Sequence[WorldEstimate]) -> None:
        """Add a wrist look's estimates (world frame), the env's look number ``look_index``; estimates that
        disagree with the fixed camera's by more than ``max_disagreement`` are left out."""
        first = {e.obj_id: e for e in self.views[0]}
        limit = self.config.max_disagreement

        def consistent(e: WorldEstimate) -> bool:
            ref = first.get(e.obj_id)
            return limit is None or ref is None or np.linalg.norm(e.T_world_obj[:3, 3] - ref.T_world_obj[:3, 3]) <= limit

        kept = [e for e in estimates if consistent(e)]
        self.views.append(kept)
        self.look_indices.append(int(look_index))
        self.target_fused.append(any(e.obj_id == self.target_obj_id for e in kept))

    @property
    def wrist_looks(self) -> int:
        return len(self.look_indices)

    def fused(self) -> dict[int, WorldEstimate]:
        """obj_id -> the fused estimate of every object some view saw."""
        if self.config.fusion != "compare":
            return fuse_views(self.views, self.config.fusion)
        out = fuse_views(self.views, "weighted")
        compared = next((e for view in reversed(self.views[1:]) for e in view if e.obj_id == self.target_obj_id), None)
        if compared is not None:  # the latest wrist look's target: the better match of its own and the fused pose
            out[self.target_obj_id] = compared
        return out

    def hypotheses(self) -> dict[int, np.ndarray] | None:
        """What the next look gives the estimator to weigh (``compare`` only): {target obj_id: the fused target's
        (4, 4) model -> world}; None for the other rules or before any view saw the target."""
        target = self.target if self.config.fusion == "compare" else None
        return None if target is None else {self.target_obj_id: target.T_world_obj}

    @property
    def target(self) -> WorldEstimate | None:
        """The target's fused estimate (None when no view saw it)."""
        return self.fused().get(self.target_obj_id)

    def last_target_score(self) -> float:
        """The target's score in the latest view (0 when it missed the target or disagreed with the fixed camera)."""
        return next((e.score for e in self.views[-1] if e.obj_id == self.target_obj_id), 0.0)

    def wants_another_look(self) -> bool:
        """The latest wrist look was unsure of the target and the look budget is not spent."""
        return 0 < self.wrist_looks < self.config.max_looks and self.last_target_score() < self.config.min_score

    def confident(self) -> bool:
        """The fused target's score reaches ``min_score``."""
        t = self.target
        return t is not None and t.score >= self.config.min_score

    def relook_pose(self, model: Callable[[int], ObjectModel], table_height: float,
                    tcp_lo: np.ndarray, tcp_hi: np.ndarray, pad_half_height: float) -> np.ndarray | None:
        """TCP position (3,) of the next look (module docstring), within the TCP box ``tcp_lo``..``tcp_hi``;
        None when no view saw the target. ``model(obj_id)`` gives an object's model (for its height)."""
        target = self.target
        if target is None:
            return None
        return self._pose_above(target.T_world_obj[:2, 3], model, table_height, tcp_lo, tcp_hi, pad_half_height)

    def search_pose(self, model: Callable[[int], ObjectModel], table_height: float,
                    tcp_lo: np.ndarray, tcp_hi: np.ndarray, pad_half_height: float,
                    area: tuple[tuple[float, float], tuple[float, float]]) -> np.ndarray:
        """TCP position (3,) of a rescue's first look (module docstring): :meth:`relook_pose` when some view saw
        the target, else above the centroid (table plane) of the estimated objects within ``area`` ((x range,
        y range) m: where objects rest, the workspace's spawn box), or above its centre when none is.
        Other arguments as for :meth:`relook_pose`."""
        if self.target is not None:
            return self.relook_pose(model, table_height, tcp_lo, tcp_hi, pad_half_height)
        (x0, x1), (y0, y1) = area
        seen = [e.T_world_obj[:2, 3] for e in self.fused().values()
                if x0 <= e.T_world_obj[0, 3] <= x1 and y0 <= e.T_world_obj[1, 3] <= y1]
        xy = np.mean(seen, axis=0) if seen else np.array([(x0 + x1) / 2, (y0 + y1) / 2])
        return self._pose_above(xy, model, table_height, tcp_lo, tcp_hi, pad_half_height)

    def _pose_above(self, xy: np.ndarray, model: Callable[[int], ObjectModel], table_height: float,
                    tcp_lo: np.ndarray, tcp_hi: np.ndarray, pad_half_height: float) -> np.ndarray:
        """The look pose above the table point ``xy`` (2,) m: at ``relook_height``, raised to clear the tops."""
        xy = np.clip(xy, tcp_lo[:2], tcp_hi[:2])
        z = table_height + self.config.relook_height
        for e in self.fused().values():
            if np.linalg.norm(e.T_world_obj[:2, 3] - xy) < RELOOK_REACH:
                top = float((model(e.obj_id).vertices @ e.T_world_obj[:3, :3].T + e.T_world_obj[:3, 3])[:, 2].max())
                z = max(z, top + self.config.clearance + pad_half_height)
        return np.array([xy[0], xy[1], float(np.clip(z, tcp_lo[2], tcp_hi[2]))])

    def report(self, decision: str) -> dict:
        """What the attempt's records need of these views (no ground truth): the env's look numbers, the
        fused target (:class:`WorldEstimate` or None), the ``decision`` taken, the first view's score
        of the target (None when it missed it) and the looks' ``reason``."""
        first = next((e.score for e in self.views[0] if e.obj_id == self.target_obj_id), None)
        return {"looks": list(self.look_indices), "fused": self.target, "decision": decision, "first_score": first,
                "target_fused": list(self.target_fused), "reason": self.reason}
