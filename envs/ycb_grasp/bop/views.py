"""Views of a settled :class:`~ycb_grasp.env.YCBGraspEnv` scene for dataset rendering.

* :func:`orbit_view`: another camera pose looking at the same table spot (several views of
  one layout, placed with ``env.set_camera_pose``).
* :func:`wrist_view`: a pre-grasp pose of the hand above a random object of the scene, the pose
  the wrist camera looks from (:func:`place_hand` puts the hand there without simulating).
* :func:`silhouettes`: the objects' full, un-occluded masks (``env.segmentation(only=...)``),
  sharing one render among objects whose projections cannot overlap.

Frames: world = table frame (z up, metres); ``T_world_cam`` maps OpenCV camera coordinates
(x right, y down, z forward) to the world.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from ycb_grasp.bop.gt_info import MIN_DEPTH
from ycb_grasp.env import YCBGraspEnv
from ycb_grasp.sim import camera

#: Extra views of one layout: the camera orbits its look-at point on the table by up to these.
VIEW_AZIMUTH_DEG = 15.0  # about the vertical through the look-at point
VIEW_ELEVATION_DEG = 8.0  # up/down (the nominal camera is 25 degrees from vertical)
VIEW_DISTANCE = 0.10  # relative change of the distance to the look-at point
#: Wrist views: the hand above a random object, as the scripted policy's second look places it.
WRIST_HEIGHT = (0.22, 0.36)  # m: TCP above the table (0.36: the travel height of the first look; 0.22: a relook)
WRIST_OFFSET = 0.03  # m: the TCP up to this far (per table axis) from the object's centre
WRIST_OPENING = (0.12, 0.18)  # m: jaw opening (0.18: fully open, as the policy looks)
WRIST_CLEARANCE = 0.07  # m: the TCP at least this far above the object's top (the fingertips 5 cm above it)
WRIST_NEAREST = 0.10  # m: a view with a vertex nearer the wrist camera than MIN_DEPTH is raised to this depth


def orbit_view(T_world_cam: np.ndarray, rng: np.random.Generator, table_height: float) -> np.ndarray:
    """A random view of the same table spot: the camera orbits the point where its optical axis
    meets the table (azimuth, elevation and distance uniform within :data:`VIEW_AZIMUTH_DEG`,
    :data:`VIEW_ELEVATION_DEG`, :data:`VIEW_DISTANCE`), keeping its roll.

    Args:
        T_world_cam: (4, 4) OpenCV camera -> world of the current view, metres.
        rng: source of the three draws.
        table_height: z of the table surface, metres.

    Returns:
        (4, 4) T_world_cam of the new view.
    """
    R, pos = T_world_cam[:3, :3], T_world_cam[:3, 3]
    forward = R[:, 2]  # OpenCV optical axis in the world
    if forward[2] >= -1e-6:
        raise ValueError("the camera does not look down at the table; cannot orbit its look-at point")
    pivot = pos + (table_height - pos[2]) / forward[2] * forward
    arm = pos - pivot  # (3,) pivot -> camera
    azimuth = np.deg2rad(rng.uniform(-VIEW_AZIMUTH_DEG, VIEW_AZIMUTH_DEG))
    elevation = np.deg2rad(rng.uniform(-VIEW_ELEVATION_DEG, VIEW_ELEVATION_DEG))
    scale = 1.0 + rng.uniform(-VIEW_DISTANCE, VIEW_DISTANCE)
    horizontal = np.cross(arm, [0.0, 0.0, 1.0])
    horizontal /= np.linalg.norm(horizontal)
    Q = _axis_angle(np.array([0.0, 0.0, 1.0]), azimuth) @ _axis_angle(horizontal, elevation)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = Q @ R, pivot + scale * (Q @ arm)
    return T


def wrist_view(env: YCBGraspEnv, rng: np.random.Generator) -> tuple[np.ndarray, float, float]:
    """A pre-grasp hand pose above a random object of the scene: (TCP position (3,) m, yaw rad, opening m).

    The object is drawn uniformly from ``env.active``; the TCP lies within :data:`WRIST_OFFSET` of its
    centre (table plane) at a height drawn from :data:`WRIST_HEIGHT`, raised to :data:`WRIST_CLEARANCE`
    above the object's top; yaw uniform in [-pi/2, pi/2); opening uniform in :data:`WRIST_OPENING`.
    """
    i = int(env.active[rng.integers(len(env.active))])
    T = env.object_pose_world(i)
    top = float((env.object_models[i].vertices @ T[:3, :3].T + T[:3, 3])[:, 2].max())
    xy = T[:2, 3] + rng.uniform(-WRIST_OFFSET, WRIST_OFFSET, 2)
    z = max(env.table_height + rng.uniform(*WRIST_HEIGHT), top + WRIST_CLEARANCE)
    yaw = float(rng.uniform(-np.pi / 2, np.pi / 2))
    return np.array([xy[0], xy[1], z]), yaw, float(rng.uniform(*WRIST_OPENING))


def place_hand(env: YCBGraspEnv, pos: np.ndarray, yaw: float, opening: float) -> None:
    """Put the hand at a pose (clipped to the workspace) and update the kinematics (cameras included)
    without simulating: the objects stay where they settled."""
    env.gripper.teleport(env.data, np.asarray(pos, dtype=np.float64), yaw, opening)
    mujoco.mj_forward(env.model, env.data)


def nearest_depth(env: YCBGraspEnv) -> float:
    """The smallest depth (m, OpenCV z) of any active object's mesh vertex in the wrist camera's frame."""
    T_cam_world = camera.invert(env.T_world_wrist)
    depths = []
    for i in env.active:
        T = T_cam_world @ env.object_pose_world(int(i))
        depths.append(float((env.object_models[int(i)].vertices @ T[2, :3] + T[2, 3]).min()))
    return min(depths)


def place_hand_clear(env: YCBGraspEnv, pos: np.ndarray, yaw: float, opening: float) -> None:
    """:func:`place_hand`, raised where the wrist camera would be nearer an object than the masks'
    projection allows (:data:`ycb_grasp.bop.gt_info.MIN_DEPTH`: a taller neighbour of the object the
    hand is above): then the hand rises until that object is :data:`WRIST_NEAREST` from the camera.
    Every other view is :func:`place_hand`'s, unchanged.

    Raises:
        ValueError: when the workspace's height limit keeps the camera too near.
    """
    pos = np.asarray(pos, dtype=np.float64).copy()
    place_hand(env, pos, yaw, opening)
    for _ in range(4):
        depth = nearest_depth(env)
        if depth >= MIN_DEPTH:
            return
        pos[2] += WRIST_NEAREST - depth
        place_hand(env, pos, yaw, opening)
    raise ValueError(f"the wrist camera stays {nearest_depth(env):.3f} m from an object (< {MIN_DEPTH} m) at the "
                     f"workspace's highest hand pose above {pos[:2].round(3).tolist()}; this scene has no wrist view there")


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_axisAngle2Quat(q, axis, angle)
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, q)
    return R.reshape(3, 3)


def silhouettes(env: YCBGraspEnv, objects: Sequence[int], boxes: np.ndarray, camera: str = "fixed") -> list[np.ndarray]:
    """(H, W) bool un-occluded masks of the object indices ``objects`` (into ``env.object_models``) in
    ``camera``'s image (``"fixed"`` or ``"wrist"``).

    Objects whose projected extents are disjoint cannot occlude each other, so they share one
    ``env.segmentation(only=...)`` render: ``boxes`` (N, 4) are (u_min, v_min, u_max, v_max)
    pixels of each object's projected vertices, which bound its silhouette.
    """
    passes: list[list[int]] = []  # positions into ``objects``, pairwise disjoint per pass
    for k in range(len(objects)):
        for members in passes:
            if all(_disjoint(boxes[k], boxes[j]) for j in members):
                members.append(k)
                break
        else:
            passes.append([k])
    obj_ids = [env.object_models[i].obj_id for i in objects]
    masks: list[np.ndarray] = [np.zeros(0, bool)] * len(objects)
    for members in passes:
        seg = env.segmentation(only=[obj_ids[k] for k in members], camera=camera)
        for k in members:
            masks[k] = seg == obj_ids[k]
    return masks


def _disjoint(a: np.ndarray, b: np.ndarray, margin: float = 1.0) -> bool:
    """Whether two (u_min, v_min, u_max, v_max) boxes are more than ``margin`` pixels apart."""
    return bool(a[0] > b[2] + margin or b[0] > a[2] + margin or a[1] > b[3] + margin or b[1] > a[3] + margin)
