"""The parallel-jaw gripper: state, position targets, and contact-based grasp detection.

Frames and units: positions are the tool centre point (TCP, midway between the finger pads)
in the table frame (= world frame; origin at the table-top centre, z up), metres; yaw is the
rotation of the hand about the world z axis, radians (yaw 0: fingers close along world y);
the opening is the pad-to-pad distance, metres (0 closed .. 0.18 fully open).

The gripper is driven by force-limited position actuators (see ``assets/gripper.xml``):
targets are set here and MuJoCo's servos track them, so the hand stops when it meets
resistance larger than the force limits instead of pushing through objects.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ycb_grasp.sim.scene import SceneIndex, Workspace

MAX_OPENING = 0.18


def wrap_half_turn(yaw: np.ndarray | float) -> np.ndarray | float:
    """Parallel-jaw yaw (rad) wrapped to [-pi/2, pi/2): yaw and yaw + pi are the same grasp."""
    return (np.asarray(yaw) + np.pi / 2) % np.pi - np.pi / 2


@dataclass(frozen=True)
class GripperState:
    """Measured gripper state (table frame, metres / radians)."""

    pos: np.ndarray  # (3,) TCP position
    yaw: float
    opening: float  # pad-to-pad distance


@dataclass(frozen=True)
class Contacts:
    """Who touches whom right now, by object index into the scene's object list."""

    left_pad: frozenset[int]  # objects touching the left pad
    right_pad: frozenset[int]  # objects touching the right pad
    gripper: frozenset[int]  # objects touching any gripper geom (pads, fingers, palm)


class Gripper:
    """Reads and commands the gripper of a compiled scene."""

    def __init__(self, model: mujoco.MjModel, index: SceneIndex, workspace: Workspace) -> None:
        self.model, self.index, self.workspace = model, index, workspace
        self._lo = np.array([workspace.tcp_x[0], workspace.tcp_y[0], workspace.tcp_z[0]])
        self._hi = np.array([workspace.tcp_x[1], workspace.tcp_y[1], workspace.tcp_z[1]])
        self._is_gripper_geom = np.zeros(model.ngeom, dtype=bool)
        self._is_gripper_geom[index.gripper_geoms] = True

    def state(self, data: mujoco.MjData) -> GripperState:
        q = data.qpos[self.index.gripper_qpos]
        return GripperState(pos=q[:3].copy(), yaw=float(q[3]), opening=float(q[4] + q[5]))

    def target(self, data: mujoco.MjData) -> tuple[np.ndarray, float, float]:
        """Current servo targets: (TCP position (3,), yaw, opening)."""
        c = data.ctrl[self.index.gripper_actuators]
        return c[:3].copy(), float(c[3]), float(c[4])

    def clip_pose(self, pos: np.ndarray, yaw: float, opening: float) -> tuple[np.ndarray, float, float]:
        """Clip a commanded pose to the workspace, the yaw range and the jaw stroke."""
        return (np.clip(pos, self._lo, self._hi), float(np.clip(yaw, *self.workspace.yaw)),
                float(np.clip(opening, 0.0, MAX_OPENING)))

    def command(self, data: mujoco.MjData, pos: np.ndarray, yaw: float, opening: float) -> None:
        """Set the servo targets (clipped to the workspace); physics steps then track them."""
        pos, yaw, opening = self.clip_pose(np.asarray(pos, float), yaw, opening)
        data.ctrl[self.index.gripper_actuators] = [*pos, yaw, opening]

    def teleport(self, data: mujoco.MjData, pos: np.ndarray, yaw: float, opening: float) -> None:
        """Put the gripper at a pose at rest (joint positions and targets), e.g. at reset."""
        pos, yaw, opening = self.clip_pose(np.asarray(pos, float), yaw, opening)
        data.qpos[self.index.gripper_qpos] = [*pos, yaw, opening / 2, opening / 2]
        data.qvel[self.index.gripper_qvel] = 0.0
        self.command(data, pos, yaw, opening)

    def contacts(self, data: mujoco.MjData) -> Contacts:
        """Classify the current contacts (distance <= 0) between the gripper and objects."""
        n = data.ncon
        if n == 0:
            return Contacts(frozenset(), frozenset(), frozenset())
        geom = data.contact.geom[:n]  # (n, 2)
        touching = data.contact.dist[:n] <= 0.0
        geom = geom[touching]
        obj = self.index.geom_object[geom]  # (n, 2) object index or -1
        grip = self._is_gripper_geom[geom]
        sets = []
        for pad in (self.index.pad_left, self.index.pad_right):
            hit = geom == pad
            sets.append(frozenset(obj[hit[:, 0], 1].tolist() + obj[hit[:, 1], 0].tolist()) - {-1})
        any_grip = frozenset(obj[grip[:, 0], 1].tolist() + obj[grip[:, 1], 0].tolist()) - {-1}
        return Contacts(sets[0], sets[1], any_grip)

    def is_grasping(self, data: mujoco.MjData, target: int) -> bool:
        """True if both pads touch object ``target`` and no other object touches the gripper."""
        c = self.contacts(data)
        return target in c.left_pad and target in c.right_pad and c.gripper <= {target}
