"""Placing a held object: the second half of a pick-and-place, after :func:`~ycb_grasp.control.grasp.execute_grasp`.

Frames and units: table frame (= world; z up), metres. :func:`execute_place` lifts the closed hand
to the safe height, carries it at ``carry_speed`` to above ``(x, y)``, lowers it until the held
object's lowest point is :data:`RELEASE_CLEARANCE` above the table, opens the jaw, waits
``settle_s`` and rises back to the safe height. Where the object ends up is for the task to judge.
"""

from __future__ import annotations

import numpy as np

from ycb_grasp.control.base import Task
from ycb_grasp.control.grasp import PrimitiveTiming, drive, wait
from ycb_grasp.sim.robot import MAX_OPENING
from ycb_grasp.sim.world import World

RELEASE_CLEARANCE = 0.02  # m
CARRY_SPEED = 0.4  # m/s


def lowest_point(world: World, i: int) -> float:
    """Lowest z (m, table frame) of object index ``i``'s convex hull in its current pose."""
    T = world.object_pose_world(i)
    return float((world.hulls[i] @ T[:3, :3].T + T[:3, 3])[:, 2].min())


def execute_place(world: World, task: Task, x: float, y: float, timing: PrimitiveTiming = PrimitiveTiming(),
                  carry_speed: float = CARRY_SPEED) -> str | None:
    """Carry the object the hand holds (``task.target_index``) to above (x, y) and release it; a
    physics error or None."""
    tpos, yaw, _ = world.gripper.target(world.data)
    safe = world.table_height + world.workspace.safe_z
    for goal, speed in ((np.array([tpos[0], tpos[1], safe]), timing.lift_speed), (np.array([x, y, safe]), carry_speed)):
        err = drive(world, task, goal, yaw, 0.0, speed)
        if err:
            return err
    tcp = world.gripper.target(world.data)[0]
    drop = tcp[2] - (lowest_point(world, task.target_index) - world.table_height - RELEASE_CLEARANCE)
    err = drive(world, task, np.array([x, y, max(drop, world.workspace.tcp_z[0])]), yaw, 0.0, timing.approach_speed)
    if err:
        return err
    world.gripper.command(world.data, world.gripper.target(world.data)[0], yaw, MAX_OPENING)
    err = wait(world, task, timing.settle_s + 0.2)
    if err:
        return err
    return drive(world, task, np.array([x, y, safe]), yaw, MAX_OPENING, timing.lift_speed)
