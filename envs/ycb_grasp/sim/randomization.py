"""Domain randomisation of the scene's look: lighting, table look, camera pose, place-zone mark.

:class:`SceneLook` snapshots the compiled model's nominal look once; each episode
:meth:`SceneLook.restore` puts it back and :meth:`SceneLook.randomize` varies the chosen parts:
light intensity x[0.6, 1.3], light placement +-0.25 m and direction +-0.2, the table's material
(one of the scene's textures, random tint), and a camera jitter of up to 1 cm and 1 degree
(K unchanged). The draws of these three are made whichever of them apply, so a seed gives the
same layout for every non-empty subset of them. Frames: world = table frame, metres.

``place_zone`` (only when named: ``True`` means the three above) shows the clear task's blue
place-zone mark on the table in half of the episodes and hides it in the others, with one more
draw after the others: training renders that include it teach an estimator the background that
``YCBClear-v0`` shows and the pick task does not.

:class:`ViewShift` declares a look *outside* those ranges (the ``shift`` scenario: what a
deployed camera sees and the training renders did not); :meth:`SceneLook.shift` applies it.
"""

from __future__ import annotations

from dataclasses import dataclass
from collections.abc import Iterable

import mujoco
import numpy as np

from ycb_grasp.sim.scene import GROUP_HIDDEN, GROUP_VISUAL, SceneIndex

#: the parts domain randomisation can vary
RANDOMIZABLE = ("lighting", "table", "camera", "place_zone")
#: the parts ``domain_randomization=True`` varies: the look of every task's scene
LOOK_PARTS = ("lighting", "table", "camera")
PLACE_ZONE_SHOWN = 0.5  # probability of the mark in an episode that randomises ``place_zone``
DR_CAMERA_POS, DR_CAMERA_ROT = 0.01, np.deg2rad(1.0)  # m, rad: the camera jitter's bounds
DR_LIGHT_SCALE = (0.6, 1.3)  # the light intensity factor's range


@dataclass(frozen=True)
class ViewShift:
    """A camera placement and lighting beyond domain randomisation's ranges, drawn per episode.

    Attributes:
        camera_offset: (lo, hi) metres: the camera moves by this distance in a uniformly random
            direction (domain randomisation: up to 0.01 per axis).
        camera_turn_deg: (lo, hi) degrees: and turns about a uniformly random axis through its
            centre by this angle (domain randomisation: up to 1).
        light_scale: light intensity factor ranges, one drawn uniformly, then a factor within it
            (domain randomisation: 0.6..1.3).
        light_offset: (lo, hi) metres: every light moves by this distance in a random direction
            (domain randomisation: +-0.25 per axis).
    """

    camera_offset: tuple[float, float] = (0.015, 0.03)
    camera_turn_deg: tuple[float, float] = (1.5, 3.0)
    light_scale: tuple[tuple[float, float], ...] = ((0.3, 0.5), (1.5, 2.0))
    light_offset: tuple[float, float] = (0.3, 0.5)

    def __post_init__(self) -> None:
        ranges = {"camera_offset": self.camera_offset, "camera_turn_deg": self.camera_turn_deg,
                  "light_offset": self.light_offset, **{f"light_scale[{k}]": r for k, r in enumerate(self.light_scale)}}
        for name, r in ranges.items():
            if not (len(r) == 2 and 0 <= r[0] <= r[1]):
                raise ValueError(f"ViewShift.{name} must be (lo, hi) with 0 <= lo <= hi; got {r!r}")
        if not self.light_scale:
            raise ValueError("ViewShift.light_scale needs at least one (lo, hi) range")


def randomization_parts(value: bool | str | Iterable[str] | None) -> frozenset[str]:
    """The parts of :data:`RANDOMIZABLE` that ``domain_randomization=value`` varies.

    ``True`` = :data:`LOOK_PARTS`, ``False``/``None``/``""`` = none, a comma list (``"lighting,table"``)
    or an iterable of names = those.

    Raises:
        ValueError: naming an unknown part, listing the valid ones.
    """
    if value is None or isinstance(value, bool):
        return frozenset(LOOK_PARTS) if value else frozenset()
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

    def restore(self, model: mujoco.MjModel | None = None) -> None:
        """Put the nominal look back (onto ``model``, a copy of this scene's model; default: its own)."""
        m, idx = self.model if model is None else model, self.index
        m.cam_pos[idx.camera], m.cam_quat[idx.camera] = self.cam_pos, self.cam_quat
        m.light_pos[:], m.light_dir[:], m.light_diffuse[:] = self.light_pos, self.light_dir, self.light_diffuse
        m.mat_rgba[:] = self.mat_rgba
        m.geom_matid[idx.table_geom] = self.table_matid

    def randomize(self, rng: np.random.Generator, parts: frozenset[str]) -> None:
        """Vary ``parts`` of the look (from the nominal one; call :meth:`restore` first)."""
        m, idx = self.model, self.index
        diffuse = self.light_diffuse * rng.uniform(*DR_LIGHT_SCALE, (m.nlight, 1))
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
        if "place_zone" in parts:  # drawn only when asked, so the other parts' seeds keep their layouts
            shown = rng.random() < PLACE_ZONE_SHOWN
            m.geom_group[idx.place_zone_geom] = GROUP_VISUAL if shown else GROUP_HIDDEN

    def shift(self, rng: np.random.Generator, shift: ViewShift) -> None:
        """Move the camera and change the lights as ``shift`` draws, from the current look (after
        :meth:`restore` and any :meth:`randomize`); the caller refreshes the camera pose."""
        m, idx = self.model, self.index
        direction = rng.normal(size=3)
        offset = direction / np.linalg.norm(direction) * rng.uniform(*shift.camera_offset)
        axis = rng.normal(size=3)
        dq, q = np.zeros(4), np.zeros(4)
        mujoco.mju_axisAngle2Quat(dq, axis / np.linalg.norm(axis), np.deg2rad(rng.uniform(*shift.camera_turn_deg)))
        mujoco.mju_mulQuat(q, m.cam_quat[idx.camera].copy(), dq)
        m.cam_pos[idx.camera] = m.cam_pos[idx.camera] + offset
        m.cam_quat[idx.camera] = q
        ranges = shift.light_scale
        scale = np.array([rng.uniform(*ranges[int(rng.integers(len(ranges)))]) for _ in range(m.nlight)])
        moves = rng.normal(size=(m.nlight, 3))
        moves *= (rng.uniform(*shift.light_offset, m.nlight) / np.linalg.norm(moves, axis=1))[:, None]
        m.light_diffuse[:] = self.light_diffuse * scale[:, None]
        m.light_pos[:] = m.light_pos + moves
