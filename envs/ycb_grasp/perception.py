"""The env's pose-estimation step (``obs_mode="pose"``): run an estimator on the camera image and
score its estimate of the target against the ground truth.

:class:`Perception` owns (or borrows) the estimator, keeps the slots of the last estimate
(:func:`ycb_grasp.observations.select_slots`), the target's estimate, its ADD / ADD-S (m) and the
wall-clock latency of the ``estimate`` call (s).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import numpy as np

from ycb_grasp.estimators import Estimate, PoseEstimator, make_estimator
from ycb_grasp.observations import pose_errors, select_slots

if TYPE_CHECKING:
    import gymnasium as gym

#: Model points per object for the target's ADD / ADD-S (seeded, so every process scores alike).
SCORING_POINTS = 1500


class Perception:
    """An estimator in the loop of one env.

    Args:
        estimator: a registered estimator name (default ``"oracle"``) or a :class:`PoseEstimator`
            instance (borrowed: :meth:`close` leaves it open).
        kwargs: keyword arguments of ``make_estimator`` when ``estimator`` is a name.
        every_step: run after every env step too, not only at reset.
        env: the env whose images it sees (bound to the estimator).
        num_slots: the observation's object slots (the best estimates kept).
    """

    def __init__(self, estimator: str | PoseEstimator | None, kwargs: dict[str, Any] | None, every_step: bool,
                 env: "gym.Env", num_slots: int) -> None:
        self.owns_estimator = not isinstance(estimator, PoseEstimator)
        if isinstance(estimator, PoseEstimator):
            if kwargs:
                raise ValueError("estimator_kwargs only apply to an estimator given by name, not an instance")
            self.estimator = estimator
        elif estimator is None or isinstance(estimator, str):
            self.estimator = make_estimator(estimator or "oracle", **(kwargs or {}))
        else:
            raise ValueError(f"estimator must be a name or a PoseEstimator instance, got {type(estimator).__name__}")
        self.estimator.bind(env)
        self.every_step, self.num_slots = bool(every_step), int(num_slots)
        self.estimates: list[Estimate] = []
        self.target_estimate: Estimate | None = None
        self.latency = float("nan")  # seconds of the last estimate() call
        self.info: dict[str, Any] = {}
        self._points: dict[int, np.ndarray] = {}  # obj_id -> (P, 3) model points, m

    def reset(self, seed: int | None) -> None:
        """Start an episode (reseeds the estimator's per-episode randomness)."""
        self.estimator.reset(seed)

    def run(self, rgb: np.ndarray, K: np.ndarray, target_obj_id: int, T_cam_target: np.ndarray,
            target_model: Any) -> None:
        """Estimate on ``rgb`` (H, W, 3) uint8 with ``K`` (3, 3); score the target's estimate against
        ``T_cam_target`` (4, 4, model -> camera) using points of ``target_model`` (an ObjectModel)."""
        start = time.perf_counter()
        raw = self.estimator.estimate(rgb, K)
        self.latency = time.perf_counter() - start
        self.estimates = select_slots(raw, self.num_slots)
        self.target_estimate = next((e for e in self.estimates if e.obj_id == target_obj_id), None)
        if target_obj_id not in self._points:
            self._points[target_obj_id] = target_model.sample_points(SCORING_POINTS, seed=0)
        add_m, add_s_m = pose_errors(self._points[target_obj_id], T_cam_target[:3, :3], T_cam_target[:3, 3],
                                     self.target_estimate)
        self.info = {"target_detected": self.target_estimate is not None, "target_add": add_m,
                     "target_add_s": add_s_m}

    def close(self) -> None:
        """Close the estimator if this object built it."""
        if self.owns_estimator:
            self.estimator.close()
