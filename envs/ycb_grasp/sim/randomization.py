"""Domain randomisation of the scene's look: lighting, table look, camera pose.

:class:`SceneLook` snapshots the compiled model's nominal look once; each episode
:meth:`SceneLook.restore` puts it back and :meth:`SceneLook.randomize` varies the chosen parts:
light intensity x[0.6, 1.3], light placement +-0.25 m and direction +-0.2, the table's material
(one of the scene's textures, random tint), and a camera jitter of up to 1 cm and 1 degree
(K unchanged). All draws are made whichever parts apply, so a seed gives the same layout for
every non-empty subset. Frames: world = table frame, metres.
"""

from __future__ import annotations

from collections.abc import Iterable

import mujoco
import numpy as np

from ycb_grasp.sim.scene import SceneIndex

#: the parts domain randomisation can vary
RANDOMIZABLE = ("lighting", "table", "camera")
DR_CAMERA_POS, DR_CAMERA_ROT = 0.01, np.deg2rad(1.0)  # m, rad: the camera jitter's bounds


def randomization_parts(value: bool | str | Iterable[str] | None) -> frozenset[str]:
    """The parts of :data:`RANDOMIZABLE` that ``domain_randomization=value`` varies.

    ``True`` = all, ``False``/``None``/``""`` = none, a comma list (``"lighting,table"``) or an
    iterable of names = those.

    Raises:
        ValueError: naming an unknown part, listing the valid ones.
    """
    if value is None or isinstance(value, bool):
        return frozenset(RANDOMIZABLE) if value else frozenset()
    names = [p.strip() for p in (value.split(",") if isinstance(value, str) else value) if p.strip()]
    unknown = sorted(set(names) - set(RANDOMIZABLE))
    if unknown:
        raise ValueError(f"unknown domain randomisation part(s) {unknown}; name some of {', '.join(RANDOMIZABLE)}")
    return frozenset(names)


class SceneLook:
    """The nominal look of ``model`` (camera placement, lights, materials) and its per-episode variations."""

    def __init__(self, model: mujoco.MjModel, index: SceneIndex) -> None:
        self.model, self.index = model, index
        self.cam_pos = model.cam_pos[index.camera].copy()
        self.cam_quat = model.cam_quat[index.camera].copy()
        self.light_pos, self.light_dir = model.light_pos.copy(), model.light_dir.copy()
        self.light_diffuse = model.light_diffuse.copy()
        self.mat_rgba = model.mat_rgba.copy()
        self.table_matid = int(model.geom_matid[index.table_geom])

    def restore(self) -> None:
        """Put the nominal look back."""
        m, idx = self.model, self.index
        m.cam_pos[idx.camera], m.cam_quat[idx.camera] = self.cam_pos, self.cam_quat
        m.light_pos[:], m.light_dir[:], m.light_diffuse[:] = self.light_pos, self.light_dir, self.light_diffuse
        m.mat_rgba[:] = self.mat_rgba
        m.geom_matid[idx.table_geom] = self.table_matid

    def randomize(self, rng: np.random.Generator, parts: frozenset[str]) -> None:
        """Vary ``parts`` of the look (from the nominal one; call :meth:`restore` first)."""
        m, idx = self.model, self.index
        diffuse = self.light_diffuse * rng.uniform(0.6, 1.3, (m.nlight, 1))
        light_pos = self.light_pos + rng.uniform(-0.25, 0.25, self.light_pos.shape)
        light_dir = self.light_dir + rng.uniform(-0.2, 0.2, self.light_dir.shape)
        mat = int(rng.choice(idx.table_materials))
        rgb = rng.uniform(0.4, 1.0, 3)
        cam_pos = self.cam_pos + rng.uniform(-DR_CAMERA_POS, DR_CAMERA_POS, 3)
        axis = rng.normal(size=3)
        dq = np.zeros(4)
        mujoco.mju_axisAngle2Quat(dq, axis / np.linalg.norm(axis), rng.uniform(0, DR_CAMERA_ROT))
        if "lighting" in parts:
            m.light_diffuse[:], m.light_pos[:], m.light_dir[:] = diffuse, light_pos, light_dir
        if "table" in parts:
            m.geom_matid[idx.table_geom] = mat
            m.mat_rgba[mat, :3] = rgb
        if "camera" in parts:
            q = np.zeros(4)
            mujoco.mju_mulQuat(q, self.cam_quat, dq)
            m.cam_pos[idx.camera], m.cam_quat[idx.camera] = cam_pos, q
