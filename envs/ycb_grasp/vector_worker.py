"""The worker side of :class:`ycb_grasp.vector.BatchedEstimateVecEnv` (no stable-baselines3, no torch).

A spawned worker imports this module, not :mod:`ycb_grasp.vector`: stable-baselines3 imports torch,
which a worker that runs physics and rendering does not need (seconds of start-up and hundreds of MB
per worker). Here: the env factory type, the frame a worker sends, the :class:`RemoteEstimator` that
sends it, and the worker's command loop.
"""

from __future__ import annotations

import functools
import os
import pickle
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from ycb_grasp.estimators import Estimate, PoseEstimator, make_estimator
from ycb_grasp.estimators.base import check_inputs

#: A worker's env factory: the estimator to pass to the env (``estimator=``) -> the (wrapped) env.
EnvFactory = Callable[[PoseEstimator], gym.Env]


@dataclass(frozen=True, eq=False)
class Frame:
    """One image a worker's env wants estimated.

    Attributes:
        rgb: (H, W, 3) uint8 image.
        K: (3, 3) intrinsics, pixels.
        T_world_cam: (4, 4) OpenCV camera -> world (table) frame of the camera that took it, metres.
        target_obj_id: the obj_id the worker's episode looks for (None: the env has none).
    """

    rgb: np.ndarray
    K: np.ndarray
    T_world_cam: np.ndarray
    target_obj_id: int | None = None


class RemoteEstimator(PoseEstimator):
    """The estimator of a worker's env in :class:`BatchedEstimateVecEnv`: each ``estimate`` is a request
    to the main process (over ``conn``), which answers with the raw estimates of the frame and the
    seconds of the batch call that computed them (:attr:`last_latency`)."""

    name = "remote"

    def __init__(self, conn: Any) -> None:
        self._conn = conn
        self._env: Any = None

    def bind(self, env: gym.Env) -> None:
        self._env = env.unwrapped

    def estimate(self, rgb: np.ndarray, K: np.ndarray) -> list[Estimate]:
        check_inputs(rgb, K)
        if self._env is None:
            raise RuntimeError("a RemoteEstimator estimates the frames of the env it is bound to: bind(env) first")
        self._conn.send(("frame", Frame(rgb, np.asarray(K, dtype=np.float64), self.camera_pose(self._env.T_world_cam),
                                        self.task_target(self._env))))
        kind, payload = self._conn.recv()
        if kind != "estimates":
            raise RuntimeError(f"the vector env's estimator failed on this frame:\n{payload}")
        estimates, self.last_latency = payload
        return estimates


def batchable(estimator: PoseEstimator) -> bool:
    """Whether one instance of ``estimator`` in the main process can serve every worker: it reads no
    ground truth, needs no env's own scene (``renders_scene``) and keeps no per-episode randomness (it does
    not override ``reset``); the episode's target comes with each frame."""
    return (not estimator.uses_ground_truth and not estimator.renders_scene
            and type(estimator).reset is PoseEstimator.reset)


def _make_pose_env(env_kwargs: dict[str, Any], estimator: PoseEstimator) -> gym.Env:
    import ycb_grasp

    return gym.make(ycb_grasp.ENV_ID, obs_mode="pose", estimator=estimator, **env_kwargs)


def pose_env_factory(**env_kwargs: Any) -> EnvFactory:
    """A picklable :data:`EnvFactory`: ``gym.make("YCBGrasp-v0", obs_mode="pose", estimator=<given>, **env_kwargs)``."""
    if {"obs_mode", "estimator", "estimator_kwargs"} & set(env_kwargs):
        raise ValueError("pose_env_factory sets obs_mode='pose' and the estimator itself; drop "
                         f"{sorted({'obs_mode', 'estimator', 'estimator_kwargs'} & set(env_kwargs))}")
    return functools.partial(_make_pose_env, dict(env_kwargs))


def _check_env(env: Any, estimator: PoseEstimator) -> None:
    if not isinstance(env, gym.Env):
        raise ValueError(f"an env factory must return a gymnasium Env, got {type(env).__name__}")
    u = env.unwrapped
    if getattr(u, "obs_mode", None) != "pose" or getattr(u, "perception", None) is None:
        raise ValueError("BatchedEstimateVecEnv needs YCBGrasp pose envs (obs_mode='pose'); the factory built "
                         f"{type(u).__name__} with obs_mode={getattr(u, 'obs_mode', None)!r}")
    if u.perception.estimator is not estimator:
        raise ValueError("the env factory must build its env with the estimator it is given (estimator=<the "
                         f"argument>); its env uses {type(u.perception.estimator).__name__} instead")


def _set_threads(threads: int | None) -> None:
    """Thread counts of a worker, set before anything starts a thread pool (a spawned worker is fresh)."""
    if threads is not None:
        for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "LP_NUM_THREADS"):
            os.environ[var] = str(threads)


def _is_wrapped(env: gym.Env, wrapper_class: type) -> bool:
    while isinstance(env, gym.Wrapper):
        if isinstance(env, wrapper_class):
            return True
        env = env.env
    return False


#: The commands of :func:`worker`'s loop (SubprocVecEnv's).
WORKER_COMMANDS = ("step", "reset", "render", "close", "env_method", "get_attr", "has_attr", "set_attr", "is_wrapped")


def worker(remote: Any, parent_remote: Any, factory: bytes, in_worker: tuple[str, dict] | None,
           threads: int | None) -> None:
    """A worker's loop (the process target): SubprocVecEnv's commands and results; ``("frame", Frame)`` requests go out from
    inside ``env.step`` / ``env.reset`` (the RemoteEstimator). Every answer is ``(kind, payload)``."""
    parent_remote.close()
    _set_threads(threads)
    try:
        estimator = RemoteEstimator(remote) if in_worker is None else make_estimator(in_worker[0], **in_worker[1])
        env = pickle.loads(factory)(estimator)  # a cloudpickle of the factory
        _check_env(env, estimator)
        remote.send(("result", (env.observation_space, env.action_space, env.unwrapped.T_world_cam.copy(),
                                float(env.unwrapped.table_height))))
    except Exception:
        remote.send(("error", traceback.format_exc()))
        remote.close()
        return
    reset_info: dict[str, Any] = {}
    while True:
        try:
            cmd, data = remote.recv()
        except (EOFError, KeyboardInterrupt):
            break
        try:
            if cmd == "step":
                observation, reward, terminated, truncated, info = env.step(data)
                done = terminated or truncated
                info["TimeLimit.truncated"] = truncated and not terminated
                if done:  # as SubprocVecEnv: keep the final observation, then reset
                    info["terminal_observation"] = observation
                    observation, reset_info = env.reset()
                out: Any = (observation, reward, done, info, reset_info)
            elif cmd == "reset":
                observation, reset_info = env.reset(seed=data[0], **({"options": data[1]} if data[1] else {}))
                out = (observation, reset_info)
            elif cmd == "render":
                out = env.render()
            elif cmd == "close":
                env.close()
                estimator.close()
                remote.send(("result", None))
                break
            elif cmd == "env_method":
                out = env.get_wrapper_attr(data[0])(*data[1], **data[2])
            elif cmd == "get_attr":
                out = env.get_wrapper_attr(data)
            elif cmd == "has_attr":
                try:
                    env.get_wrapper_attr(data)
                    out = True
                except AttributeError:
                    out = False
            elif cmd == "set_attr":
                out = setattr(env, data[0], data[1])
            elif cmd == "is_wrapped":
                out = _is_wrapped(env, data)
            else:
                raise ValueError(f"unknown worker command {cmd!r}; the worker takes {WORKER_COMMANDS}")
            remote.send(("result", out))
        except Exception:
            remote.send(("error", traceback.format_exc()))
    remote.close()


