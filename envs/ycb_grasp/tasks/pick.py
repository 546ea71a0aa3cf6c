"""The pick task of ``YCBGrasp-v0``: which objects an episode spawns, its target, reward and success.

Success: the target is lifted >= :data:`LIFT_SUCCESS` m above its resting height (body origin z
after settling) while grasped (both pads touch it, no other object touches the gripper),
continuously for :data:`HOLD_TIME` s of simulated time.

Reward (``reward_mode``): ``"sparse"``: 1 on the success step, else 0. ``"dense"``: 1 on the
success step; otherwise ``(reach + grasped + lift) / 3 - 1`` in [-1, 0): reach = 1 - tanh(10 d)
with d the TCP-to-target-centre distance (m), grasped = is_grasped, lift = clip(height gain /
LIFT_SUCCESS, 0, 1) while grasped.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ycb_grasp.choices import REWARD_MODES
from ycb_grasp.sim.spawn import SpawnArea
from ycb_grasp.sim.world import World
from ycb_grasp.tasks.outcome import ContactLog

LIFT_SUCCESS = 0.10  # m
HOLD_TIME = 1.0  # s
#: Layout draws per reset before giving up.
MAX_LAYOUT_ATTEMPTS = 50
#: Most objects a scene spawns (the ``clutter`` scenario's 10), and the default upper bound.
MAX_OBJECTS = 10
DEFAULT_MAX_OBJECTS = 5


class LayoutError(RuntimeError):
    """No layout of the episode's objects settled in :data:`MAX_LAYOUT_ATTEMPTS` draws (that seed has no scene)."""


class PickTask:
    """Episode rules and state of the pick task on a :class:`World`.

    Attributes (episode state, set by :meth:`reset`): ``target_index`` (object index of the
    target, -1 before the first reset), ``rest_height`` (m), ``hold_time`` (s held so far),
    ``success``, ``contacts`` (the :class:`~ycb_grasp.tasks.outcome.ContactLog` that explains a
    failure; it observes the world's ``simulate`` calls).
    """

    lift_success = LIFT_SUCCESS
    hold_time_required = HOLD_TIME

    def __init__(self, world: World, reward_mode: str = "sparse") -> None:
        if reward_mode not in REWARD_MODES:
            raise ValueError(f"reward_mode={reward_mode!r} is not supported; use one of {list(REWARD_MODES)}")
        self.world, self.reward_mode = world, reward_mode
        self.target_index = -1
        self.rest_height = 0.0
        self.hold_time = 0.0
        self.success = False
        self.contacts = ContactLog()
        world.step_hooks.append(self.contacts)

    # ------------------------------------------------------------------ reset
    def reset(self, rng: np.random.Generator, count: tuple[int, int], target: int | None,
              randomized_parts: frozenset[str], area: SpawnArea | None = None) -> None:
        """Spawn a settled layout of ``count`` (lo, hi) objects including ``target`` (an object index,
        or None for a random spawned one) in ``area`` (default: the workspace's spawn box) and
        start the episode. In a pile (``area.pile``) the target is chosen first and placed first;
        objects that roll away while it settles are dropped as long as ``lo`` stay.

        Raises:
            LayoutError: no layout settled in :data:`MAX_LAYOUT_ATTEMPTS` draws.
        """
        w = self.world
        lo, hi = count
        n = int(rng.integers(lo, hi + 1))
        pile = area is not None and area.pile
        for _ in range(MAX_LAYOUT_ATTEMPTS):
            chosen = self.choose_objects(rng, n, target)
            if w.spawn(rng, chosen, randomized_parts, area, min_count=lo):
                break
        else:
            raise LayoutError(f"could not settle a layout of {n} objects in {MAX_LAYOUT_ATTEMPTS} attempts; "
                               "use fewer or smaller objects")
        if pile:
            self.retarget(chosen[0])
        else:
            self.retarget(int(rng.choice(w.active)) if target is None else target)

    def retarget(self, target: int) -> None:
        """Start an attempt on the object index ``target`` in the world as it is: its resting height
        is read now, and the hold clock, success and contact log start over."""
        w = self.world
        self.target_index = int(target)
        self.rest_height = float(w.data.xpos[w.index.obj_body[self.target_index], 2])
        self.hold_time, self.success = 0.0, False
        self.contacts.reset(self.target_index)

    def choose_objects(self, rng: np.random.Generator, n: int, target: int | None) -> list[int]:
        """``n`` distinct object indices to spawn, the target first when it is given (else in random order)."""
        pool = list(range(len(self.world.object_models)))
        if target is None:
            return [int(i) for i in rng.choice(pool, n, replace=False)]
        rest = [i for i in pool if i != target]
        return [target] + [int(i) for i in rng.choice(rest, n - 1, replace=False)]

    # ------------------------------------------------------------------ rules
    def is_grasped(self) -> bool:
        """Both pads touch the target and no other object touches the gripper."""
        return self.target_index >= 0 and self.world.gripper.is_grasping(self.world.data, self.target_index)

    def target_lift(self) -> float:
        """Height of the target's body origin above its resting height after settling, metres."""
        w = self.world
        return float(w.data.xpos[w.index.obj_body[self.target_index], 2] - self.rest_height)

    def track(self, dt: float) -> bool:
        """Count ``dt`` s of simulated time towards the hold; True once the task has succeeded."""
        holding = self.is_grasped() and self.target_lift() >= self.lift_success
        self.hold_time = self.hold_time + dt if holding else 0.0
        if self.hold_time >= self.hold_time_required - 1e-9:
            self.success = True
        return self.success

    def failure_cause(self, physics_error: str | None) -> str | None:
        """Why the episode has not succeeded (:data:`ycb_grasp.tasks.outcome.FAILURES`), None on success."""
        return self.contacts.cause(self.success, physics_error)

    def reward(self) -> float:
        """The reward of the state reached (see the module docstring)."""
        if self.success:
            return 1.0
        if self.reward_mode == "sparse":
            return 0.0
        w = self.world
        tcp = w.gripper_state().pos
        centre = w.data.xpos[w.index.obj_body[self.target_index]]
        reach = 1.0 - np.tanh(10.0 * np.linalg.norm(tcp - centre))
        grasped = float(self.is_grasped())
        lift = grasped * float(np.clip(self.target_lift() / self.lift_success, 0.0, 1.0))
        return float((reach + grasped + lift) / 3.0 - 1.0)


def parse_count(num_objects: int | Sequence[int] | None, n_available: int,
                max_objects: int = MAX_OBJECTS, default_max: int = DEFAULT_MAX_OBJECTS) -> tuple[int, int]:
    """``num_objects`` (an int, an inclusive (lo, hi) or None = 1..min(default_max, n_available)) -> (lo, hi).

    Raises:
        ValueError: out of 1..max_objects, lo > hi, or more than ``n_available``.
    """
    if num_objects is None:
        return 1, min(default_max, n_available)
    lo, hi = (num_objects, num_objects) if np.isscalar(num_objects) else tuple(num_objects)
    if not (isinstance(lo, (int, np.integer)) and isinstance(hi, (int, np.integer)) and 1 <= lo <= hi <= max_objects):
        raise ValueError(f"num_objects must be an int or (lo, hi) with 1 <= lo <= hi <= {max_objects}; "
                         f"got {num_objects!r}")
    if hi > n_available:
        raise ValueError(f"num_objects={num_objects!r} needs at least {hi} objects but the objects list has {n_available}")
    return int(lo), int(hi)
