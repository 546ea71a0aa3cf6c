"""Target-centric grasp-mode interface for learned policies: a flat observation of the target's
*estimate* and an action relative to it.

Observation (37,) float32: [detected (1), estimated target position in the table frame (3, m),
R_world_obj row-major (9), the target model's bounding-box size (3, m), one-hot obj_id (21)];
all zeros but the one-hot when the estimator missed the target. Action (4,) in [-1, 1]: dx, dy
(x :data:`OFFSET` m, table frame, around the estimated centre; around the table centre when
missed), yaw (x pi/2 rad), TCP height (-1..1 -> 0.022..0.25 m above the table).

:class:`TargetGraspWrapper` applies it to a ``grasp``-mode pose env (for training, e.g. with
SB3); :class:`ycb_grasp.policies.api.SB3GraspPolicy` uses the same two functions to act in
``ycb-grasp evaluate``. :func:`estimate_features` describes any slot's estimate the same way;
:mod:`ycb_grasp.policies.clear_grasp` uses it, and :func:`env_action`, for every object of the
clear task.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ycb_grasp.control.grasp import GraspCommand

OFFSET = 0.03  # metres: reach of the (dx, dy) action around the estimated target centre
N_CLASSES = 21
FEATURES = 1 + 3 + 9 + 3 + N_CLASSES


def check_pose_grasp_env(env: gym.Env) -> None:
    u = env.unwrapped
    if u.obs_mode != "pose" or u.control_mode != "grasp":
        raise ValueError(f"the target-centric grasp interface needs obs_mode='pose' and control_mode='grasp'; "
                         f"got {u.obs_mode!r} and {u.control_mode!r}")


def estimate_features(obs: dict[str, Any], slot: int, obj_id: int, T_world_cam: np.ndarray,
                      extents: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """(37,) float32 features of the estimate in ``slot`` of a pose observation, and its (2,) centre.

    Args:
        obs: the env's ``obs_mode="pose"`` observation (``obj_mask``, ``obj_rot``, ``obj_pos``; flat or
            (S, 9) / (S, 3) slots).
        slot: the slot to describe; ``slot >= S`` or an empty slot = not detected.
        obj_id: the class for the one-hot (1..21; 0 = none).
        T_world_cam: (4, 4) OpenCV camera -> table frame, metres.
        extents: (3,) bounding-box size of ``obj_id``'s model, metres (read only when detected).

    Returns:
        The features (all zeros but the one-hot when not detected; clipped to [-5, 5]) and the
        estimated centre (x, y) in the table frame (zeros when not detected).
    """
    f = np.zeros(FEATURES, np.float32)
    if obj_id:
        if not 1 <= obj_id <= N_CLASSES:
            raise ValueError(f"obj_id must be in 1..{N_CLASSES} (0 = none), got {obj_id}")
        f[16 + obj_id - 1] = 1.0
    mask = obs["obj_mask"]
    if not 0 <= slot < len(mask) or not mask[slot]:
        return f, np.zeros(2)
    R_cam = np.asarray(obs["obj_rot"], np.float64).reshape(-1, 9)[slot].reshape(3, 3)
    t_cam = np.asarray(obs["obj_pos"], np.float64).reshape(-1, 3)[slot]
    T = np.asarray(T_world_cam, np.float64)
    pos, R = T[:3, :3] @ t_cam + T[:3, 3], T[:3, :3] @ R_cam
    f[0], f[1:4], f[4:13], f[13:16] = 1.0, pos, R.reshape(9), extents
    return np.clip(f, -5.0, 5.0), pos[:2]


def target_features(env: gym.Env, obs: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """(37,) float32 features of the target's estimate in ``obs`` and the (2,) centre the action is relative to."""
    u = env.unwrapped
    target_id, slot = int(obs["target_obj_id"]), int(obs["target_slot"])
    detected = slot < len(obs["obj_mask"])
    extents = u.models[target_id].extents if detected else None  # the target is spawned
    return estimate_features(obs, slot, target_id, u.T_world_cam, extents)


def env_action(action: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """The env's grasp-mode action (4,) for a target-relative ``action`` around ``centre`` (2,), metres."""
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    x, y = np.asarray(centre, np.float64) + OFFSET * a[:2]
    command = GraspCommand.from_action(a)  # its yaw and height, as the env maps them
    return GraspCommand(float(x), float(y), command.yaw, command.height).to_action()


class TargetGraspWrapper(gym.Wrapper):
    """The flat target-centric observation (37,) and estimate-relative action (4,) on a grasp-mode pose env."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        check_pose_grasp_env(env)
        self.observation_space = spaces.Box(-5.0, 5.0, (FEATURES,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)
        self._centre = np.zeros(2)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        features, self._centre = target_features(self.env, obs)
        return features, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(env_action(action, self._centre))
        features, self._centre = target_features(self.env, obs)
        return features, reward, terminated, truncated, info
