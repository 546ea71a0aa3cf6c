"""The optional eye-in-hand camera on the gripper: its mount, its lens (K) and its pose.

:func:`ycb_grasp.sim.scene.build_model` mounts it on the gripper body when asked for a wrist image
size; :class:`ycb_grasp.sim.world.World` renders it and reads its pose. The conventions are those of
the fixed camera (:mod:`ycb_grasp.sim.camera`): ``K`` is a 3x3 OpenCV intrinsic matrix (pixel
``(u, v)`` = (column, row), origin at the centre of the top-left pixel), the camera frame is OpenCV's
(x right, y down, z forward, metres), ``T_world_wrist`` (4x4) maps it to the world (= table) frame,
and the MuJoCo camera is the OpenCV one turned by 180 degrees about x (:data:`~ycb_grasp.sim.camera.MJ_TO_CV`).

Mount
-----
On the TCP axis, :attr:`WristCamera.height` (0.074 m) above the TCP, just under the palm's bottom face
(0.075 m): it looks down between the fingers along the hand's -z, which is world -z at every yaw (the
hand only turns about z). Its MuJoCo axes are the gripper body's, so its OpenCV frame is the gripper
frame turned 180 degrees about x: image columns (+u) run along the hand's +x, image rows (+v) along the
hand's -y. The fingers close along the hand's y, so they enter the image from its top and bottom edges
(measured on the segmentation): with the jaw open 0.10 m or wider they cover under 1 % of the image; at
0.08 m, 4 % (a band 13 % of the image height deep at the top and at the bottom); at 0.06 m, 9 %; a
closed jaw covers 14 %, in the middle. At yaw 0 the hand frame is the world frame (image right = world
+x, image down = world -y).

Lens
----
The YCB-V K of the image size (:func:`ycb_grasp.sim.camera.intrinsics`) with both focal lengths times
:attr:`WristCamera.focal_scale` (0.4) and the same principal point: at 640x480, fx = 426.7 px,
fy = 427.0 px, cx = 312.99 px, cy = 241.31 px, a 74 x 59 degree field of view (a wide-angle wrist
camera). An object 0.25 m from it looks as large as it does from 0.63 m in the YCB-V camera, the range of
distances a YOLOPose network trained on YCB-V saw; from a pre-grasp pose 0.15-0.25 m above an object
(the camera 0.22-0.32 m above it) the image spans 0.33-0.48 m x 0.25-0.36 m at the object's depth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ycb_grasp.sim import camera as cam


@dataclass(frozen=True)
class WristCamera:
    """Where the wrist camera sits on the gripper and how wide it sees (see the module docstring).

    Attributes:
        height: metres from the TCP up the hand's z axis to the camera's optical centre.
        focal_scale: the focal lengths relative to the YCB-V camera's at the same image size.
    """

    height: float = 0.074
    focal_scale: float = 0.4

    def __post_init__(self) -> None:
        if not (0.0 < self.focal_scale and np.isfinite(self.focal_scale) and np.isfinite(self.height)):
            raise ValueError(f"WristCamera needs a finite height and a positive focal_scale; got {self}")

    def intrinsics(self, wh: tuple[int, int]) -> np.ndarray:
        """(3, 3) K of a (W, H) = ``wh`` wrist image: the YCB-V K scaled to ``wh`` with its focal
        lengths times ``focal_scale`` (principal point unchanged), pixels."""
        K = cam.intrinsics(cam.validate_wh(wh, "wrist_camera_size"))
        K[0, 0] *= self.focal_scale
        K[1, 1] *= self.focal_scale
        return K

    def mount(self) -> tuple[list[float], list[float]]:
        """The MuJoCo camera's position (3,) and quaternion (4,) w x y z in the gripper body frame."""
        return [0.0, 0.0, float(self.height)], [1.0, 0.0, 0.0, 0.0]

    def T_gripper_cam(self) -> np.ndarray:
        """(4, 4) OpenCV wrist camera -> gripper body frame (origin at the TCP), metres."""
        T = np.eye(4)
        T[:3, :3] = cam.MJ_TO_CV  # MuJoCo camera axes = gripper axes
        T[:3, 3] = self.mount()[0]
        return T


#: The mount and lens every env uses.
WRIST_CAMERA = WristCamera()
