"""Builds the MuJoCo model: table, lights, fixed camera, gripper (optionally with a wrist camera) and YCB objects.

The base scene comes from the project's MJCF files (``assets/scene.xml``, which includes
``assets/table.xml`` and ``assets/gripper.xml``); the camera (its intrinsics depend on the image size), the objects
and the render quality are added here with ``mujoco.MjSpec``. Given a wrist image size, the camera
``wrist_cam`` is mounted on the gripper body (:mod:`ycb_grasp.sim.wrist_camera`); without one the
model has no such camera.

Objects
-------
Every object named in the env's ``objects`` list gets a free-joint body named
``obj_<name>`` whose body frame IS the object's model frame (bbox-centred, metres):

* one visual geom (group 1, no collisions) from the original textured mesh, placed at
  ``pos = -ObjectModel.source_offset`` so that the file's vertices land in the model frame,
  textured with ``texture_map.png`` (BOP PLY models go through a cached OBJ copy, see
  :mod:`ycb_grasp.sim.visual`);
* one collision geom per convex part from :mod:`ycb_grasp.sim.collision` (group 3, invisible),
  with density = mass / summed part volume, so the body mass equals ``ObjectSpec.mass``
  exactly and the inertia follows the parts' geometry.

Objects not used in an episode are "parked" by the env (hidden, collision-free,
gravity-compensated, below the floor), so one compiled model serves every episode.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib.resources import files
from pathlib import Path

import mujoco
import numpy as np

from ycb_grasp.choices import RENDER_PRESETS
from ycb_grasp.sim import camera as cam
from ycb_grasp.sim.collision import CollisionGeometry
from ycb_grasp.sim.objects import ObjectModel
from ycb_grasp.sim.visual import visual_mesh
from ycb_grasp.sim.wrist_camera import WRIST_CAMERA, WristCamera

ASSETS = Path(str(files("ycb_grasp.assets")))  # package data (the repository's assets/ in an editable install)
SCENE_XML = ASSETS / "scene.xml"

#: Geom groups: 0 scene/gripper, 1 object visuals, 3 object collision parts, 5 parked (hidden).
GROUP_VISUAL, GROUP_COLLISION, GROUP_HIDDEN = 1, 3, 5
#: Object contact parameters (friction: sliding, torsional [m], rolling [m]).
OBJECT_TORSIONAL, OBJECT_ROLLING = 0.015, 0.001
OBJECT_SOLREF = (0.008, 1.0)
OBJECT_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)
#: Number of extra table looks used by domain randomisation.
N_TABLE_MATERIALS = 4


@dataclass(frozen=True)
class RenderSettings:
    """Render quality of the off-screen camera (compiled into the model's visual/quality).

    Attributes:
        shadowsize: shadow map size in texels (0 = no shadows).
        offsamples: multisampling (MSAA) samples of the off-screen buffer (0 = none).
        castshadow: whether the key light casts shadows (needs shadowsize > 0).

    Presets: :meth:`fast` (default; for training-data throughput) and :meth:`realistic`
    (shadows and anti-aliasing; for figures and sim-to-real studies). Measured ms/frame of
    both are in the README.
    """

    shadowsize: int = 0
    offsamples: int = 0
    castshadow: bool = False

    def __post_init__(self) -> None:
        if self.shadowsize < 0 or self.offsamples < 0:
            raise ValueError(f"shadowsize and offsamples must be >= 0, got {self}")
        if self.castshadow and self.shadowsize == 0:
            raise ValueError("castshadow=True needs shadowsize > 0 (e.g. 2048)")

    @classmethod
    def fast(cls) -> "RenderSettings":
        return cls(shadowsize=0, offsamples=0, castshadow=False)

    @classmethod
    def realistic(cls) -> "RenderSettings":
        return cls(shadowsize=2048, offsamples=4, castshadow=True)

    @classmethod
    def from_name(cls, name: "str | RenderSettings") -> "RenderSettings":
        if isinstance(name, RenderSettings):
            return name
        if name not in RENDER_PRESETS:
            raise ValueError(f"unknown render preset {name!r}; use one of {list(RENDER_PRESETS)} or a RenderSettings")
        return getattr(cls, name)()


#: Lowest TCP height above the table (m): the fingertips stay 2 mm above it (the gripper's z range).
MIN_TCP_HEIGHT = 0.022


@dataclass(frozen=True)
class Workspace:
    """Limits in the table frame (origin at the table-top centre, z up), metres / radians.

    ``tcp_*`` are the gripper joint ranges (the TCP, between the pads, can reach exactly this
    box; ``tcp_z[0]`` keeps the fingertips 2 mm above the table). ``spawn_*`` is where object
    centres are dropped; after settling every centre must lie within ``settled_margin`` of that
    box (the camera sees x in [-0.27, 0.21], y in [-0.26, 0.27] at table height). ``home`` is where the gripper waits at
    reset, outside the camera view so the first image shows the objects unoccluded.
    """

    tcp_x: tuple[float, float] = (-0.30, 0.30)
    tcp_y: tuple[float, float] = (-0.30, 0.36)
    tcp_z: tuple[float, float] = (MIN_TCP_HEIGHT, 0.45)  # table_height 0
    yaw: tuple[float, float] = (-np.pi, np.pi)
    spawn_x: tuple[float, float] = (-0.17, 0.12)
    spawn_y: tuple[float, float] = (-0.17, 0.17)
    settled_margin: float = 0.05
    home: tuple[float, float, float] = (0.0, 0.34, 0.40)
    #: where the clear-the-table task places objects (x, y ranges), beside the spawn box
    place_zone: tuple[tuple[float, float], tuple[float, float]] = ((-0.30, 0.30), (0.24, 0.46))
    safe_z: float = 0.36
    table_height: float = 0.0
    table_half: tuple[float, float] = (0.5, 0.5)

    def settled_box(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """(x range, y range), m: the spawn box grown by ``settled_margin``, where settled object centres lie."""
        e = self.settled_margin
        return (self.spawn_x[0] - e, self.spawn_x[1] + e), (self.spawn_y[0] - e, self.spawn_y[1] + e)


@dataclass
class SceneIndex:
    """Ids into the compiled model that the env needs (all numpy int arrays or ints)."""

    object_names: list[str]
    obj_body: np.ndarray  # (N,) body id per object
    obj_qpos: np.ndarray  # (N,) qpos address of each free joint (7 values: pos, quat wxyz)
    obj_qvel: np.ndarray  # (N,) qvel address (6 values)
    obj_visual_geoms: list[np.ndarray]  # per object: visual geom ids
    obj_collision_geoms: list[np.ndarray]  # per object: collision geom ids
    geom_object: np.ndarray  # (ngeom,) object index owning the geom, -1 if none
    gripper_qpos: np.ndarray  # (6,) x, y, z, yaw, finger_left, finger_right
    gripper_qvel: np.ndarray  # (6,)
    gripper_actuators: np.ndarray  # (5,) x, y, z, yaw, jaw
    gripper_bodies: np.ndarray
    gripper_geoms: np.ndarray
    pad_left: int
    pad_right: int
    tcp_site: int
    camera: int
    key_light: int
    fill_light: int
    table_geom: int
    table_materials: np.ndarray  # default table material first, then the randomisation ones
    contype: dict[int, tuple[int, int]] = field(default_factory=dict)  # nominal (contype, conaffinity)
    wrist_camera: int = -1  # camera id of the wrist camera, -1 = the model has none
    place_zone_geom: int = -1  # the place-zone marking (hidden until a task shows it)


def _add_object(spec: mujoco.MjSpec, model: ObjectModel, geometry: CollisionGeometry, index: int) -> None:
    name = model.name
    mesh_file, mesh_pos = visual_mesh(model)
    spec.add_mesh(name=f"{name}_visual", file=str(mesh_file))
    material = spec.add_material(name=f"{name}_material", specular=0.15, shininess=0.2)
    if model.texture_path is not None:
        spec.add_texture(name=f"{name}_texture", type=mujoco.mjtTexture.mjTEXTURE_2D,
                         file=str(model.texture_path))
        material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = f"{name}_texture"
    body = spec.worldbody.add_body(name=f"obj_{name}", pos=[0.0, 0.0, -2.0 - 0.5 * index])
    body.add_freejoint(name=f"obj_{name}")
    body.add_geom(
        name=f"{name}_visual", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"{name}_visual",
        pos=mesh_pos, material=f"{name}_material", contype=0, conaffinity=0,
        group=GROUP_VISUAL, density=0.0,
    )
    density = model.spec.mass / geometry.volume
    friction = [model.spec.friction, OBJECT_TORSIONAL, OBJECT_ROLLING]
    for i, part in enumerate(geometry.parts):
        spec.add_mesh(name=f"{name}_col{i}", file=str(part))
        body.add_geom(
            name=f"{name}_col{i}", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"{name}_col{i}",
            group=GROUP_COLLISION, density=density, friction=friction, condim=6,
            solref=list(OBJECT_SOLREF), solimp=list(OBJECT_SOLIMP), rgba=[0.3, 0.8, 0.3, 0.5],
            contype=1, conaffinity=1,
        )


def _add_table_materials(spec: mujoco.MjSpec) -> None:
    """Alternative table looks for domain randomisation (builtin textures; colours vary at reset)."""
    looks = [("flat", "random", [0.7, 0.7, 0.7], [0.6, 0.6, 0.6]),
             ("checker", "none", [0.8, 0.8, 0.8], [0.55, 0.55, 0.55]),
             ("gradient", "none", [0.9, 0.9, 0.9], [0.4, 0.4, 0.4]),
             ("flat", "random", [0.35, 0.35, 0.35], [0.3, 0.3, 0.3])]
    builtins = {"flat": mujoco.mjtBuiltin.mjBUILTIN_FLAT, "checker": mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
                "gradient": mujoco.mjtBuiltin.mjBUILTIN_GRADIENT}
    marks = {"random": mujoco.mjtMark.mjMARK_RANDOM, "none": mujoco.mjtMark.mjMARK_NONE}
    for i, (builtin, mark, rgb1, rgb2) in enumerate(looks[:N_TABLE_MATERIALS]):
        spec.add_texture(name=f"table_dr{i}", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=builtins[builtin],
                         mark=marks[mark], random=0.3, rgb1=rgb1, rgb2=rgb2, width=256, height=256)
        mat = spec.add_material(name=f"table_dr{i}", texrepeat=[4, 4], specular=0.15, shininess=0.2)
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = f"table_dr{i}"


def _configure_gripper(spec: mujoco.MjSpec, ws: Workspace) -> None:
    ranges = {"x": ws.tcp_x, "y": ws.tcp_y, "z": ws.tcp_z, "yaw": ws.yaw}
    for axis, rng in ranges.items():
        spec.joint(f"gripper_{axis}").range = list(rng)
        spec.actuator(f"act_{axis}").ctrlrange = list(rng)


def build_model(
    objects: list[tuple[ObjectModel, CollisionGeometry]],
    camera_size: tuple[int, int] = cam.YCBV_WH,
    render: RenderSettings | None = None,
    camera_pose: cam.CameraPose | None = None,
    workspace: Workspace | None = None,
    wrist_camera_size: tuple[int, int] | None = None,
    wrist_camera: WristCamera = WRIST_CAMERA,
) -> tuple[mujoco.MjModel, SceneIndex]:
    """Compile the scene with every given object (parked until the env spawns it).

    Args:
        objects: (model, collision geometry) per object.
        camera_size: (W, H) of the fixed camera; K is the YCB-V K scaled to it.
        render: render quality; default :meth:`RenderSettings.fast`.
        camera_pose: nominal camera placement; default :class:`camera.CameraPose`.
        workspace: gripper and spawn limits; default :class:`Workspace`.
        wrist_camera_size: (W, H) of the wrist camera's image; None = no wrist camera.
        wrist_camera: the wrist camera's mount and lens (used only with ``wrist_camera_size``).
    """
    render = render or RenderSettings.fast()
    camera_pose = camera_pose or cam.CameraPose()
    ws = workspace or Workspace()
    w, h = cam.validate_wh(camera_size)
    wrist_wh = None if wrist_camera_size is None else cam.validate_wh(wrist_camera_size, "wrist_camera_size")

    if not SCENE_XML.is_file():
        raise FileNotFoundError(
            f"the project's MJCF assets are missing ({SCENE_XML}); install ycb-grasp from its source "
            "tree (`pip install -e .`) so that assets/ sits next to envs/")
    spec = mujoco.MjSpec.from_file(str(SCENE_XML))
    _configure_gripper(spec, ws)
    _add_table_materials(spec)

    spec.visual.global_.offwidth = max(w, 640, wrist_wh[0] if wrist_wh else 0)
    spec.visual.global_.offheight = max(h, 480, wrist_wh[1] if wrist_wh else 0)
    spec.visual.quality.shadowsize = render.shadowsize
    spec.visual.quality.offsamples = render.offsamples
    spec.light("key").castshadow = render.castshadow
    spec.visual.headlight.ambient = [0.25, 0.25, 0.25]
    spec.visual.headlight.diffuse = [0.35, 0.35, 0.35]
    spec.visual.headlight.specular = [0.05, 0.05, 0.05]

    K = cam.intrinsics((w, h))
    attrs = cam.mujoco_camera_attributes(K, (w, h))
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, camera_pose.rotation_mj().flatten())
    spec.worldbody.add_camera(
        name="cam", pos=list(camera_pose.eye), quat=quat, resolution=attrs["resolution"],
        sensor_size=attrs["sensorsize"], focal_pixel=attrs["focalpixel"],
        principal_pixel=attrs["principalpixel"],
    )
    if wrist_wh is not None:
        _add_wrist_camera(spec, wrist_camera, wrist_wh)
    for i, (model, geometry) in enumerate(objects):
        _add_object(spec, model, geometry, i)
    _add_place_zone(spec, ws)  # last, so no other body or geom id moves

    m = spec.compile()
    index = _index(m, [model.name for model, _ in objects])
    if wrist_wh is not None:
        index.wrist_camera = m.camera("wrist_cam").id
    index.place_zone_geom = m.geom("place_zone").id
    return m, index


def _add_place_zone(spec: mujoco.MjSpec, ws: Workspace) -> None:
    """A thin, visual-only rectangle on the table at ``ws.place_zone`` (hidden: tasks that place
    objects show it with ``model.geom_group[index.place_zone_geom] = GROUP_VISUAL``)."""
    (x0, x1), (y0, y1) = ws.place_zone
    body = spec.worldbody.add_body(name="place_zone_mark", pos=[(x0 + x1) / 2, (y0 + y1) / 2, ws.table_height])
    body.add_geom(name="place_zone", type=mujoco.mjtGeom.mjGEOM_BOX, size=[(x1 - x0) / 2, (y1 - y0) / 2, 0.0005],
                  pos=[0.0, 0.0, 0.0005], rgba=[0.15, 0.45, 0.85, 1.0], contype=0, conaffinity=0,
                  group=GROUP_HIDDEN, density=0.0)


def _add_wrist_camera(spec: mujoco.MjSpec, wrist: WristCamera, wh: tuple[int, int]) -> None:
    """Mount the camera ``wrist_cam`` on the gripper body: ``wrist``'s K at (W, H) = ``wh``."""
    attrs = cam.mujoco_camera_attributes(wrist.intrinsics(wh), wh)
    pos, quat = wrist.mount()
    spec.body("gripper").add_camera(
        name="wrist_cam", pos=pos, quat=quat, resolution=attrs["resolution"],
        sensor_size=attrs["sensorsize"], focal_pixel=attrs["focalpixel"],
        principal_pixel=attrs["principalpixel"],
    )


def _index(m: mujoco.MjModel, names: list[str]) -> SceneIndex:
    obj_body = np.array([m.body(f"obj_{n}").id for n in names], dtype=int)
    joints = [m.joint(f"obj_{n}") for n in names]
    visual, collision = [], []
    geom_object = np.full(m.ngeom, -1, dtype=int)
    for i, b in enumerate(obj_body):
        geoms = np.nonzero(m.geom_bodyid == b)[0]
        geom_object[geoms] = i
        visual.append(geoms[m.geom_group[geoms] == GROUP_VISUAL])
        collision.append(geoms[m.geom_group[geoms] == GROUP_COLLISION])
    gj = [m.joint(f"gripper_{a}") for a in ("x", "y", "z", "yaw")] + [
        m.joint("finger_left"), m.joint("finger_right")]
    gripper_bodies = np.array([m.body(b).id for b in ("gripper", "finger_left", "finger_right")])
    gripper_geoms = np.nonzero(np.isin(m.geom_bodyid, gripper_bodies))[0]
    table_mats = [m.material("table").id] + [m.material(f"table_dr{i}").id for i in range(N_TABLE_MATERIALS)]
    return SceneIndex(
        object_names=list(names),
        obj_body=obj_body,
        obj_qpos=np.array([j.qposadr[0] for j in joints], dtype=int),
        obj_qvel=np.array([j.dofadr[0] for j in joints], dtype=int),
        obj_visual_geoms=visual,
        obj_collision_geoms=collision,
        geom_object=geom_object,
        gripper_qpos=np.array([j.qposadr[0] for j in gj], dtype=int),
        gripper_qvel=np.array([j.dofadr[0] for j in gj], dtype=int),
        gripper_actuators=np.array([m.actuator(f"act_{a}").id for a in ("x", "y", "z", "yaw", "jaw")]),
        gripper_bodies=gripper_bodies,
        gripper_geoms=gripper_geoms,
        pad_left=m.geom("pad_left").id,
        pad_right=m.geom("pad_right").id,
        tcp_site=m.site("tcp").id,
        camera=m.camera("cam").id,
        key_light=m.light("key").id,
        fill_light=m.light("fill").id,
        table_geom=m.geom("table_top").id,
        table_materials=np.array(table_mats, dtype=int),
        contype={int(g): (int(m.geom_contype[g]), int(m.geom_conaffinity[g]))
                 for c in collision for g in c},
    )
