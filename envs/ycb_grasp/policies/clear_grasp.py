"""Flat observation and slot-choosing action of ``YCBClear-v0`` (``ordering="policy"``,
``obs_mode="pose"``) for learned policies, e.g. PPO.

The policy sees what the estimator reported on the last image and what its own attempts
achieved; never the simulator's state, and never the ordering's default target (in ``policy``
ordering that is the object nearest to home by its *true* position).

Observation (S * 40 + 2,) float32 in [-5, 5], S = ``env.unwrapped.num_slots`` (5), slots in the
env's order (best estimate per obj_id, sorted by obj_id):

* per slot, 40 values: the 37 of :func:`~ycb_grasp.policies.target_grasp.estimate_features`
  (detected, estimated position in the table frame (m, via ``T_world_cam``), R_world_obj
  row-major, the class's model bounding-box size (m), one-hot obj_id), then the estimate's score
  (0..1), whether an earlier attempt of the episode placed that obj_id (0/1) and the attempts
  already spent on it / ``1 + retries``. An empty slot is all zeros.
* 2 episode values: attempts left / the episode's budget (``objects * (1 + retries)``) and
  objects placed / objects of the scene.

The placed and attempt counts come from the env's own record of the attempts (``info["placed"]``,
``info["picks"][k]["object"]``): the outcome of the policy's actions, which a robot observes.

Action (5,) in [-1, 1]: slot (the env's fifth component: slot = floor((a0 + 1) / 2 * S),
:func:`ycb_grasp.control.grasp.policy_slot`), then the target-centric action of
:func:`~ycb_grasp.policies.target_grasp.env_action` around that slot's estimated centre: dx, dy
(x :data:`~ycb_grasp.policies.target_grasp.OFFSET` m, table frame), yaw (x pi/2 rad), TCP height
(-1..1 -> the grasp mode's height range). An empty slot, or one whose object is placed or out of
attempts, wastes the attempt (``failure="no_target"``).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ycb_grasp.control.grasp import policy_slot
from ycb_grasp.policies.target_grasp import FEATURES, check_pose_grasp_env, env_action, estimate_features

#: Values per slot: :data:`~ycb_grasp.policies.target_grasp.FEATURES` + score, placed, attempts spent.
SLOT_FEATURES = FEATURES + 3
#: Episode values after the slots: attempts left (fraction of the budget), objects placed (fraction).
EPISODE_FEATURES = 2


def check_clear_policy_env(env: gym.Env) -> None:
    """ValueError unless ``env`` is ``YCBClear-v0`` with ``ordering="policy"`` and ``obs_mode="pose"``."""
    u = env.unwrapped
    if not hasattr(u, "ordering"):  # duck-typed: policies sit below the env rooms and do not import them
        raise ValueError(f"the clear grasp interface needs a YCBClear-v0 env, got {type(u).__name__}")
    check_pose_grasp_env(env)
    if u.ordering != "policy":
        raise ValueError(f"the clear grasp interface chooses the slot itself: it needs ordering='policy', "
                         f"got {u.ordering!r}")


def observation_size(num_slots: int) -> int:
    return num_slots * SLOT_FEATURES + EPISODE_FEATURES


def clear_features(env: gym.Env, obs: dict[str, Any], info: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """The flat observation (S * 40 + 2,) float32 of a pose observation ``obs`` and the env's ``info``
    after it, and the (S, 2) estimated centres (x, y, table frame, m; zeros for empty slots)."""
    u = env.unwrapped
    S = u.num_slots
    by_name = {m.name: m for m in u.object_models}
    extents = {m.obj_id: m.extents for m in u.object_models}  # the env's catalogue (any class it may report)
    placed = {by_name[n].obj_id for n in info["placed"]}
    spent: dict[int, int] = {}
    for pick in info["picks"]:
        if pick["object"] is not None:
            k = by_name[pick["object"]].obj_id
            spent[k] = spent.get(k, 0) + 1
    per_object = 1 + u.retries
    f = np.zeros(observation_size(S), np.float32)
    centres = np.zeros((S, 2))
    T = u.T_world_cam
    for slot in range(S):
        obj_id = int(obs["obj_ids"][slot])
        if not obs["obj_mask"][slot] or obj_id == 0:
            continue
        row = f[slot * SLOT_FEATURES:(slot + 1) * SLOT_FEATURES]
        row[:FEATURES], centres[slot] = estimate_features(obs, slot, obj_id, T, extents.get(obj_id, np.zeros(3)))
        row[FEATURES] = float(obs["obj_score"][slot])
        row[FEATURES + 1] = float(obj_id in placed)
        row[FEATURES + 2] = spent.get(obj_id, 0) / per_object
    n_objects = len(u.clear.state.objects)
    budget = n_objects * per_object
    f[S * SLOT_FEATURES] = (budget - len(info["picks"])) / budget
    f[S * SLOT_FEATURES + 1] = len(info["placed"]) / n_objects
    return np.clip(f, -5.0, 5.0), centres


def clear_env_action(action: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """The env's ``ordering="policy"`` action (5,) for a policy ``action`` (5,) = (slot, dx, dy, yaw,
    height) around the chosen slot's centre (``centres`` (S, 2), m)."""
    a = np.clip(np.asarray(action, dtype=np.float64).reshape(-1), -1.0, 1.0)
    if a.shape != (5,):
        raise ValueError(f"the clear grasp action is (slot, dx, dy, yaw, height), 5 values; got shape {a.shape}")
    slot = policy_slot(a[0], len(centres))
    return np.concatenate([env_action(a[1:], centres[slot]), a[:1]]).astype(np.float32)


class ClearGraspWrapper(gym.Wrapper):
    """The flat observation (S * 40 + 2,) and the slot-choosing, estimate-relative action (5,) on
    ``YCBClear-v0`` with ``ordering="policy"`` and ``obs_mode="pose"`` (see the module docstring).
    The reward, termination and ``info`` are the env's (1 per object placed)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        check_clear_policy_env(env)
        S = env.unwrapped.num_slots
        self.observation_space = spaces.Box(-5.0, 5.0, (observation_size(S),), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (5,), np.float32)
        self._centres = np.zeros((S, 2))

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        features, self._centres = clear_features(self.env, obs, info)
        return features, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(clear_env_action(action, self._centres))
        features, self._centres = clear_features(self.env, obs, info)
        return features, reward, terminated, truncated, info
