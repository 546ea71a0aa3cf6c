"""Views of a settled :class:`~ycb_grasp.env.YCBGraspEnv` scene for dataset rendering.

What :mod:`ycb_grasp.render_dataset` needs from the env beyond its public methods:

* :class:`PartialRandomization`: domain randomisation of only some of lighting / table /
  camera. The env randomises all three together (``domain_randomization=True``); this puts
  the nominal values of the parts not asked for back after each ``reset``. (Requested from the
  env as an option: /work/notes/requests-env.md, item 1.)
* :func:`set_camera`, :func:`camera_pose`, :func:`orbit_view`: move the camera of a settled
  scene (several views of one layout) without touching the physics. (Request item 2.)
* :func:`silhouettes`: the objects' full, un-occluded masks, rendered with every other geom
  hidden. (Request item 3.)

Frames: world = table frame (z up, metres); ``T_world_cam`` maps OpenCV camera coordinates
(x right, y down, z forward) to the world; MuJoCo camera rotations are the MuJoCo camera
frame (looking along -z, y up) in the world.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import mujoco
import numpy as np

from ycb_grasp import camera as cam
from ycb_grasp.env import YCBGraspEnv
from ycb_grasp.scene import GROUP_HIDDEN, GROUP_VISUAL

#: Parts of the scene that ``--randomize`` can vary (magnitudes: the env's domain randomisation).
RANDOMIZABLE = ("lighting", "table", "camera")
#: Extra views of one layout: the camera orbits its look-at point on the table by up to these.
VIEW_AZIMUTH_DEG = 15.0  # about the vertical through the look-at point
VIEW_ELEVATION_DEG = 8.0  # up/down (the nominal camera is 25 degrees from vertical)
VIEW_DISTANCE = 0.10  # relative change of the distance to the look-at point


def parse_randomize(parts: Iterable[str] | str | None) -> frozenset[str]:
    """The set of parts to randomise from names or a comma list ("lighting,table"); "" or None = none.

    Raises:
        ValueError: naming an unknown part and listing the valid ones.
    """
    if parts is None:
        return frozenset()
    names = [p.strip() for p in (parts.split(",") if isinstance(parts, str) else parts) if p.strip()]
    unknown = sorted(set(names) - set(RANDOMIZABLE))
    if unknown:
        raise ValueError(f"unknown randomisation part(s) {unknown}; use a comma list of {', '.join(RANDOMIZABLE)}")
    return frozenset(names)


class PartialRandomization:
    """Keeps the env's domain randomisation only for ``parts`` (subset of :data:`RANDOMIZABLE`).

    Build the env with ``domain_randomization=bool(parts)`` and create this before its first
    ``reset`` (it snapshots the nominal model values); call :meth:`apply` after every ``reset``.
    """

    def __init__(self, env: YCBGraspEnv, parts: frozenset[str]) -> None:
        if bool(parts) != env.domain_randomization:
            raise ValueError(f"the env must be built with domain_randomization={bool(parts)} for parts {sorted(parts)}")
        m, idx = env.model, env.index
        self.env, self.parts = env, parts
        self._nominal = {
            "lighting": {"light_pos": m.light_pos.copy(), "light_dir": m.light_dir.copy(),
                         "light_diffuse": m.light_diffuse.copy()},
            "table": {"mat_rgba": m.mat_rgba.copy(), "geom_matid": m.geom_matid.copy()},
            "camera": {"cam_pos": m.cam_pos.copy(), "cam_quat": m.cam_quat.copy()},
        }
        self._table_geom = idx.table_geom

    def apply(self) -> None:
        """Put back the nominal values of the parts not randomised and refresh the camera/light poses."""
        m, d = self.env.model, self.env.data
        for part, fields in self._nominal.items():
            if part in self.parts:
                continue
            for name, value in fields.items():
                getattr(m, name)[:] = value
        mujoco.mj_camlight(m, d)


def camera_pose(env: YCBGraspEnv) -> np.ndarray:
    """(4, 4) T_world_cam (OpenCV camera -> world) of the env camera as the data holds it now."""
    c = env.index.camera
    return cam.T_world_cam_cv(env.data.cam_xpos[c], env.data.cam_xmat[c])


def model_camera_pose(env: YCBGraspEnv) -> np.ndarray:
    """(4, 4) T_world_cam of the camera as the model places it (the camera hangs on the world body)."""
    c = env.index.camera
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, env.model.cam_quat[c])
    return cam.T_world_cam_cv(env.model.cam_pos[c], R)


def set_camera(env: YCBGraspEnv, pos: np.ndarray, quat: np.ndarray) -> None:
    """Place the env camera at ``pos`` (world, metres) with MuJoCo orientation ``quat`` (w, x, y, z)."""
    c = env.index.camera
    env.model.cam_pos[c] = pos
    env.model.cam_quat[c] = quat
    mujoco.mj_camlight(env.model, env.data)


def orbit_view(pos: np.ndarray, quat: np.ndarray, rng: np.random.Generator,
               table_height: float) -> tuple[np.ndarray, np.ndarray]:
    """A random view of the same table spot: the camera orbits the point where its optical axis
    meets the table (azimuth, elevation and distance uniform within :data:`VIEW_AZIMUTH_DEG`,
    :data:`VIEW_ELEVATION_DEG`, :data:`VIEW_DISTANCE`), keeping its roll.

    Args:
        pos: (3,) camera position, world, metres; quat: (4,) MuJoCo camera orientation (w, x, y, z).
        rng: source of the three draws.
        table_height: z of the table surface, metres.

    Returns:
        (pos (3,), quat (4,)) of the new view.
    """
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(quat, float))
    R = R.reshape(3, 3)
    forward = -R[:, 2]  # MuJoCo cameras look along -z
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
    new_pos = pivot + scale * (Q @ arm)
    new_quat = np.zeros(4)
    mujoco.mju_mat2Quat(new_quat, (Q @ R).reshape(-1))
    return new_pos, new_quat


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_axisAngle2Quat(q, axis, angle)
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, q)
    return R.reshape(3, 3)


def silhouettes(env: YCBGraspEnv, objects: Sequence[int], boxes: np.ndarray) -> list[np.ndarray]:
    """(H, W) bool un-occluded masks of the object indices ``objects``, rendered as segmentation
    with every other geom (other objects, table, gripper) hidden.

    Objects whose projected extents are disjoint cannot occlude each other, so they share one
    render: ``boxes`` (N, 4) are (u_min, v_min, u_max, v_max) pixels of each object's projected
    vertices, which bound its silhouette. The model's geom groups are restored afterwards.
    """
    passes: list[list[int]] = []  # positions into ``objects``, pairwise disjoint per pass
    for k in range(len(objects)):
        for members in passes:
            if all(_disjoint(boxes[k], boxes[j]) for j in members):
                members.append(k)
                break
        else:
            passes.append([k])
    m = env.model
    saved = m.geom_group.copy()
    masks: list[np.ndarray] = [np.zeros(0, bool)] * len(objects)
    try:
        for members in passes:
            m.geom_group[:] = GROUP_HIDDEN
            for k in members:
                m.geom_group[env.index.obj_visual_geoms[objects[k]]] = GROUP_VISUAL
            seg = env.segmentation()
            for k in members:
                masks[k] = seg == env.object_models[objects[k]].obj_id
    finally:
        m.geom_group[:] = saved
    return masks


def _disjoint(a: np.ndarray, b: np.ndarray, margin: float = 1.0) -> bool:
    """Whether two (u_min, v_min, u_max, v_max) boxes are more than ``margin`` pixels apart."""
    return bool(a[0] > b[2] + margin or b[0] > a[2] + margin or a[1] > b[3] + margin or b[1] > a[3] + margin)
