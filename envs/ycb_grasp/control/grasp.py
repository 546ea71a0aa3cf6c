"""The ``grasp`` control mode: one action = one top-down grasp, executed by a scripted primitive.

Frames and units: table frame (= world; origin at the table-top centre, z up), metres, radians.

Action <-> grasp (:class:`GraspCommand`): a normalised action ``(a0, a1, a2, a3)`` in [-1, 1]
is the grasp at x = 0.22 a0, y = 0.22 a1, yaw = (pi/2) a2, TCP height = 0.022 + 0.114 (a3 + 1)
above the table. :meth:`GraspCommand.to_action` is the inverse (yaw wrapped to [-pi/2, pi/2):
a parallel jaw is symmetric under 180 degrees).

The primitive (:func:`execute_grasp`), in simulated time:

1. *transit*: the open hand is placed above the grasp point at the safe height, at rest. It
   would otherwise fly there in free space above every object, touching nothing (the objects
   are at rest), so the physics of that flight is skipped, not approximated.
2. *descend* with the jaw open: fast (``descend_speed``) down to ``approach_clearance`` above the
   grasp height, then at ``approach_speed``; settle ``settle_s``.
3. *close*, until the jaw stops moving (at least ``close_min_s``, at most ``close_max_s``).
4. *lift* ``GRASP_LIFT`` at ``lift_speed``, then *hold* (``settle_s`` + 1 s at most): success
   is the env's rule (target lifted >= 0.10 m while grasped, continuously for 1 s), counted
   from the first moment of the lift at which it holds, as in ``ee_delta`` mode.

The primitive stops as soon as the outcome is decided: on success, and on a failure that no
later phase can undo: after closing, the target touches neither pad (the jaw closed on
nothing or on another object, or the target slipped out). The state at that moment is the
step's final state (the dense reward is computed from it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from gymnasium import spaces

from ycb_grasp.control.base import Controller, Task
from ycb_grasp.sim.robot import MAX_OPENING, wrap_half_turn
from ycb_grasp.sim.scene import MIN_TCP_HEIGHT
from ycb_grasp.sim.world import World

GRASP_X_HALF, GRASP_Y_HALF = 0.22, 0.22  # m: reach of the grasp mode around the table centre
GRASP_HEIGHT = (MIN_TCP_HEIGHT, 0.25)  # m: TCP height above the table, lowest .. highest
GRASP_LIFT = 0.20  # m: how far the primitive lifts
CHUNK = 10  # physics steps per servo-target update (20 ms at the 2 ms timestep)


def policy_slot(a: float, num_slots: int) -> int:
    """The slot that ``ordering="policy"``'s fifth action component ``a`` in [-1, 1] chooses:
    floor((a + 1) / 2 * num_slots), clipped to 0..num_slots - 1."""
    return int(np.clip(np.floor((float(a) + 1) / 2 * num_slots), 0, num_slots - 1))


@dataclass(frozen=True)
class GraspCommand:
    """A top-down grasp: TCP at (x, y) m (table frame), hand yaw rad, TCP ``height`` m above the table."""

    x: float
    y: float
    yaw: float
    height: float

    @classmethod
    def from_action(cls, action: np.ndarray) -> "GraspCommand":
        """Normalised action (4,) in [-1, 1] -> the grasp it commands."""
        a = np.asarray(action, dtype=np.float64)
        h_lo, h_hi = GRASP_HEIGHT
        return cls(float(a[0] * GRASP_X_HALF), float(a[1] * GRASP_Y_HALF), float(a[2] * np.pi / 2),
                   float(h_lo + (a[3] + 1) / 2 * (h_hi - h_lo)))

    def to_action(self, strict: bool = False) -> np.ndarray:
        """The normalised action (4,) float32 of this grasp (clipped to [-1, 1]).

        Raises:
            ValueError: with ``strict``, if x, y or the height lie outside the mode's range.
        """
        h_lo, h_hi = GRASP_HEIGHT
        if strict and (abs(self.x) > GRASP_X_HALF + 1e-9 or abs(self.y) > GRASP_Y_HALF + 1e-9
                       or not h_lo - 1e-9 <= self.height <= h_hi + 1e-9):
            raise ValueError(f"grasp at x={self.x:.3f}, y={self.y:.3f}, height={self.height:.3f} m is outside the grasp "
                             f"mode's range (|x| <= {GRASP_X_HALF}, |y| <= {GRASP_Y_HALF}, height {h_lo}..{h_hi}); "
                             "use ee_delta control")
        a = [self.x / GRASP_X_HALF, self.y / GRASP_Y_HALF, float(wrap_half_turn(self.yaw)) / (np.pi / 2),
             2 * (self.height - h_lo) / (h_hi - h_lo) - 1]
        return np.clip(np.array(a), -1.0, 1.0).astype(np.float32)


@dataclass(frozen=True)
class PrimitiveTiming:
    """Speeds (m/s) and waits (s) of the primitive; the defaults are the env's."""

    descend_speed: float = 0.5
    approach_clearance: float = 0.04
    approach_speed: float = 0.2
    settle_s: float = 0.2
    close_min_s: float = 0.2
    close_max_s: float = 0.6
    lift_speed: float = 0.2
    jaw_rest_speed: float = 0.005  # m/s: the jaw has stopped closing below this opening rate


def execute_grasp(world: World, task: Task, command: GraspCommand,
                  timing: PrimitiveTiming = PrimitiveTiming()) -> str | None:
    """Run the primitive in ``world``, counting hold time on ``task``; a physics error or None."""
    z = world.table_height + command.height
    safe = world.table_height + world.workspace.safe_z
    world.gripper.teleport(world.data, np.array([command.x, command.y, safe]), command.yaw, MAX_OPENING)
    yaw = world.gripper.target(world.data)[1]  # the clipped yaw
    above = np.array([command.x, command.y, z + timing.approach_clearance])
    for goal, speed in ((above, timing.descend_speed), (np.array([command.x, command.y, z]), timing.approach_speed)):
        err = drive(world, task, goal, yaw, MAX_OPENING, speed)
        if err:
            return err
    err = wait(world, task, timing.settle_s) or _close(world, task, yaw, timing)
    if err or _target_released(world, task):
        return err  # the jaw closed on nothing or on something else: no lift can succeed
    lift = np.array([command.x, command.y, z + GRASP_LIFT])
    err = drive(world, task, lift, yaw, 0.0, timing.lift_speed, until=lambda: _hold_decided(world, task))
    if err or task.success or _target_released(world, task):
        return err
    for _ in range(int(round((timing.settle_s + task.hold_time_required) / (CHUNK * world.model.opt.timestep)))):
        err = world.simulate(CHUNK)
        if err or _hold_decided(world, task):
            return err
    return None


def drive(world: World, task: Task, pos: np.ndarray, yaw: float, opening: float, speed: float,
           until: Callable[[], bool] | None = None) -> str | None:
    """Move the servo targets in a straight line to ``pos`` at ``speed`` m/s (20 ms target updates),
    stopping early once ``until()`` (called after every update) is True."""
    tpos, _, _ = world.gripper.target(world.data)
    pos, yaw, opening = world.gripper.clip_pose(np.asarray(pos, float), yaw, opening)
    n = max(1, int(np.ceil(np.linalg.norm(pos - tpos) / (speed * CHUNK * world.model.opt.timestep))))
    for k in range(1, n + 1):
        world.gripper.command(world.data, tpos + k / n * (pos - tpos), yaw, opening)
        err = world.simulate(CHUNK)
        if err or (until is not None and until()):
            return err
    return None


def wait(world: World, task: Task, seconds: float) -> str | None:
    return world.simulate(max(1, int(round(seconds / world.model.opt.timestep)))) if seconds > 0 else None


def _close(world: World, task: Task, yaw: float, timing: PrimitiveTiming) -> str | None:
    """Command the jaw shut and simulate until it stops (between ``close_min_s`` and ``close_max_s``)."""
    dt = CHUNK * world.model.opt.timestep
    world.gripper.command(world.data, world.gripper.target(world.data)[0], yaw, 0.0)
    previous, elapsed = world.gripper_state().opening, 0.0
    while elapsed < timing.close_max_s - 1e-9:
        err = world.simulate(CHUNK)
        if err:
            return err
        elapsed += dt
        opening = world.gripper_state().opening
        if elapsed >= timing.close_min_s - 1e-9 and abs(opening - previous) / dt < timing.jaw_rest_speed:
            return None
        previous = opening
    return None


def _target_released(world: World, task: Task) -> bool:
    """The closed jaw touches the target with neither pad (it holds nothing, or another object)."""
    contacts = world.gripper.contacts(world.data)
    return task.target_index not in contacts.left_pad | contacts.right_pad


def _hold_decided(world: World, task: Task) -> bool:
    """Count hold time for the last 20 ms; True once success is reached or the target released."""
    task.track(CHUNK * world.model.opt.timestep)
    return task.success or _target_released(world, task)


class GraspController(Controller):
    """``grasp``: one action (4,) in [-1, 1] = one top-down grasp (:class:`GraspCommand`), run by
    :func:`execute_grasp`; the episode ends after it."""

    mode: ClassVar[str] = "grasp"
    ends_episode: ClassVar[bool] = True

    def __init__(self, timing: PrimitiveTiming = PrimitiveTiming()) -> None:
        self.action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)
        self.timing = timing

    def step(self, world: World, task: Task, action: np.ndarray) -> str | None:
        return execute_grasp(world, task, GraspCommand.from_action(action), self.timing)
