"""The ``ee_delta`` control rule, in one place for the env and for policies that mirror it.

Frames and units: table frame, metres, radians. An action (5,) in [-1, 1] moves the gripper's
servo *targets* by ``a[:3] * MAX_DELTA_POS`` and ``a[3] * MAX_DELTA_YAW``; anti-windup keeps the
targets within two steps' travel of the *measured* TCP pose; ``a[4]`` commands the jaw opening
absolutely (-1 fully open .. +1 closed). The caller clips the result to the workspace
(:meth:`ycb_grasp.sim.robot.Gripper.clip_pose`).
"""

from __future__ import annotations

import numpy as np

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
