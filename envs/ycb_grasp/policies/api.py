"""Policies that ``ycb-grasp evaluate`` drives, behind one protocol and one registry.

A :class:`Policy` sees what a robot would: the env's ``obs_mode="pose"`` observations (the
estimator's poses, proprioception) and the env's calibration (``T_world_cam``), never the
simulator's object state. ``reset(env, obs)`` is called once per episode, after the estimator
ran and found the target (also when it missed it, for a policy whose ``rescues_missed`` is true);
``act(obs)`` then returns each step's action. A policy that cannot act on the episode raises
:class:`PolicyFailure` from either, whose ``kind`` goes into the record (``missed``, ``no_grasp``,
``unreachable``).

Registered in the entry-point group :data:`ENTRY_POINT_GROUP` (``ycb_grasp.policies``), like
the estimators (:mod:`ycb_grasp.plugins`); built in:

* ``scripted``: :class:`ScriptedPolicy`, the grasp planner + state machine of
  :mod:`ycb_grasp.policies.scripted` on the target's estimate (the default; both control modes);
  ``second_look=True`` adds a wrist-camera look at the pre-grasp pose, fused with the first estimate
  (:mod:`ycb_grasp.policies.second_look`; the env needs ``wrist_camera=True``); with ``rescue=True``
  it also looks from the wrist when the fixed camera missed the target or no grasp fits its estimate;
* ``sb3``: :class:`SB3GraspPolicy`, a stable-baselines3 model file trained on the target-centric
  grasp interface (:mod:`ycb_grasp.policies.target_grasp`, e.g. by ``examples/train_ppo.py``); grasp mode.

``ycb-grasp evaluate --policy sb3 --policy-arg path=runs/ppo/oracle/model.zip --control-mode grasp``
scores it on the same seeded episodes as the scripted policy.
"""

from __future__ import annotations

import os
from pathlib import Path
from collections.abc import Callable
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


class DeferTarget(Exception):
    """The policy asks to attempt the current target later (the clear env's ``defer()``); ``detail`` says why."""

    def __init__(self, detail: str) -> None:
        super().__init__(detail)
        self.detail = detail


@runtime_checkable
class Policy(Protocol):
    """What the evaluation drives (see the module docstring)."""

    def reset(self, env: gym.Env, obs: dict[str, Any]) -> None: ...

    def act(self, obs: dict[str, Any]) -> np.ndarray: ...


def _label_part(key: str, value: Any) -> str:
    """A run label's part for a non-default policy argument; a calibration file is named by its stem."""
    if value is True:  # a switch turned on: its name (``rescue``)
        return key
    if key == "fusion_calibration":
        return f"calibration-{Path(value).stem}" if isinstance(value, (str, os.PathLike)) else "calibration"
    return f"{key}{value}"


class ScriptedPolicy:
    """The scripted grasp policy on the target's estimate; the other estimates are obstacles.

    Args:
        second_look: after planning on the fixed camera's estimates, take the fully open hand to the
            pre-grasp pose (above the planned grasp at the travel height), estimate again on the wrist
            camera's image, fuse the views in the world frame and re-plan from the fused poses
            (:mod:`ycb_grasp.policies.second_look`); the env needs ``obs_mode="pose"`` and
            ``wrist_camera=True`` (:meth:`env_kwargs`). In ``ee_delta`` mode the state machine drives
            there; in ``grasp`` mode (and ``YCBClear-v0``) the hand is taken there as the primitive's
            transit goes (``move_hand_to``).
        fusion, min_score, max_looks, relook_height, defer, max_disagreement, rescue:
            :class:`~ycb_grasp.policies.second_look.SecondLookConfig`. ``rescue`` needs ``second_look``:
            where the policy would give up before moving (the fixed camera missed the target, or no
            grasp fits its estimate), the hand goes to the rescue pose
            (:meth:`~ycb_grasp.policies.second_look.AttemptViews.search_pose`) and looks from the wrist,
            and the grasp is planned on the fused views; ``missed`` / ``no_grasp`` when they do not help.
        fusion_calibration: the ``covariance`` rule's per-camera errors (``SecondLookConfig.uncertainty``):
            the JSON file `ycb-grasp calibrate-fusion` wrote, or a mapping camera -> ViewUncertainty.
        retries: in ``ee_delta`` mode, how many other planned grasps to try when the descent stalls on
            something above the grasp (:class:`~ycb_grasp.policies.scripted.PolicyConfig`; default 2); 0: close there.

    After each :meth:`reset`, :attr:`look_report` is None without a second look, else what it did: the
    env's look numbers (``looks``), the fused target (``fused``), ``decision`` (``grasp``; ``defer``;
    ``kept_plan``: no grasp fits the fused pose, and the first plan goes on; ``missed`` / ``no_grasp``:
    a rescue that found no target or no grasp) and ``reason`` (``pre_grasp``, or the rescue's
    ``missed`` / ``no_grasp``).
    """

    def __init__(self, second_look: bool = False, fusion: str = "weighted", min_score: float = 0.5,
                 max_looks: int = 2, relook_height: float = 0.22, defer: bool = True,
                 max_disagreement: float | None = 0.10, fusion_calibration: Any = None, retries: int = 2,
                 rescue: bool = False) -> None:
        from ycb_grasp.policies.scripted import PolicyConfig
        from ycb_grasp.policies.second_look import SecondLookConfig

        self._policy, self._env = None, None
        self.config = PolicyConfig(retries=retries)
        self._models: dict = {}  # obj_id -> ObjectModel, kept across episodes
        self._grasp_action: np.ndarray | None = None
        if not isinstance(second_look, bool):
            raise TypeError(f"second_look must be True or False, got {second_look!r}")
        if rescue and not second_look:
            raise ValueError("rescue=True is a wrist look: it needs second_look=True (ycb-grasp evaluate --second-look)")
        self.second_look = second_look
        self.look_config = SecondLookConfig(fusion, float(min_score), max_looks, float(relook_height), defer=bool(defer),
                                            max_disagreement=None if max_disagreement is None else float(max_disagreement),
                                            uncertainty=fusion_calibration, rescue=bool(rescue))
        self.look_report: dict[str, Any] | None = None
        self._views = None
        self._look_yaw = 0.0

    @property
    def rescues_missed(self) -> bool:
        """Whether :meth:`reset` takes episodes whose target the fixed camera missed (it looks from the wrist)."""
        return self.second_look and self.look_config.rescue

    @classmethod
    def run_label(cls, kwargs: dict[str, Any]) -> str:
        """``scripted``, or ``second_look`` plus the settings that differ from the defaults (e.g. ``second_look-best``);
        a ``retries`` other than the default adds ``retries<K>`` to either (``scripted-retries0``)."""
        import inspect

        defaults = {k: p.default for k, p in inspect.signature(cls).parameters.items()}
        retries = [f"retries{kwargs['retries']}"] if kwargs.get("retries", defaults["retries"]) != defaults["retries"] else []
        if not kwargs.get("second_look"):
            return "-".join(["scripted", *retries])
        parts = [f"{v}" if k == "fusion" else _label_part(k, v) for k, v in sorted(kwargs.items())
                 if k not in ("second_look", "retries") and v != defaults.get(k)]
        return "-".join(["second_look", *parts, *retries])

    @classmethod
    def env_kwargs(cls, kwargs: dict[str, Any]) -> dict[str, Any]:
        """What the env must be built with for these arguments: ``wrist_camera=True`` for the second look."""
        return {"wrist_camera": True} if kwargs.get("second_look") else {}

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
            self._policy, self._env = ScriptedGraspPolicy(env, config=self.config), u
            self._models = {m.obj_id: m for m in u.object_models}
        target = u.target_estimate
        grasp_mode = u.control_mode == "grasp"
        self.look_report, self._views, self._grasp_action = None, None, None
        if target is None:
            if not self.rescues_missed:
                raise PolicyFailure("missed", "the estimator did not return the target")
            self._rescue(u, obs, "missed")
        else:
            others = [(e.R, e.t, self._model(e.obj_id)) for e in u.pose_estimates if e is not target]
            try:
                self._policy.reset(target.R, target.t, self._model(target.obj_id), others,
                                   opening=MAX_OPENING if grasp_mode else None)
            except NoGraspError as err:
                if not self.rescues_missed:
                    raise PolicyFailure("no_grasp", str(err)) from err
                self._rescue(u, obs, "no_grasp")
            else:
                if self.second_look:
                    self._start_views(u, "pre_grasp", self._policy.plan.grasp.yaw)
                    if not grasp_mode:
                        self._policy.look_at(self._pregrasp(), self._look_yaw, self._on_arrival)
                        return
                    self._look_in_grasp_mode(u, self._pregrasp())
        if grasp_mode:
            try:
                self._grasp_action = self._policy.grasp_mode_action()
            except ValueError as err:
                raise PolicyFailure("unreachable", str(err)) from err

    def act(self, obs: dict[str, Any]) -> np.ndarray:
        return self._grasp_action if self._grasp_action is not None else self._policy.act(obs)

    # ------------------------------------------------------------------ the second look
    def _rescue(self, u: Any, obs: dict[str, Any], reason: str) -> None:
        """No plan from the fixed camera (``reason``: ``missed`` / ``no_grasp``): look from the wrist at the
        rescue pose; ee_delta: the state machine drives there (:meth:`ScriptedGraspPolicy.look_first`)."""
        yaw = float(obs["proprio"][3]) if u.control_mode != "grasp" else 0.0
        self._start_views(u, reason, yaw)
        pos = self._look_pose(self._views.search_pose, area=self._policy.spec.workspace.settled_box())
        if u.control_mode == "grasp":
            self._look_in_grasp_mode(u, pos)
        else:
            self._policy.look_first(pos, yaw, self._on_arrival)

    def _start_views(self, u: Any, reason: str, yaw: float) -> None:
        from ycb_grasp.policies.fusion import to_world
        from ycb_grasp.policies.second_look import AttemptViews

        if not getattr(u, "wrist_camera", False):
            raise ValueError("second_look=True needs an env built with wrist_camera=True (and obs_mode='pose'); "
                             "ycb-grasp evaluate --second-look builds it so")
        if self.look_config.fusion == "compare" and not getattr(u.estimator, "compares_hypotheses", False):
            raise ValueError(f"fusion='compare' needs an estimator that weighs hypotheses by render-and-compare "
                             f"(yolopose with --refine); {u.estimator.name!r} does not: add --refine or choose "
                             "another fusion rule")
        self._look_yaw = float(yaw)
        T = u.T_world_cam
        errors = self.look_config.view_uncertainty("scene")
        self._views = AttemptViews(self.look_config, u.target_obj_id, [to_world(e, T, errors) for e in u.pose_estimates],
                                   reason)

    def _pregrasp(self) -> np.ndarray:
        """The pre-grasp pose: above the planned grasp at the travel height (TCP, world frame, m)."""
        plan = self._policy.plan
        return np.array([plan.grasp.position[0], plan.grasp.position[1], plan.travel_z])

    def _look(self) -> None:
        """One wrist look at the hand's current pose, added to the views."""
        from ycb_grasp.policies.fusion import to_world

        look = self._env.look_wrist(self._views.hypotheses())
        errors = self.look_config.view_uncertainty(look.camera)
        self._views.add(look.index, [to_world(e, look.T_world_cam, errors) for e in look.estimates])

    def _look_pose(self, rule: Callable[..., np.ndarray | None], **extra: Any) -> np.ndarray | None:
        """``rule`` (:meth:`AttemptViews.relook_pose` or :meth:`AttemptViews.search_pose`, with ``extra``) within
        this hand's limits."""
        sp = self._policy.spec
        return rule(self._model, sp.workspace.table_height, self._policy._lo, self._policy._hi,
                    sp.gripper.pad_half_height, **extra)

    def _next_look_pose(self) -> np.ndarray | None:
        """Where to look again (None: enough looks)."""
        return self._look_pose(self._views.relook_pose) if self._views.wants_another_look() else None

    def _fused_plan(self, opening: float | None) -> None:
        """Re-plan from the fused poses (NoGraspError propagates, the plan unchanged). A rescue whose
        views found no target or no grasp raises PolicyFailure (there is no first plan to keep)."""
        from ycb_grasp.policies.planner import NoGraspError

        if self._views.target is None:
            self.look_report = self._views.report("missed")
            raise PolicyFailure("missed", "neither the fixed camera nor the wrist looks found the target")
        try:
            self._plan_on_fused(opening)
        except NoGraspError as err:
            if self._views.reason == "pre_grasp":
                raise
            self.look_report = self._views.report("no_grasp")
            raise PolicyFailure("no_grasp", f"no grasp fits the fused estimate either: {err}") from err
        self.look_report = self._views.report("grasp")

    def _plan_on_fused(self, opening: float | None) -> None:
        fused = self._views.fused()
        target = fused[self._views.target_obj_id]
        others = [(e.T_world_obj, self._model(e.obj_id)) for i, e in fused.items() if i != self._views.target_obj_id]
        self._policy.replan(target.T_world_obj, self._model(target.obj_id), others, opening)

    def _on_arrival(self) -> None:
        """ee_delta: the hand is at a look pose: look, then look again, or re-plan from the fused views."""
        from ycb_grasp.policies.planner import NoGraspError

        self._look()
        pos = self._next_look_pose()
        if pos is not None:
            self._policy.look_at(pos, self._look_yaw, self._on_arrival)
            return
        try:
            self._fused_plan(None)
        except NoGraspError:
            self.look_report = self._views.report("kept_plan")  # the first plan goes on

    def _look_in_grasp_mode(self, u: Any, pos: np.ndarray) -> None:
        """grasp mode: the hand to the look pose ``pos`` (the pre-grasp or rescue pose) and, while unsure, to
        the next look pose; then defer (clear env, not confident) or re-plan from the fused views (the first
        plan stays when none fits; a rescue fails instead)."""
        from ycb_grasp.policies.planner import NoGraspError
        from ycb_grasp.sim.robot import MAX_OPENING

        yaw = self._look_yaw
        while pos is not None:
            err = u.move_hand_to(pos, yaw)
            if err is not None:
                self.look_report = self._views.report("physics_error")
                raise PolicyFailure("physics_error", err)
            self._look()
            pos = self._next_look_pose()
        if (self.look_config.defer and not self._views.confident() and getattr(u, "can_defer", lambda: False)()):
            self.look_report = self._views.report("defer")
            raise DeferTarget(f"no view gave a confident estimate of the target (fused score "
                              f"{getattr(self._views.target, 'score', 0.0):.2f} < {self.look_config.min_score})")
        try:
            self._fused_plan(MAX_OPENING)
        except NoGraspError:
            self.look_report = self._views.report("kept_plan")  # the first plan goes on, as in ee_delta mode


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


def policy_env_kwargs(name: str, kwargs: dict[str, Any]) -> dict[str, Any]:
    """Env arguments the policy ``name`` needs with ``kwargs`` (its ``env_kwargs`` classmethod, e.g.
    ``{"wrist_camera": True}`` for the scripted policy's second look); {} for a policy without one."""
    needs = getattr(REGISTRY.factory(name), "env_kwargs", None)
    return dict(needs(dict(kwargs))) if callable(needs) else {}
