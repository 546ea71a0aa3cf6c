"""The pose-estimator interface of the env's ``obs_mode="pose"`` and the closed-loop evaluation.

A :class:`PoseEstimator` turns one camera image and its intrinsics into a list of
:class:`Estimate` (obj_id, score, R, t). Frames and units: ``R`` (3, 3) rotates the object's
model frame (bbox-centred, :class:`ycb_grasp.sim.objects.ObjectModel`) into the OpenCV camera frame
(x right, y down, z forward); ``t`` (3,) is the model origin in the camera frame, metres.

Estimators that read the simulator's ground truth (``uses_ground_truth = True``: ``oracle``,
``noisy``) get the env through :meth:`PoseEstimator.bind` and read the spawned objects' poses
from it (:class:`GroundTruthSource`). Learned ones estimate from the image and ``K``; at bind
time they may take what a robot knows before it looks (the object meshes, the camera pose and
the table plane, e.g. for support-plane refinement), never the objects' state. :meth:`PoseEstimator.reset` reseeds
per-episode randomness, so the same episode seed gives the same estimates in any process.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

import numpy as np

if TYPE_CHECKING:
    import gymnasium as gym


@dataclass(frozen=True, eq=False)
class Estimate:
    """One estimated object pose in the camera frame.

    Attributes:
        obj_id: YCB-Video obj_id, 1..21.
        score: confidence in [0, 1] (1 for ground-truth estimators).
        R: (3, 3) rotation model frame -> camera frame.
        t: (3,) model origin in the camera frame, metres.
    """

    obj_id: int
    score: float
    R: np.ndarray
    t: np.ndarray

    def __post_init__(self) -> None:
        R = np.asarray(self.R, dtype=np.float64)
        t = np.asarray(self.t, dtype=np.float64).reshape(-1)
        if R.shape != (3, 3) or t.shape != (3,):
            raise ValueError(f"an Estimate needs R of shape (3, 3) and t of shape (3,); got {R.shape} and {t.shape}")
        if not (np.isfinite(R).all() and np.isfinite(t).all()):
            raise ValueError(f"Estimate of obj_id {self.obj_id} contains NaN or inf (R={R.tolist()}, t={t.tolist()})")
        if not 1 <= int(self.obj_id) <= 21:
            raise ValueError(f"Estimate obj_id must be a YCB-V obj_id in 1..21, got {self.obj_id}")
        if not 0.0 <= float(self.score) <= 1.0:
            raise ValueError(f"Estimate score must be in [0, 1], got {self.score}")
        object.__setattr__(self, "obj_id", int(self.obj_id))
        object.__setattr__(self, "score", float(self.score))
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", t)


def as_estimate(item: Any) -> Estimate:
    """An :class:`Estimate` from any object with ``obj_id``, ``score``, ``R``, ``t`` (e.g. a yolopose Detection)."""
    if isinstance(item, Estimate):
        return item
    try:
        return Estimate(item.obj_id, item.score, item.R, item.t)
    except AttributeError as err:
        raise TypeError(f"an estimator must return objects with obj_id, score, R (3, 3) and t (3,); "
                        f"got {type(item).__name__} ({err})") from err


def check_inputs(rgb: np.ndarray, K: np.ndarray) -> None:
    """Raise ``ValueError`` unless ``rgb`` is an (H, W, 3) uint8 image and ``K`` a (3, 3) pinhole matrix."""
    if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        desc = f"{rgb.dtype} {rgb.shape}" if isinstance(rgb, np.ndarray) else type(rgb).__name__
        raise ValueError(f"rgb must be an (H, W, 3) uint8 image, got {desc}")
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0 or not np.allclose(K[2], [0, 0, 1]):
        raise ValueError(f"K must be a (3, 3) pinhole matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]] (pixels), got {K.tolist()}")


class PoseEstimator(ABC):
    """Image + intrinsics -> object poses in the camera frame.

    Subclasses set :attr:`name` and implement :meth:`estimate`; ground-truth estimators set
    :attr:`uses_ground_truth` and override :meth:`bind`.
    """

    name: ClassVar[str]
    uses_ground_truth: ClassVar[bool] = False

    def bind(self, env: "gym.Env") -> None:
        """Attach to the env that renders the images (ground-truth estimators read its state)."""

    def reset(self, seed: int | None = None) -> None:
        """Start an episode; an int ``seed`` reseeds per-episode randomness (None: continue)."""

    @abstractmethod
    def estimate(self, rgb: np.ndarray, K: np.ndarray) -> list[Estimate]:
        """Estimates for one (H, W, 3) uint8 RGB image with intrinsics ``K`` (3, 3, pixels)."""

    def close(self) -> None:
        """Free resources (models, sessions); the default holds none."""


class GroundTruthSource(Protocol):
    """What a ground-truth estimator reads of a bound env (``env.unwrapped``)."""

    active: np.ndarray  # object indices spawned this episode
    object_models: Sequence[Any]  # ObjectModel per object index (``.obj_id``)
    target_obj_id: int  # obj_id of the episode's target (``offset`` moves only its pose)
    T_world_cam: np.ndarray  # (4, 4) OpenCV camera -> world (table) frame, m

    def object_pose_cam(self, i: int) -> np.ndarray:
        """(4, 4) model frame -> OpenCV camera frame of object index ``i``."""
        ...


class GroundTruthEstimator(PoseEstimator):
    """Base of the estimators that read the spawned objects' poses from a bound YCBGrasp env."""

    uses_ground_truth = True

    def __init__(self) -> None:
        self._env: GroundTruthSource | None = None

    def bind(self, env: "gym.Env") -> None:
        self._env = env.unwrapped

    def ground_truth(self) -> list[Estimate]:
        """Exact poses (score 1) of the spawned objects, in obj_id order."""
        if self._env is None:
            raise RuntimeError(f"the {self.name!r} estimator reads ground truth: call bind(env) first "
                               "(YCBGraspEnv(obs_mode='pose', estimator=...) does it)")
        env = self._env
        out = []
        for i in env.active:
            T = env.object_pose_cam(int(i))
            out.append(Estimate(env.object_models[int(i)].obj_id, 1.0, T[:3, :3], T[:3, 3]))
        return out
