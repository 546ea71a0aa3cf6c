"""Flat observation and slot-choosing action of ``YCBClear-v0`` (``ordering="policy"``,
``obs_mode="pose"``) for learned policies, e.g. PPO.

The policy sees what the estimator reported on the last image and what its own attempts
achieved; never the simulator's state, and never the ordering's default target (in ``policy``
ordering that is the object nearest to home by its *true* position).

Observation (S * 40 + 2,) float32 in [-5, 5], S = ``env.unwrapped.num_slots`` (5), one row per
estimate of the env's pose slots (the best estimate per obj_id): first the *open* objects (not
placed, attempts left), then those that are done, each group by obj_id; empty rows last
(:func:`clear_view`):

* per row, 40 values: the 37 of :func:`~ycb_grasp.policies.target_grasp.estimate_features`
  (detected, estimated position in the table frame (m, via ``T_world_cam``), R_world_obj
  row-major, the class's model bounding-box size (m), one-hot obj_id), then the estimate's score
  (0..1), whether an earlier attempt of the episode placed that obj_id (0/1) and the attempts
  already spent on it / ``1 + retries``. An empty row is all zeros.
* 2 episode values: attempts left / the episode's budget (``objects * (1 + retries)``) and
  objects placed / objects of the scene.

The placed and attempt counts come from the env's own record of the attempts (``info["placed"]``,
``info["picks"][k]["object"]``): the outcome of the policy's actions, which a robot observes.

Action (5,) in [-1, 1]: the row (floor((a0 + 1) / 2 * S), as
:func:`ycb_grasp.control.grasp.policy_slot`; a row past the open ones picks the last open row, so
no attempt is wasted while an object is open; :func:`chosen_row`), then the target-centric action
of :func:`~ycb_grasp.policies.target_grasp.env_action` around that row's estimated centre: dx, dy
(x :data:`~ycb_grasp.policies.target_grasp.OFFSET` m, table frame), yaw (x pi/2 rad), TCP height
(-1..1 -> the grasp mode's height range). The wrapper passes the row's env slot as the env's fifth
component. Only when no object is open (none estimated, or all done) is the attempt wasted
(``failure="no_target"``).
"""

from __future__ import annotations

from dataclasses import dataclass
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


@dataclass(frozen=True)
class ClearView:
    """What the wrapper tells the policy after an env step, and how its next action is read.

    Attributes:
        features: (S * 40 + 2,) float32, the observation (rows in the order below).
        centres: (S, 2) estimated centre of each row's object (x, y, table frame, m; zeros: empty).
        env_slots: (S,) int, the env's pose slot each row holds (-1: an empty row).
        open_rows: rows whose object may still be picked (estimated, not placed, attempts left):
            rows 0 .. open_rows - 1.
    """

    features: np.ndarray
    centres: np.ndarray
    env_slots: np.ndarray
    open_rows: int


def clear_view(env: gym.Env, obs: dict[str, Any], info: dict[str, Any]) -> ClearView:
    """The policy's view of a pose observation ``obs`` and the env's ``info`` after it.

    Rows: first the open objects, then the estimates of objects that are done (placed or out of
    attempts), each group by obj_id as the env orders its slots; empty rows last.
    """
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
    ids = {slot: int(obs["obj_ids"][slot]) for slot in range(S) if obs["obj_mask"][slot] and int(obs["obj_ids"][slot])}
    is_open = {slot: k not in placed and spent.get(k, 0) < per_object for slot, k in ids.items()}
    order = [slot for slot in ids if is_open[slot]] + [slot for slot in ids if not is_open[slot]]
    f = np.zeros(observation_size(S), np.float32)
    centres = np.zeros((S, 2))
    env_slots = np.full(S, -1, dtype=int)
    T = u.T_world_cam
    for row_index, slot in enumerate(order):
        obj_id = ids[slot]
        row = f[row_index * SLOT_FEATURES:(row_index + 1) * SLOT_FEATURES]
        row[:FEATURES], centres[row_index] = estimate_features(obs, slot, obj_id, T, extents.get(obj_id, np.zeros(3)))
        row[FEATURES] = float(obs["obj_score"][slot])
        row[FEATURES + 1] = float(obj_id in placed)
        row[FEATURES + 2] = spent.get(obj_id, 0) / per_object
        env_slots[row_index] = slot
    n_objects = len(u.clear.state.objects)
    budget = n_objects * per_object
    f[S * SLOT_FEATURES] = (budget - len(info["picks"])) / budget
    f[S * SLOT_FEATURES + 1] = len(info["placed"]) / n_objects
    return ClearView(np.clip(f, -5.0, 5.0), centres, env_slots, sum(is_open.values()))


def chosen_row(a: float, view: ClearView) -> int:
    """The row that the slot component ``a`` in [-1, 1] picks: floor((a + 1) / 2 * S), and the last
    open row for a choice past the open ones (none wasted while an object is open)."""
    row = policy_slot(a, len(view.env_slots))
    return min(row, view.open_rows - 1) if view.open_rows else row


def clear_env_action(action: np.ndarray, view: ClearView) -> np.ndarray:
    """The env's ``ordering="policy"`` action (5,) for a policy ``action`` (5,) = (slot, dx, dy, yaw,
    height): the row :func:`chosen_row` picks, as the env's slot, and the grasp around that row's
    estimated centre. With no open row the env gets an empty or finished slot (a wasted attempt)."""
    a = np.clip(np.asarray(action, dtype=np.float64).reshape(-1), -1.0, 1.0)
    if a.shape != (5,):
        raise ValueError(f"the clear grasp action is (slot, dx, dy, yaw, height), 5 values; got shape {a.shape}")
    row = chosen_row(a[0], view)
    S = len(view.env_slots)
    slot = view.env_slots[row] if view.env_slots[row] >= 0 else row  # an empty row: the env finds no estimate
    slot_value = -1.0 + (2 * slot + 1) / S  # the middle of the env slot's interval (policy_slot)
    return np.concatenate([env_action(a[1:], view.centres[row]), [slot_value]]).astype(np.float32)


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
        self.view: ClearView | None = None

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.view = clear_view(self.env, obs, info)
        return self.view.features, info

    def step(self, action):
        if self.view is None:
            raise RuntimeError("call reset() before step()")
        obs, reward, terminated, truncated, info = self.env.step(clear_env_action(action, self.view))
        self.view = clear_view(self.env, obs, info)
        return self.view.features, reward, terminated, truncated, info
