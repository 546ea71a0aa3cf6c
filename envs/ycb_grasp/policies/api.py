"""Policies that ``ycb-grasp evaluate`` drives, behind one protocol and one registry.

A :class:`Policy` sees what a robot would: the env's ``obs_mode="pose"`` observations (the
estimator's poses, proprioception) and the env's calibration (``T_world_cam``), never the
simulator's object state. ``reset(env, obs)`` is called once per episode, after the estimator
ran and found the target; ``act(obs)`` then returns each step's action. A policy that cannot
act on the episode raises :class:`PolicyFailure`, whose ``kind`` goes into the record
(``no_grasp``, ``unreachable``).

Registered in the entry-point group :data:`ENTRY_POINT_GROUP` (``ycb_grasp.policies``), like
the estimators (:mod:`ycb_grasp.plugins`); built in:

* ``scripted``: :class:`ScriptedPolicy`, the grasp planner + state machine of
  :mod:`ycb_grasp.policies.scripted` on the target's estimate (the default; both control modes);
* ``sb3``: :class:`SB3GraspPolicy`, a stable-baselines3 model file trained on the target-centric
  grasp interface (:mod:`ycb_grasp.policies.target_grasp`, e.g. by ``examples/train_ppo.py``); grasp mode.

``ycb-grasp evaluate --policy sb3 --policy-arg path=runs/ppo/oracle/model.zip --control-mode grasp``
scores it on the same seeded episodes as the scripted policy.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import gymnasium as gym
import numpy as np

from ycb_grasp.plugins import PluginRegistry

ENTRY_POINT_GROUP = "ycb_grasp.policies"
BUILTIN_POLICIES = ("scripted", "sb3")


class PolicyFailure(Exception):
    """The policy cannot act on this episode; ``kind`` is the record's ``failure`` (e.g. ``no_grasp``)."""

    def __init__(self, kind: str, detail: str) -> None:
        super().__init__(detail)
        self.kind, self.detail = kind, detail


@runtime_checkable
class Policy(Protocol):
    """What the evaluation drives (see the module docstring)."""

    def reset(self, env: gym.Env, obs: dict[str, Any]) -> None: ...

    def act(self, obs: dict[str, Any]) -> np.ndarray: ...


class ScriptedPolicy:
    """The scripted grasp policy on the target's estimate; the other estimates are obstacles."""

    def __init__(self) -> None:
        self._policy, self._env = None, None
        self._models: dict = {}  # obj_id -> ObjectModel, kept across episodes
        self._grasp_action: np.ndarray | None = None

    def _model(self, obj_id: int):
        """ObjectModel of an estimated obj_id (false positives may name objects outside the scene's pool)."""
        from ycb_grasp.sim.objects import load_model

        if obj_id not in self._models:
            self._models[obj_id] = load_model(obj_id)
        return self._models[obj_id]

    def reset(self, env: gym.Env, obs: dict[str, Any]) -> None:
        from ycb_grasp.policies.planner import NoGraspError
        from ycb_grasp.policies.scripted import ScriptedGraspPolicy
        from ycb_grasp.sim.robot import MAX_OPENING

        u = env.unwrapped
        if self._env is not u:  # the planner and the models are set up once per env
            self._policy, self._env = ScriptedGraspPolicy(env), u
            self._models = {m.obj_id: m for m in u.object_models}
        target = u.target_estimate
        others = [(e.R, e.t, self._model(e.obj_id)) for e in u.pose_estimates if e is not target]
        grasp_mode = u.control_mode == "grasp"
        try:
            self._policy.reset(target.R, target.t, self._model(target.obj_id), others,
                               opening=MAX_OPENING if grasp_mode else None)
        except NoGraspError as err:
            raise PolicyFailure("no_grasp", str(err)) from err
        self._grasp_action = None
        if grasp_mode:
            try:
                self._grasp_action = self._policy.grasp_mode_action()
            except ValueError as err:
                raise PolicyFailure("unreachable", str(err)) from err

    def act(self, obs: dict[str, Any]) -> np.ndarray:
        return self._grasp_action if self._grasp_action is not None else self._policy.act(obs)


class SB3GraspPolicy:
    """A stable-baselines3 model (``path``: its ``.zip``; ``algo``: its class in ``stable_baselines3``)
    acting deterministically on the target-centric grasp interface, in grasp mode."""

    def __init__(self, path: str | os.PathLike, algo: str = "PPO") -> None:
        import stable_baselines3

        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"SB3 model file {path} does not exist (train one with examples/train_ppo.py, "
                                    "which writes <out>/<estimator>/model.zip)")
        if not hasattr(stable_baselines3, algo):
            raise ValueError(f"algo={algo!r} is not a stable_baselines3 algorithm (e.g. PPO, SAC, TD3)")
        self.model = getattr(stable_baselines3, algo).load(path, device="cpu")
        self._env: gym.Env | None = None
        self._centre = np.zeros(2)

    @classmethod
    def run_label(cls, kwargs: dict[str, Any]) -> str:
        return f"sb3-{Path(kwargs.get('path', 'model')).stem}"

    def reset(self, env: gym.Env, obs: dict[str, Any]) -> None:
        from ycb_grasp.policies.target_grasp import check_pose_grasp_env

        check_pose_grasp_env(env)
        self._env = env

    def act(self, obs: dict[str, Any]) -> np.ndarray:
        from ycb_grasp.policies.target_grasp import env_action, target_features

        features, centre = target_features(self._env, obs)
        action, _ = self.model.predict(features, deterministic=True)
        return env_action(action, centre)


def _check(name: str, built: Any) -> None:
    if not isinstance(built, Policy):
        raise TypeError(f"policy {name!r} built a {type(built).__name__}, which lacks reset(env, obs) / act(obs)")


REGISTRY = PluginRegistry(ENTRY_POINT_GROUP, "policy", BUILTIN_POLICIES, _check, "docs/evaluation.md")
policy_names = REGISTRY.names


def make_policy(name: str, **kwargs: Any) -> Policy:
    """Build the registered policy ``name`` with its keyword arguments."""
    return REGISTRY.make(name, **kwargs)
