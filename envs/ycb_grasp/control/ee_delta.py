"""The ``ee_delta`` control mode: the servo rule and its controller, in one place for the env and
for policies that mirror it.

Frames and units: table frame, metres, radians. An action (5,) in [-1, 1] moves the gripper's
servo *targets* by ``a[:3] * MAX_DELTA_POS`` and ``a[3] * MAX_DELTA_YAW``; anti-windup keeps the
targets within two steps' travel of the *measured* TCP pose; ``a[4]`` commands the jaw opening
absolutely (-1 fully open .. +1 closed). The caller clips the result to the workspace
(:meth:`ycb_grasp.sim.robot.Gripper.clip_pose`).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from gymnasium import spaces

from ycb_grasp.control.base import Controller, Task
from ycb_grasp.sim.robot import MAX_OPENING
from ycb_grasp.sim.world import World

#: Physics steps per control step (x 2 ms = 0.1 s: 10 Hz control).
N_SUBSTEPS = 50
MAX_DELTA_POS = 0.02  # m per step
MAX_DELTA_YAW = 0.2  # rad per step


def next_targets(target_pos: np.ndarray, target_yaw: float, measured_pos: np.ndarray, measured_yaw: float,
                 action: np.ndarray, max_delta_pos: float = MAX_DELTA_POS,
                 max_delta_yaw: float = MAX_DELTA_YAW) -> tuple[np.ndarray, float]:
    """Servo targets (pos (3,), yaw) after ``action``, before workspace clipping."""
    a = np.asarray(action, dtype=np.float64)
    measured_pos = np.asarray(measured_pos, dtype=np.float64)
    pos = np.clip(np.asarray(target_pos, np.float64) + a[:3] * max_delta_pos,
                  measured_pos - 2 * max_delta_pos, measured_pos + 2 * max_delta_pos)
    yaw = float(np.clip(target_yaw + a[3] * max_delta_yaw, measured_yaw - 2 * max_delta_yaw,
                        measured_yaw + 2 * max_delta_yaw))
    return pos, yaw


def opening_of(grip: float, max_opening: float) -> float:
    """Jaw opening (m) that the gripper action ``grip`` in [-1, 1] commands."""
    return max_opening * (1.0 - float(grip)) / 2.0


def action_towards(target_pos: np.ndarray, target_yaw: float, pos: np.ndarray, yaw: float, opening: float,
                   max_opening: float, speed: float = 1.0, max_delta_pos: float = MAX_DELTA_POS,
                   max_delta_yaw: float = MAX_DELTA_YAW) -> np.ndarray:
    """The action (5,) float32 that moves the servo targets towards a TCP pose at ``speed`` x full speed
    (the deltas clipped to one step's maximum) and commands ``opening`` (m)."""
    dpos = np.clip((np.asarray(pos, float) - target_pos) / max_delta_pos, -speed, speed)
    dyaw = float(np.clip((yaw - target_yaw) / max_delta_yaw, -speed, speed))
    grip = float(np.clip(1.0 - 2.0 * opening / max_opening, -1.0, 1.0))
    return np.array([*dpos, dyaw, grip], dtype=np.float32)


class EEDeltaController(Controller):
    """``ee_delta``: action (5,) = dx, dy, dz (x :data:`MAX_DELTA_POS` m), dyaw (x :data:`MAX_DELTA_YAW`
    rad), gripper (absolute: -1 fully open .. +1 closed); :data:`N_SUBSTEPS` physics steps per action."""

    mode: ClassVar[str] = "ee_delta"

    def __init__(self) -> None:
        self.action_space = spaces.Box(-1.0, 1.0, (5,), np.float32)

    @staticmethod
    def control_dt(world: World) -> float:
        """Simulated seconds per step."""
        return N_SUBSTEPS * world.model.opt.timestep

    def step(self, world: World, task: Task, action: np.ndarray) -> str | None:
        tpos, tyaw, _ = world.gripper.target(world.data)
        st = world.gripper_state()
        pos, yaw = next_targets(tpos, tyaw, st.pos, st.yaw, action)  # anti-windup: at most 2 steps ahead of the TCP
        world.gripper.command(world.data, pos, yaw, opening_of(action[4], MAX_OPENING))
        error = world.simulate(N_SUBSTEPS)
        if error is None:
            task.track(self.control_dt(world))
        return error
