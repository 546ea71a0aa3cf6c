"""The fixed RGB camera: YCB-Video intrinsics, pose, and MuJoCo <-> OpenCV conventions.

Conventions
-----------
* ``K`` is the 3x3 OpenCV intrinsic matrix: pixel ``(u, v)`` = (column, row), origin at
  the centre of the top-left pixel, row 0 at the top of the image.
* ``T_world_cam`` (4x4) maps points from the OpenCV camera frame (x right, y down,
  z forward along the optical axis) to the world (= table) frame, metres.
* MuJoCo cameras look along their -z axis with y up; the OpenCV frame is the MuJoCo camera
  frame turned by 180 degrees about x: ``R_cv = R_mj @ diag(1, -1, -1)``.
* MuJoCo's ``principalpixel`` is an offset from the image centre with the opposite sign
  of the OpenCV principal point, measured from the GL pixel grid: with offset ``(px, py)``
  the rendered principal point is ``((W-1)/2 - px, (H-1)/2 - py)`` in OpenCV pixels. This
  was measured on MuJoCo 4.0.1 by rendering spheres (see tests/test_env_camera.py, which
  checks projections against rendered segmentation).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from ycbv import CAMERA_INTRINSICS, CAMERA_WH

#: YCB-Video camera (Xiang et al. 2018) at (W, H) = YCBV_WH = 640x480: fx, fy, cx, cy in pixels.
YCBV_INTRINSICS, YCBV_WH = CAMERA_INTRINSICS, CAMERA_WH
MAX_SIDE = 4096

#: MuJoCo camera frame (x right, y up, looking along -z) -> OpenCV camera frame.
MJ_TO_CV = np.diag([1.0, -1.0, -1.0])


def validate_wh(wh: tuple[int, int], name: str = "camera_size") -> tuple[int, int]:
    """Check a (W, H) image size: two integers in 16..4096; ``name`` is the argument the message names.

    Raises:
        ValueError: naming the argument, the bad value and the allowed range.
    """
    try:
        w, h = (int(wh[0]), int(wh[1]))
        ok = len(wh) == 2 and w == wh[0] and h == wh[1]
    except (TypeError, ValueError, IndexError):
        ok = False
    if not ok or not (16 <= w <= MAX_SIDE and 16 <= h <= MAX_SIDE):
        raise ValueError(
            f"{name} must be (width, height) in pixels, two integers in 16..{MAX_SIDE}; got {wh!r}"
        )
    return w, h


def intrinsics(wh: tuple[int, int] = YCBV_WH) -> np.ndarray:
    """(3, 3) K for an image of (W, H) = ``wh`` pixels: the YCB-Video K scaled from 640x480.

    Scaling keeps the field of view: ``fx' = fx * W/640``, and the principal point moves with
    the pixel grid, ``cx' = (cx + 0.5) * W/640 - 0.5`` (pixel centres at integers).
    """
    w, h = validate_wh(wh)
    fx, fy, cx, cy = YCBV_INTRINSICS
    sx, sy = w / YCBV_WH[0], h / YCBV_WH[1]
    return np.array(
        [[fx * sx, 0.0, (cx + 0.5) * sx - 0.5], [0.0, fy * sy, (cy + 0.5) * sy - 0.5], [0.0, 0.0, 1.0]]
    )


def mujoco_camera_attributes(K: np.ndarray, wh: tuple[int, int]) -> dict[str, list[float]]:
    """MJCF camera attributes (resolution, sensorsize, focalpixel, principalpixel) that render K at (W, H) = ``wh``."""
    w, h = validate_wh(wh)
    return {
        "resolution": [w, h],
        # any positive sensor size works with focalpixel; 1 "unit" per 1000 px keeps numbers small
        "sensorsize": [w / 1000.0, h / 1000.0],
        "focalpixel": [float(K[0, 0]), float(K[1, 1])],
        "principalpixel": [(w - 1) / 2.0 - float(K[0, 2]), (h - 1) / 2.0 - float(K[1, 2])],
    }


def set_camera_intrinsics(model: mujoco.MjModel, camera: int, K: np.ndarray, wh: tuple[int, int]) -> None:
    """Make compiled camera ``camera`` of ``model`` render K at (W, H) = ``wh``: the compiled form of
    :func:`mujoco_camera_attributes` (``cam_intrinsic`` is in sensor units, pixels x sensorsize / resolution)."""
    attrs = mujoco_camera_attributes(K, wh)
    pitch = np.array(attrs["sensorsize"]) / np.array(attrs["resolution"])
    model.cam_resolution[camera] = attrs["resolution"]
    model.cam_sensorsize[camera] = attrs["sensorsize"]
    model.cam_intrinsic[camera] = np.concatenate([np.array(attrs["focalpixel"]) * pitch,
                                                  np.array(attrs["principalpixel"]) * pitch])


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = np.array([0.0, 0.0, 1.0])) -> np.ndarray:
    """(3, 3) rotation of a MuJoCo camera at ``eye`` looking at ``target`` (world frame).

    Columns are the camera's x (right), y (up) and z (backwards) axes in the world.
    """
    forward = np.asarray(target, float) - np.asarray(eye, float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    cam_up = np.cross(right, forward)
    return np.stack([right, cam_up, -forward], axis=1)


@dataclass(frozen=True)
class CameraPose:
    """Nominal camera placement: position and look-at point in the world frame, metres.

    The default looks down at the table centre from 0.96 m, tilted 25 degrees from vertical
    (camera on the +x side of the table; image "up" points towards -x).
    """

    eye: tuple[float, float, float] = (0.406, 0.0, 0.87)
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def rotation_mj(self) -> np.ndarray:
        return look_at(np.array(self.eye), np.array(self.target))


def T_world_cam_cv(pos: np.ndarray, R_world_mjcam: np.ndarray) -> np.ndarray:
    """(4, 4) OpenCV camera -> world transform from a MuJoCo camera's position and rotation."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(R_world_mjcam).reshape(3, 3) @ MJ_TO_CV
    T[:3, 3] = pos
    return T


def mj_camera_pose(T_world_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(pos (3,), quat (4,) wxyz) of a MuJoCo world-body camera placed at ``T_world_cam`` ((4, 4) OpenCV
    camera -> world, metres): the inverse of :func:`T_world_cam_cv`."""
    T = np.asarray(T_world_cam, dtype=float)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, (T[:3, :3] @ MJ_TO_CV).reshape(-1))  # OpenCV -> MuJoCo camera axes
    return T[:3, 3].copy(), quat


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform."""
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def project(K: np.ndarray, points_cam: np.ndarray) -> np.ndarray:
    """(N, 2) pixel coordinates (u, v) of (N, 3) OpenCV camera-frame points (metres)."""
    p = np.asarray(points_cam, float) @ np.asarray(K, float).T
    return p[:, :2] / p[:, 2:3]
