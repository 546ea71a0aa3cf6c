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

Views: by default an image comes from the env's fixed camera (``env.T_world_cam``). An image taken by
another camera (the wrist camera) is estimated under :meth:`PoseEstimator.view` (or
:meth:`PoseEstimator.set_view`) with that camera's (4, 4) OpenCV camera -> world pose, metres: the
ground-truth estimators then return the objects' poses in that camera's frame (``noisy`` adds its
noise in that frame, ``offset`` its table-frame error through that camera's rotation), and the
learned ones put their support plane under that camera. Estimators that read no camera pose (they
estimate from the image and ``K`` alone) need nothing more: their poses are always in the frame of
the camera that took the image.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

import numpy as np

from ycb_grasp.sim.camera import invert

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


def check_batch(images: Sequence[np.ndarray], Ks: np.ndarray | Sequence[np.ndarray],
                views: Sequence[np.ndarray | None] | None = None
                ) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray | None]]:
    """The inputs of :meth:`PoseEstimator.estimate_batch` as three lists of one entry per image.

    ``images``: a non-empty sequence of (H, W, 3) uint8 images (or a (B, H, W, 3) array); ``Ks``: one
    (3, 3) matrix for all or one per image; ``views``: None, or one (4, 4) camera -> world pose (or
    None) per image. ValueError naming the entry that is wrong otherwise.
    """
    images = list(images) if not isinstance(images, np.ndarray) or images.ndim == 4 else None
    if not images:
        raise ValueError("estimate_batch needs a non-empty sequence of (H, W, 3) uint8 images or a (B, H, W, 3) array")
    K_array = np.asarray(Ks, dtype=np.float64)
    Ks = [K_array] * len(images) if K_array.shape == (3, 3) else list(K_array)
    if len(Ks) != len(images):
        raise ValueError(f"estimate_batch got {len(images)} images and {len(Ks)} camera matrices: give one K "
                         "for all or one per image")
    views = [None] * len(images) if views is None else list(views)
    if len(views) != len(images):
        raise ValueError(f"estimate_batch got {len(images)} images and {len(views)} views: give one per image or none")
    for i, (rgb, K) in enumerate(zip(images, Ks)):
        try:
            check_inputs(rgb, K)
        except ValueError as err:
            raise ValueError(f"image {i} of the batch: {err}") from err
    return images, Ks, [None if v is None else check_view(v) for v in views]


def check_targets(targets: Sequence[int | None] | None, n: int) -> list[int | None]:
    """One target obj_id (or None) per image of a batch of ``n``; ValueError on another count."""
    if targets is None:
        return [None] * n
    targets = list(targets)
    if len(targets) != n:
        raise ValueError(f"targets: one obj_id (or None) per image; got {len(targets)} for {n} images")
    return [None if t is None else int(t) for t in targets]


#: How far from orthonormal a hypothesis's rotation may be: estimates of float32 networks are off by ~1e-6.
HYPOTHESIS_ATOL = 1e-4


def check_view(T_world_cam: np.ndarray, what: str = "a view's camera -> world transform T_world_cam",
               atol: float = 1e-6) -> np.ndarray:
    """``T_world_cam`` as a (4, 4) float64 copy; ValueError (naming ``what``) unless it is a finite rigid transform
    (its rotation orthonormal with det +1 to within ``atol``)."""
    T = np.array(T_world_cam, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise ValueError(f"{what} must be a (4, 4) transform (metres), got shape {T.shape}"
                         + ("" if T.shape != (4, 4) else " with NaN or inf"))
    R = T[:3, :3]
    if not (np.allclose(R.T @ R, np.eye(3), atol=atol) and np.isclose(np.linalg.det(R), 1.0, atol=atol)
            and np.allclose(T[3], [0, 0, 0, 1])):
        raise ValueError(f"{what} must be a rigid transform (orthonormal rotation with det +1, last row "
                         f"[0, 0, 0, 1]); got {T.tolist()}")
    return T


class PoseEstimator(ABC):
    """Image + intrinsics -> object poses in the camera frame.

    Subclasses set :attr:`name` and implement :meth:`estimate`; ground-truth estimators set
    :attr:`uses_ground_truth` and override :meth:`bind`. An estimator that reads a camera pose
    reads :meth:`camera_pose` (the view's, else the env's fixed camera's).
    """

    name: ClassVar[str]
    uses_ground_truth: ClassVar[bool] = False
    #: Whether the estimates depend on the episode's target (the obj_id the task looks for, never object
    #: state): :meth:`task_target` during a batch, else the bound env's ``target_obj_id``. A vector env
    #: then passes each frame's target to :meth:`estimate_batch`.
    reads_target: bool = False
    #: Whether the estimates need the bound env's own compiled scene (never its state), e.g. to render it
    #: (render-and-compare refinement): one instance then cannot serve several envs, and a vector env
    #: builds one per worker.
    renders_scene: bool = False
    #: The obj_id the images of a :meth:`target` block are for; None = the bound env's target.
    target_obj_id_override: int | None = None
    #: (4, 4) OpenCV camera -> world pose (m) of the camera whose images are estimated now
    #: (:meth:`set_view`); None = the bound env's fixed camera (the default).
    view_T_world_cam: np.ndarray | None = None
    #: obj_id -> (4, 4) model -> world pose (m): earlier views' estimates of objects in the images of a
    #: :meth:`hypotheses` block (None: none given).
    hypotheses_world: dict[int, np.ndarray] | None = None
    #: Whether :meth:`estimate` weighs the :meth:`hypotheses` against the image (render-and-compare: the
    #: ``yolopose`` estimators with ``refine=True``); the others ignore them.
    compares_hypotheses: bool = False
    #: Seconds the last :meth:`estimate` took where it was computed, for an estimator whose estimates are
    #: computed elsewhere (:class:`ycb_grasp.vector.RemoteEstimator`: the vector env's batch call in its
    #: main process); None (the default): the caller times the call itself.
    last_latency: float | None = None

    def set_view(self, T_world_cam: np.ndarray | None) -> None:
        """Estimate the next images as taken by the camera at ``T_world_cam`` ((4, 4) OpenCV camera ->
        world, metres); None = the env's fixed camera again."""
        self.view_T_world_cam = None if T_world_cam is None else check_view(T_world_cam)

    @contextmanager
    def view(self, T_world_cam: np.ndarray) -> Iterator["PoseEstimator"]:
        """``with estimator.view(T_world_wrist): estimator.estimate(rgb_wrist, K_wrist)``: the images of the
        block come from the camera at ``T_world_cam`` ((4, 4) camera -> world, m); the previous view after it."""
        previous = self.view_T_world_cam
        self.set_view(T_world_cam)
        try:
            yield self
        finally:
            self.view_T_world_cam = previous

    @contextmanager
    def target(self, obj_id: int | None) -> Iterator["PoseEstimator"]:
        """``with estimator.target(obj_id): estimator.estimate(rgb, K)``: the images of the block are for a task
        that looks for ``obj_id`` (None: the bound env's target); the previous one after it."""
        previous = self.target_obj_id_override
        self.target_obj_id_override = None if obj_id is None else int(obj_id)
        try:
            yield self
        finally:
            self.target_obj_id_override = previous

    @contextmanager
    def hypotheses(self, poses_world: dict[int, np.ndarray] | None) -> Iterator["PoseEstimator"]:
        """``with estimator.view(T_world_wrist), estimator.hypotheses({obj_id: T_world_obj}): estimator.estimate(...)``:
        earlier estimates of objects ((4, 4) model -> world, m), which an estimator that
        :attr:`compares_hypotheses` weighs against the block's images (the rest ignore them); the previous ones after it."""
        previous = self.hypotheses_world
        self.hypotheses_world = None if poses_world is None else {int(k): check_view(v, f"hypothesis of obj_id {k} (model -> world)",
                                                                           HYPOTHESIS_ATOL)
                                                                for k, v in poses_world.items()}
        try:
            yield self
        finally:
            self.hypotheses_world = previous

    def task_target(self, env: Any) -> int | None:
        """The obj_id the current images are for: the :meth:`target` block's, else ``env.target_obj_id`` (None
        without an env or a target)."""
        if self.target_obj_id_override is not None:
            return self.target_obj_id_override
        target = getattr(env, "target_obj_id", None)
        return None if target is None else int(target)

    def camera_pose(self, fixed_T_world_cam: np.ndarray) -> np.ndarray:
        """(4, 4) camera -> world of the camera that took the image: the view's, else ``fixed_T_world_cam``."""
        return self.view_T_world_cam if self.view_T_world_cam is not None else np.asarray(fixed_T_world_cam, np.float64)

    def bind(self, env: "gym.Env") -> None:
        """Attach to the env that renders the images (ground-truth estimators read its state)."""

    def reset(self, seed: int | None = None) -> None:
        """Start an episode; an int ``seed`` reseeds per-episode randomness (None: continue)."""

    @abstractmethod
    def estimate(self, rgb: np.ndarray, K: np.ndarray) -> list[Estimate]:
        """Estimates for one (H, W, 3) uint8 RGB image with intrinsics ``K`` (3, 3, pixels)."""

    def estimate_batch(self, images: Sequence[np.ndarray], Ks: np.ndarray | Sequence[np.ndarray],
                       views: Sequence[np.ndarray | None] | None = None,
                       targets: Sequence[int | None] | None = None) -> list[list[Estimate]]:
        """Estimates for several images at once, e.g. the frames of a vector env's cameras.

        Args:
            images: B (H, W, 3) uint8 RGB images (sizes may differ) or a (B, H, W, 3) array.
            Ks: one (3, 3) intrinsics matrix (pixels) for all, or one per image.
            views: per image, the (4, 4) OpenCV camera -> world pose (m) of the camera that took it
                (:meth:`view`), or None for the current view; None = the current view for all.
            targets: per image, the obj_id its task looks for (:meth:`target`; read by estimators with
                :attr:`reads_target`), or None for the bound env's; None = the bound env's for all.

        Returns:
            One list of estimates per image, as :meth:`estimate` returns them. This default
            estimates the images one by one; the learned estimators override it with one network
            call for the batch (``yolopose``).
        """
        images, Ks, views = check_batch(images, Ks, views)
        targets = check_targets(targets, len(images))
        out = []
        for rgb, K, view, target in zip(images, Ks, views, targets):
            with self.target(target):
                if view is None:
                    out.append(self.estimate(rgb, K))
                else:
                    with self.view(view):
                        out.append(self.estimate(rgb, K))
        return out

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

    def object_pose_world(self, i: int) -> np.ndarray:
        """(4, 4) model frame -> world (table) frame of object index ``i`` (read under a view)."""
        ...


class GroundTruthEstimator(PoseEstimator):
    """Base of the estimators that read the spawned objects' poses from a bound YCBGrasp env."""

    uses_ground_truth = True

    def __init__(self) -> None:
        self._env: GroundTruthSource | None = None

    def bind(self, env: "gym.Env") -> None:
        self._env = env.unwrapped

    def _bound(self) -> GroundTruthSource:
        if self._env is None:
            raise RuntimeError(f"the {self.name!r} estimator reads ground truth: call bind(env) first "
                               "(YCBGraspEnv(obs_mode='pose', estimator=...) does it)")
        return self._env

    def ground_truth(self) -> list[Estimate]:
        """Exact poses (score 1) of the spawned objects in the frame of the view's camera (the env's fixed
        camera by default), in obj_id order."""
        env = self._bound()
        if self.view_T_world_cam is None:
            poses = [env.object_pose_cam(int(i)) for i in env.active]
        else:
            T_cam_world = invert(self.view_T_world_cam)
            poses = [T_cam_world @ env.object_pose_world(int(i)) for i in env.active]
        return [Estimate(env.object_models[int(i)].obj_id, 1.0, T[:3, :3], T[:3, 3]) for i, T in zip(env.active, poses)]

    def T_world_cam(self) -> np.ndarray:
        """(4, 4) camera -> world of the camera the estimates are in: the view's, else the bound env's fixed camera."""
        return self.camera_pose(self._bound().T_world_cam)

