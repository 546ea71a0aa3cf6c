"""``YCBClear-v0``: clear a fixed 5-object scene, object by object, into a place zone, re-estimating as it changes.

A thin env over the pick env's machinery (:class:`~ycb_grasp.env.YCBGraspEnv`: world, grasp
controller, perception, observations) with the rules of :mod:`ycb_grasp.tasks.clear`. It always
uses the ``grasp`` control mode: one step = one pick-and-place attempt on the current target
(the grasp primitive, then :func:`~ycb_grasp.control.place.execute_place` when the grasp held).
After each attempt the gripper returns home (out of the camera's view) and, in ``obs_mode="pose"``,
the estimator runs again on the new image.

Spaces: the observation is the pick env's for ``obs_mode`` (5 slots; ``target_slot`` is the
ordering's current target; objects already placed or off the table leave the ``state`` slots).
The action is grasp mode's (4,) (x, y, yaw, height, see :mod:`ycb_grasp.control.grasp`); with
``ordering="policy"`` a fifth component in [-1, 1] chooses the slot of the object to pick
(slot = floor((a4 + 1) / 2 * 5), clipped); choosing an empty or finished slot wastes the attempt
(failure ``no_target``).

Reward: 1 for each object placed in the step. ``terminated`` once every object is placed or has
used its attempts (``1 + retries`` each; at most ``5 (1 + retries)`` steps in all). ``info``:
``scene``, ``cleared`` (fraction placed), ``placed``/``off_table`` (names) and ``picks``: one entry
per attempt with ``object``, ``grasped``, ``placed``, ``failure``, ``add``, ``add_s``, ``detected``,
``latency_s`` (the estimate behind the attempt), ``moved`` and ``off_table`` (objects that pick
disturbed). ``reset(options={"scene": k})`` chooses scene ``k`` (default: drawn from the seed).
``defer()`` puts the current target behind the others without spending an attempt (once per object;
``info["deferred"]`` lists them), e.g. when no view gave a confident estimate of it.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np
from gymnasium import spaces

from ycb_grasp.choices import CLEAR_ORDERINGS
from ycb_grasp.control.grasp import policy_slot
from ycb_grasp.control.place import execute_place
from ycb_grasp.env import YCBGraspEnv
from ycb_grasp.observations import observe
from ycb_grasp.sim.robot import MAX_OPENING
from ycb_grasp.sim.scene import GROUP_VISUAL
from ycb_grasp.tasks.clear import ClearTask
from ycb_grasp.tasks.clear_scenes import ClearScene, generate_scenes, load_scenes


def _finite(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


class YCBClearEnv(YCBGraspEnv):
    """Clear-the-table pick-and-place (see the module docstring).

    Args:
        obs_mode: ``"pose"`` (default; the estimator's slots) or ``"state"`` / ``"rgb"``.
        ordering: one of :data:`ycb_grasp.choices.CLEAR_ORDERINGS`.
        retries: extra attempts per object after a failed one.
        scenes: the scene set: None = the stored set (:func:`~ycb_grasp.tasks.clear_scenes.load_scenes`),
            a path to a set's JSON, or a list of :class:`ClearScene`.
        scene_seed: draw a fresh set of 20 scenes by the same procedure from this seed instead
            (about 30 s).
        estimator, estimator_kwargs, camera_size, render_settings, render_mode, models_root,
        collision_settings, flat_slots: as for ``YCBGraspEnv``.
    """

    def __init__(self, obs_mode: str = "pose", ordering: str = "nearest_first", retries: int = 0,
                 scenes: str | os.PathLike | list[ClearScene] | None = None, scene_seed: int | None = None,
                 **kwargs: Any) -> None:
        if ordering not in CLEAR_ORDERINGS:
            raise ValueError(f"ordering={ordering!r} is not supported; use one of {list(CLEAR_ORDERINGS)}")
        for fixed in ("objects", "num_objects", "target", "control_mode", "scenario", "spawn_area"):
            if fixed in kwargs:
                raise ValueError(f"YCBClear-v0 fixes {fixed!r} (the scenes and the grasp mode do); leave it out")
        super().__init__(obs_mode=obs_mode, control_mode="grasp", num_objects=5, **kwargs)
        if scene_seed is not None and scenes is not None:
            raise ValueError("give scenes or scene_seed, not both")
        if scene_seed is not None:
            self.scene_set = generate_scenes(int(scene_seed), progress=False)
        elif isinstance(scenes, list):
            self.scene_set = scenes
        else:
            self.scene_set = load_scenes(scenes)
        self.clear = ClearTask(self.world, ordering, retries)
        self.model.geom_group[self.index.place_zone_geom] = GROUP_VISUAL  # the marked zone
        self.ordering, self.retries = ordering, int(retries)
        if ordering == "policy":
            self.action_space = spaces.Box(-1.0, 1.0, (5,), np.float32)
        self._attempts_left = 0

    # ------------------------------------------------------------------ episode
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        self._check_open("reset")
        super(YCBGraspEnv, self).reset(seed=seed)
        options = options or {}
        if set(options) - {"scene"}:
            raise ValueError(f"unknown reset options {sorted(set(options) - {'scene'})}; the only option is 'scene'")
        k = int(options["scene"]) if "scene" in options else int(self.np_random.integers(len(self.scene_set)))
        if not 0 <= k < len(self.scene_set):
            raise ValueError(f"scene {k} is not in the set of {len(self.scene_set)} scenes (0..{len(self.scene_set) - 1})")
        scene = self.scene_set[k]
        names = self.index.object_names
        placements = {names.index(o.name): (np.array(o.pos), np.array(o.quat)) for o in scene.objects}
        if not self.world.load_layout(placements):
            raise RuntimeError(f"scene {k} did not rest when loaded; the scene set may be for other object models")
        self.clear.reset(k, list(placements), self.np_random)
        self._attempts_left = len(placements) * (1 + self.retries)
        self.task.retarget(self.clear.next_target())
        return self._begin_episode(seed), self._clear_info(estimated=self.perception is not None)

    def step(self, action: Any):
        self._check_steppable()
        a = self._validate_action(action)
        if self.ordering == "policy":
            chosen = self._chosen_object(float(a[4]))
            if chosen is None:
                entry = {"object": None, "detected": None, "add": None, "add_s": None, "latency_s": None,
                         "grasped": False, "placed": False, "failure": "no_target",
                         "detail": "the action chose an empty slot or an object that is done", "moved": [],
                         "off_table": []}
                return self._after_attempt(entry, None, 0.0)
            self.task.retarget(chosen)
        target, entry = self.task.target_index, self._entry()
        before = self.clear.positions()
        err = self.controller.step(self.world, self.task, a[:4])
        grasped = err is None and self.task.success
        if grasped:
            err = execute_place(self.world, self.task, *self.clear.zone.drop_point(len(self.clear.state.picks)))
        outcome = self.clear.settle_outcome(target, before)
        if outcome["placed"]:
            failure = None
        elif err is not None:
            failure = "physics_error"
        else:
            failure = "place_failed" if grasped else self.task.failure_cause(None)
        entry.update(grasped=bool(grasped), placed=outcome["placed"], failure=failure, moved=outcome["moved"],
                     off_table=outcome["off_table"])
        return self._after_attempt(entry, err, float(outcome["placed"]))

    def skip(self, failure: str, detail: str | None = None):
        """Spend the current attempt without moving (e.g. the policy has no estimate of the target:
        ``failure="missed"``); returns what :meth:`step` returns."""
        entry = self._entry()
        entry.update(grasped=False, placed=False, failure=failure, detail=detail, moved=[], off_table=[])
        self.clear.state.attempts[self.task.target_index] += 1
        return self._after_attempt(entry, None, 0.0)

    def can_defer(self) -> bool:
        """The current target may be deferred (:meth:`defer`)."""
        return self.clear.can_defer(self.task.target_index)

    def defer(self, detail: str | None = None):
        """Put the current target behind the other objects without spending an attempt (each object once),
        the hand back home and the estimator run again on the next target's image; returns ``(obs, info)``.

        Raises:
            RuntimeError: before reset, after the episode ended, or when :meth:`can_defer` is False.
        """
        self._check_steppable()
        if not self.can_defer():
            raise RuntimeError(f"{self.object_models[self.task.target_index].name} cannot be deferred (deferred before, "
                               "or it is the last object left); attempt it with step() or skip()")
        self.clear.defer(self.task.target_index)
        self.gripper.teleport(self.data, np.array(self.workspace.home), 0.0, MAX_OPENING)
        self.task.retarget(self.clear.next_target())
        estimated = self.perception is not None
        if estimated:
            self._estimate_poses()
        obs = observe(self)
        self._last_obs = obs
        return obs, self._clear_info(estimated)

    def _entry(self) -> dict[str, Any]:
        info = self.perception.info if self.perception is not None else {}
        return {"object": self.object_models[self.task.target_index].name,
                "detected": info.get("target_detected"),
                "add": _finite(info["target_add"]) if info else None,
                "add_s": _finite(info["target_add_s"]) if info else None,
                "latency_s": self.estimator_latency if self.perception is not None else None}

    def _after_attempt(self, entry: dict[str, Any], err: str | None, reward: float):
        self.clear.state.picks.append(entry)
        self._attempts_left -= 1
        self.physics_error = err
        self.gripper.teleport(self.data, np.array(self.workspace.home), 0.0, MAX_OPENING)
        if err is not None:
            return self._last_obs, reward, False, True, self._clear_info()
        nxt = self.clear.next_target()
        done = nxt is None or self._attempts_left <= 0
        if not done:
            self.task.retarget(nxt)
        estimated = not done and self.perception is not None
        if estimated:
            self._estimate_poses()
        obs = observe(self)
        self._last_obs = obs
        return obs, reward, done, False, self._clear_info(estimated)

    def _chosen_object(self, a: float) -> int | None:
        slot = policy_slot(a, self.num_slots)
        if self.obs_mode == "pose":
            ids = [e.obj_id for e in self.pose_estimates]
        else:
            ids = [self.object_models[i].obj_id for i in self.active]
        if slot >= len(ids):
            return None
        by_id = {self.object_models[i].obj_id: i for i in self.clear.candidates()}
        return by_id.get(ids[slot])

    def _clear_info(self, estimated: bool = False) -> dict[str, Any]:
        info = self._info(estimated)
        s, name = self.clear.state, (lambda i: self.object_models[i].name)
        info.update(scene=s.scene, ordering=s.ordering, cleared=self.clear.cleared, placed=[name(i) for i in s.placed],
                    off_table=[name(i) for i in s.off_table], deferred=[name(i) for i in s.deferred],
                    picks=[dict(p) for p in s.picks])
        return info

    @property
    def active(self) -> np.ndarray:
        """Object indices still on the table (not placed, not fallen), sorted by obj_id."""
        if self.clear.state is None:
            return self.world.active
        keep = set(self.clear.state.on_table)
        return np.array([i for i in self.world.active if i in keep], dtype=int)
