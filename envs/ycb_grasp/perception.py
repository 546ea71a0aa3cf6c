"""The env's pose-estimation step (``obs_mode="pose"``): run an estimator on the camera image and
score its estimate of the target against the ground truth.

:class:`Perception` owns (or borrows) the estimator, keeps the slots of the last estimate
(:func:`ycb_grasp.observations.select_slots`), the target's estimate, its ADD / ADD-S (m) and the
wall-clock latency of the ``estimate`` call (s); an estimator that computes its estimates elsewhere
(:class:`ycb_grasp.vector.RemoteEstimator`: one estimator in a vector env's main process) reports that
call's seconds itself (:attr:`~ycb_grasp.estimators.base.PoseEstimator.last_latency`).

Looks from another camera (:meth:`Perception.look`, e.g. the wrist camera's second look) run the
estimator under that camera's view (:meth:`~ycb_grasp.estimators.base.PoseEstimator.view`) without
touching the slots: the caller gets the estimates (:class:`Look`, no ground truth in it), and the
scores of each look (:class:`LookScore`: the target's ADD / ADD-S, visible fraction, score) stay
here with the target's true pose at that moment, so :meth:`Perception.score_world` can score a pose
fused from several looks against the same truth.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ycb_grasp.estimators import Estimate, PoseEstimator, make_estimator
from ycb_grasp.observations import pose_errors, select_slots
from ycb_grasp.sim.camera import invert

if TYPE_CHECKING:
    import gymnasium as gym

#: Model points per object for the target's ADD / ADD-S (seeded, so every process scores alike).
SCORING_POINTS = 1500


@dataclass(frozen=True, eq=False)
class Look:
    """What one look from a camera other than the fixed one gave (what a robot would know).

    Attributes:
        index: its number among the episode's looks (:attr:`Perception.looks`).
        camera: the camera's name (``"wrist"``).
        T_world_cam: (4, 4) OpenCV camera -> world (table) frame of the image, metres.
        estimates: the best estimate per obj_id (:func:`~ycb_grasp.observations.select_slots`), in that
            camera's frame.
        target_estimate: the estimate of the target's obj_id among them, or None.
        latency: wall-clock seconds of the ``estimate`` call.
    """

    index: int
    camera: str
    T_world_cam: np.ndarray
    estimates: list[Estimate]
    target_estimate: Estimate | None
    latency: float


@dataclass(frozen=True)
class LookScore:
    """How good one look's estimate of the target was (ground truth: for records, not for policies).

    Attributes:
        camera: the camera's name.
        target_visib_fract: the target's visible fraction in that image (0..1).
        detected: the estimator returned the target's obj_id.
        score: that estimate's score (None when missed).
        add, add_s: its ADD / ADD-S against the truth at the time of the look, metres (inf when missed).
        latency_s: wall-clock seconds of the ``estimate`` call.
    """

    camera: str
    target_visib_fract: float
    detected: bool
    score: float | None
    add: float
    add_s: float
    latency_s: float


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
        self.looks: list[LookScore] = []  # this episode's looks from other cameras
        self._look_truth: list[tuple[int, np.ndarray]] = []  # (target obj_id, (4, 4) model -> world) per look

    def reset(self, seed: int | None) -> None:
        """Start an episode (reseeds the estimator's per-episode randomness; forgets the looks)."""
        self.estimator.reset(seed)
        self.looks, self._look_truth = [], []

    def scoring_points(self, obj_id: int, model: Any) -> np.ndarray:
        """(SCORING_POINTS, 3) points of ``model`` (an ObjectModel of ``obj_id``), model frame, m: what ADD is
        averaged over (cached)."""
        if obj_id not in self._points:
            self._points[obj_id] = model.sample_points(SCORING_POINTS, seed=0)
        return self._points[obj_id]

    def run(self, rgb: np.ndarray, K: np.ndarray, target_obj_id: int, T_cam_target: np.ndarray,
            target_model: Any) -> None:
        """Estimate on ``rgb`` (H, W, 3) uint8 with ``K`` (3, 3); score the target's estimate against
        ``T_cam_target`` (4, 4, model -> camera) using points of ``target_model`` (an ObjectModel)."""
        start = time.perf_counter()
        raw = self.estimator.estimate(rgb, K)
        self.latency = self._elapsed(start)
        self.estimates = select_slots(raw, self.num_slots)
        self.target_estimate = next((e for e in self.estimates if e.obj_id == target_obj_id), None)
        add_m, add_s_m = pose_errors(self.scoring_points(target_obj_id, target_model), T_cam_target[:3, :3],
                                     T_cam_target[:3, 3], self.target_estimate)
        self.info = {"target_detected": self.target_estimate is not None, "target_add": add_m,
                     "target_add_s": add_s_m}

    def look(self, camera: str, rgb: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray, target_obj_id: int,
             T_world_target: np.ndarray, target_model: Any, visible_fraction: float,
             hypotheses: dict[int, np.ndarray] | None = None) -> Look:
        """Estimate on an image of another camera without changing the slots; score and keep the target's estimate.

        Args:
            camera: the camera's name (``"wrist"``).
            rgb, K: its (H, W, 3) uint8 image and (3, 3) intrinsics, pixels.
            T_world_cam: (4, 4) camera -> world of that image, metres (the estimator's view).
            target_obj_id, T_world_target, target_model: the target and its true (4, 4) model -> world
                pose now (for the score only), its ObjectModel.
            visible_fraction: the target's visible fraction in that image.
            hypotheses: obj_id -> (4, 4) model -> world: earlier estimates for the estimator to weigh against
                the image (:meth:`~ycb_grasp.estimators.base.PoseEstimator.hypotheses`), or None.
        """
        start = time.perf_counter()
        with self.estimator.view(T_world_cam), self.estimator.hypotheses(hypotheses):
            raw = self.estimator.estimate(rgb, K)
        latency = self._elapsed(start)
        estimates = select_slots(raw, self.num_slots)
        target = next((e for e in estimates if e.obj_id == target_obj_id), None)
        T_cam_target = invert(np.asarray(T_world_cam, dtype=np.float64)) @ T_world_target
        add_m, add_s_m = pose_errors(self.scoring_points(target_obj_id, target_model), T_cam_target[:3, :3],
                                     T_cam_target[:3, 3], target)
        self.looks.append(LookScore(camera, float(visible_fraction), target is not None,
                                    None if target is None else target.score, add_m, add_s_m, latency))
        self._look_truth.append((int(target_obj_id), np.array(T_world_target, dtype=np.float64)))
        return Look(len(self.looks) - 1, camera, np.array(T_world_cam, dtype=np.float64), estimates, target, latency)

    def _elapsed(self, start: float) -> float:
        """Seconds of the ``estimate`` call begun at ``perf_counter()`` time ``start``, or the estimator's
        own :attr:`~ycb_grasp.estimators.base.PoseEstimator.last_latency` when it reports one (an estimate
        computed in another process: the time of the call that computed it, not the wait for it)."""
        reported = self.estimator.last_latency
        return time.perf_counter() - start if reported is None else float(reported)

    def score_world(self, look: int, T_world_estimate: np.ndarray | None) -> tuple[float, float]:
        """(ADD, ADD-S) in metres of a (4, 4) model -> world pose of that look's target against its truth at
        look number ``look`` ((inf, inf) for None); e.g. a pose fused from the fixed camera's and the looks'
        estimates."""
        obj_id, T_true = self._look_truth[look]
        estimate = None
        if T_world_estimate is not None:
            T = np.asarray(T_world_estimate, dtype=np.float64)
            estimate = Estimate(obj_id, 1.0, T[:3, :3], T[:3, 3])
        return pose_errors(self._points[obj_id], T_true[:3, :3], T_true[:3, 3], estimate)

    def errors(self, truths: dict[int, tuple[np.ndarray, Any]]) -> dict[int, float | None]:
        """ADD (m) of the current estimate of each obj_id in ``truths`` (obj_id -> ((4, 4) model -> camera
        truth, its ObjectModel)); None where the estimator returned no estimate of it."""
        estimates = {e.obj_id: e for e in self.estimates}
        out: dict[int, float | None] = {}
        for obj_id, (T, model) in truths.items():
            e = estimates.get(obj_id)
            out[obj_id] = None if e is None else pose_errors(self.scoring_points(obj_id, model), T[:3, :3], T[:3, 3], e)[0]
        return out

    def close(self) -> None:
        """Close the estimator if this object built it."""
        if self.owns_estimator:
            self.estimator.close()
