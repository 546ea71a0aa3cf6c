"""The simulated tabletop of one env: the compiled scene, its state, and the operations on it.

Frames and units: the table frame is the world frame (origin at the table-top centre, z up,
metres). Camera poses are OpenCV (x right, y down, z forward); ``T_world_cam`` maps camera ->
world. Object poses are those of their model frames (bbox-centred, :mod:`ycb_grasp.sim.objects`).

A :class:`World` knows no task, controller or estimator. It owns the MuJoCo model and data,
the gripper, the physics health monitor, the camera and its renderer, and which objects are
spawned (``active``, object indices sorted by obj_id); every other object is parked below the
floor, without collisions. Tasks choose what to spawn (:meth:`World.spawn`), controllers move
the gripper and advance the physics (:meth:`World.simulate`), estimators see the rendered
camera image. With a wrist image size it also owns the eye-in-hand camera on the gripper
(:mod:`ycb_grasp.sim.wrist_camera`): ``K_wrist``, ``T_world_wrist``, :meth:`World.render_wrist`.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import mujoco
import numpy as np
from scipy.spatial import ConvexHull

from ycb_grasp.choices import SPAWN_ORIENTATIONS
from ycb_grasp.sim import camera as cam
from ycb_grasp.sim.collision import DecompositionSettings, collision_geometries
from ycb_grasp.sim.health import HealthMonitor
from ycb_grasp.sim.objects import ObjectModel, load_model
from ycb_grasp.sim.randomization import SceneLook, ViewShift
from ycb_grasp.sim.render import OffscreenRenderer
from ycb_grasp.sim.robot import MAX_OPENING, Gripper, GripperState
from ycb_grasp.sim.scene import GROUP_HIDDEN, GROUP_VISUAL, RenderSettings, Workspace, build_model
from ycb_grasp.sim.spawn import SpawnArea, deepest_penetration, max_speeds, sample_layout, sample_pile
from ycb_grasp.sim.stable_poses import stable_poses
from ycb_grasp.sim.wrist_camera import WRIST_CAMERA

#: Settling after a drop: at most this long (s), until every object is slower than these (m/s, rad/s).
SETTLE_MAX_TIME = 3.0
SETTLE_SPEED, SETTLE_SPIN = 0.005, 0.05
#: Deepest interpenetration (m) accepted in a settled layout.
MAX_PENETRATION = 0.003


class World:
    """The scene of a set of YCB objects, the gripper and the camera, and its simulation state.

    Args:
        names: full names of the objects the scene holds (each gets a body; episodes spawn subsets).
        camera_size: (W, H) of the camera image, pixels.
        render_settings: a :class:`RenderSettings` (see :data:`ycb_grasp.sim.scene.RENDER_PRESETS`).
        models_root: folder of the YCB models (default: ``$YCB_GRASP_MODELS`` or the download cache).
        collision_settings: CoACD settings for the concave objects.
        spawn_orientation: one of :data:`SPAWN_ORIENTATIONS`.
        sleep: MuJoCo's island sleeping (bodies at rest are not simulated until a contact wakes them).
        wrist_camera_size: (W, H) of the wrist camera's image, pixels; None = no wrist camera (the
            model then has none, and no renderer is made for it).
    """

    def __init__(self, names: Sequence[str], camera_size: tuple[int, int], render_settings: RenderSettings,
                 models_root: str | os.PathLike | None = None,
                 collision_settings: DecompositionSettings | None = None,
                 spawn_orientation: str = "resting", sleep: bool = True,
                 wrist_camera_size: tuple[int, int] | None = None) -> None:
        if spawn_orientation not in SPAWN_ORIENTATIONS:
            raise ValueError(f"spawn_orientation={spawn_orientation!r} is not supported; "
                             f"use one of {list(SPAWN_ORIENTATIONS)}")
        self.camera_size = camera_size
        self.render_settings = render_settings
        self.workspace = Workspace()
        self.object_models: list[ObjectModel] = [load_model(n, models_root) for n in names]
        geometry = collision_geometries(self.object_models, collision_settings)
        self.model, self.index = build_model(
            [(m, geometry[m.name]) for m in self.object_models], camera_size, render_settings,
            workspace=self.workspace, wrist_camera_size=wrist_camera_size)
        if sleep:
            self.model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_SLEEP
        self.data = mujoco.MjData(self.model)
        self.gripper = Gripper(self.model, self.index, self.workspace)
        self.health = HealthMonitor()
        self.hulls = [m.hull_vertices for m in self.object_models]
        self.footprints = [float(np.prod(np.sort(m.extents)[1:])) for m in self.object_models]  # m^2
        self.spawn_orientation = spawn_orientation
        self._resting = ([stable_poses(m.name, h, self.model.body_ipos[self.index.obj_body[i]])
                          for i, (m, h) in enumerate(zip(self.object_models, self.hulls))]
                         if spawn_orientation == "resting" else None)
        self.look = SceneLook(self.model, self.index)
        self.K = cam.intrinsics(camera_size)
        self.renderer = OffscreenRenderer(camera_size)
        self.wrist_camera_size = None if wrist_camera_size is None else tuple(self.model.cam_resolution[
            self.index.wrist_camera].tolist())
        #: (3, 3) K of the wrist camera (None without one).
        self.K_wrist = None if wrist_camera_size is None else WRIST_CAMERA.intrinsics(self.wrist_camera_size)
        self.wrist_renderer = self._wrist_renderer()
        self.active: np.ndarray = np.zeros(0, dtype=int)  # object indices spawned, sorted by obj_id
        self.T_world_cam = np.eye(4)
        #: Called as ``hook(world)`` after every :meth:`simulate` call (observers such as replay
        #: recorders; they must not change the physics). A copy (pickle) keeps only the hooks with
        #: ``keep_on_copy = True`` (such as the task's contact log).
        self.step_hooks: list[Callable[[World], None]] = []

    # ------------------------------------------------------------------ spawning
    def spawn(self, rng: np.random.Generator, chosen: Sequence[int], randomized_parts: frozenset[str],
              area: SpawnArea | None = None, min_count: int = 1) -> bool:
        """Drop the objects ``chosen`` (object indices) onto the table and let them settle.

        The look is restored (and ``randomized_parts`` randomised), the physics reset, every other
        object parked and the gripper placed at its home pose. ``area``: where the object centres
        are dropped and how they are packed (default: the workspace's spawn box, footprints
        :data:`~ycb_grasp.sim.spawn.MARGIN` apart); for a pile, ``chosen[0]`` is the target, and
        objects that roll out of the region while the pile settles are taken off the scene as
        long as ``min_count`` objects and the target stay (``active`` lists those that stay). False when no layout was found or the objects did not
        come to rest inside the area and the workspace's spawn box (grown by its ``settled_margin``)
        without interpenetrating (the caller draws again).
        """
        area = area or SpawnArea(self.workspace.spawn_x, self.workspace.spawn_y)
        self._clear_scene(rng, randomized_parts)
        if area.pile:  # the target (chosen[0]) first, then big objects first: they are hardest to fit
            chosen = [chosen[0]] + sorted(chosen[1:], key=lambda i: -self.footprints[i])
        else:
            chosen = sorted(chosen, key=lambda i: -self.footprints[i])
        hulls = [self.hulls[i] for i in chosen]
        orientations = None if self._resting is None else [self._resting[i] for i in chosen]
        layout = (sample_pile(rng, hulls, area, self.table_height, orientations=orientations) if area.pile else
                  sample_layout(rng, hulls, area.x, area.y, self.table_height, orientations=orientations,
                                margin=area.margin))
        if layout is None:
            return False
        return self._place_and_settle({i: (p.pos, p.quat) for i, p in zip(chosen, layout)}, area,
                                      chosen[0] if area.pile else None, min_count)

    def layout(self) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """The active objects' poses as :meth:`load_layout` takes them (object index -> (pos, quat))."""
        q = self.data.qpos
        return {int(i): (q[self.index.obj_qpos[i]:self.index.obj_qpos[i] + 3].copy(),
                         q[self.index.obj_qpos[i] + 3:self.index.obj_qpos[i] + 7].copy()) for i in self.active}

    def load_layout(self, placements: dict[int, tuple[np.ndarray, np.ndarray]]) -> bool:
        """Put a recorded layout back: object index -> (position (3,) m, quaternion (4,) w x y z) of
        its model frame in the table frame; every other object parked, the gripper at home, the
        nominal look. False if the layout does not rest (it was recorded at rest, so it should).
        """
        self._clear_scene()
        return self._place_and_settle(placements, SpawnArea(self.workspace.spawn_x, self.workspace.spawn_y))

    def _clear_scene(self, rng: np.random.Generator | None = None, randomized_parts: frozenset[str] = frozenset()) -> None:
        """The nominal look (with ``randomized_parts`` randomised), the physics reset and every object
        parked. The look changes before the reset: with island sleeping, the reset is what makes the
        next forward pass place the (static) camera anew."""
        self.look.restore()
        if randomized_parts:
            self.look.randomize(rng, randomized_parts)
        mujoco.mj_resetData(self.model, self.data)
        self._park_all()

    def _place_and_settle(self, placements: dict[int, tuple[np.ndarray, np.ndarray]], area: SpawnArea,
                          keep: int | None = None, min_count: int = 1) -> bool:
        """Activate objects at their poses (index -> (pos, quat w x y z), model frame in the table frame),
        the gripper at home, then settle (:meth:`_settle`); True when the layout rests."""
        for i, (pos, quat) in placements.items():  # an object's body frame is its model frame
            self._activate(int(i), np.asarray(pos, float), np.asarray(quat, float))
        self.gripper.teleport(self.data, np.array(self.workspace.home), 0.0, MAX_OPENING)
        self.active = np.array(sorted(placements, key=lambda i: self.object_models[i].obj_id), dtype=int)
        if not self._settle(area, keep, min_count):
            return False
        self.health.reset(self.data)
        self.update_camera_pose()
        return True

    def _park_all(self) -> None:
        """Hide every object below the floor: no collisions, gravity-compensated, at rest."""
        for i in range(len(self.object_models)):
            self._park(i)

    def _park(self, i: int) -> None:
        m, d, idx = self.model, self.data, self.index
        col = idx.obj_collision_geoms[i]
        m.geom_contype[col] = 0
        m.geom_conaffinity[col] = 0
        m.geom_group[idx.obj_visual_geoms[i]] = GROUP_HIDDEN
        m.body_gravcomp[idx.obj_body[i]] = 1.0
        a = idx.obj_qpos[i]
        d.qpos[a:a + 7] = [0.0, 0.0, -2.0 - 0.5 * i, 1.0, 0.0, 0.0, 0.0]
        d.qvel[idx.obj_qvel[i]:idx.obj_qvel[i] + 6] = 0.0

    def _activate(self, i: int, pos: np.ndarray, quat: np.ndarray) -> None:
        m, d, idx = self.model, self.data, self.index
        for g in idx.obj_collision_geoms[i]:
            m.geom_contype[g], m.geom_conaffinity[g] = idx.contype[int(g)]
        m.geom_group[idx.obj_visual_geoms[i]] = GROUP_VISUAL
        m.body_gravcomp[idx.obj_body[i]] = 0.0
        a = idx.obj_qpos[i]
        d.qpos[a:a + 3] = pos
        d.qpos[a + 3:a + 7] = quat

    def _settle(self, area: SpawnArea, keep: int | None = None, min_count: int = 1) -> bool:
        """Simulate until the active objects rest; False if they do not, leave the table or interpenetrate.

        With ``keep`` (a pile's target): objects other than ``keep`` that leave the table's allowed
        region while settling (a pile sheds rolling cans) are taken off the scene instead, and the
        layout fails if ``keep`` leaves, fewer than ``min_count`` objects stay, or another object
        comes to lie on or lean over ``keep`` (it must stay uncovered).
        """
        m, d, idx = self.model, self.data, self.index
        self.health.reset(d)
        mujoco.mj_forward(m, d)
        steps = 0
        at_rest = False
        while steps * m.opt.timestep < SETTLE_MAX_TIME:
            mujoco.mj_step(m, d, nstep=25)
            steps += 25
            if keep is not None and not self._shed_escaped(area, keep, min_count):
                return False
            speed, spin = max_speeds(d, idx.obj_qvel[self.active])
            if speed < SETTLE_SPEED and spin < SETTLE_SPIN and steps * m.opt.timestep >= 0.2:
                at_rest = True
                break
        if not at_rest or self.health.check(d, idx.obj_qpos[self.active], idx.obj_qvel[self.active]) is not None:
            return False
        if not self._inside(area).all() or (keep is not None and self._covered(keep)):
            return False
        return deepest_penetration(d, idx.geom_object, self.active) <= MAX_PENETRATION

    def _covered(self, i: int, inset: float = 0.005) -> bool:
        """True if another active object reaches over object ``i``'s top-view footprint (its convex
        hull in the table plane shrunk by ``inset`` m): it lies on ``i`` or leans over it."""
        def hull_world(k: int) -> np.ndarray:
            T = self.object_pose_world(k)
            return self.hulls[k] @ T[:3, :3].T + T[:3, 3]

        eq = ConvexHull(hull_world(i)[:, :2]).equations  # (H, 3): a x + b y + c <= 0 inside
        for k in self.active:
            if k != i and np.any(np.all(hull_world(int(k))[:, :2] @ eq[:, :2].T + eq[:, 2] <= -inset, axis=1)):
                return True
        return False

    def _inside(self, area: SpawnArea) -> np.ndarray:
        """(len(active),) bool: the object centre lies over the area and the spawn box, grown by the
        workspace's ``settled_margin`` (in the camera's view and the gripper's reach), above the table."""
        xyz = self.data.qpos[self.index.obj_qpos[self.active][:, None] + np.arange(3)]
        e = self.workspace.settled_margin
        (bx0, bx1), (by0, by1) = self.workspace.settled_box()
        x = (min(area.x[0] - e, bx0), max(area.x[1] + e, bx1))
        y = (min(area.y[0] - e, by0), max(area.y[1] + e, by1))
        return ((xyz[:, 0] > x[0]) & (xyz[:, 0] < x[1]) & (xyz[:, 1] > y[0]) & (xyz[:, 1] < y[1])
                & (xyz[:, 2] > self.table_height))

    def _shed_escaped(self, area: SpawnArea, keep: int, min_count: int) -> bool:
        """Take the escaped objects other than ``keep`` off the scene; False if ``keep`` escaped or
        fewer than ``min_count`` objects are left."""
        inside = self._inside(area)
        if inside.all():
            return True
        escaped = self.active[~inside]
        if keep in escaped or int(inside.sum()) < min_count:
            return False
        for i in escaped:
            self._park(int(i))
        self.active = self.active[inside]
        return True

    # ------------------------------------------------------------------ physics
    def simulate(self, nstep: int) -> str | None:
        """Advance the physics ``nstep`` timesteps; the physics error found afterwards, or None."""
        mujoco.mj_step(self.model, self.data, nstep=nstep)
        for hook in self.step_hooks:
            hook(self)
        return self.health.check(self.data, self.index.obj_qpos[self.active], self.index.obj_qvel[self.active])

    # ------------------------------------------------------------------ state
    @property
    def table_height(self) -> float:
        """z of the table surface in the world (= table) frame, metres."""
        return self.workspace.table_height

    @property
    def T_cam_world(self) -> np.ndarray:
        """(4, 4) world -> OpenCV camera transform."""
        return cam.invert(self.T_world_cam)

    def object_pose_world(self, i: int) -> np.ndarray:
        """(4, 4) model frame -> world of object index ``i`` (index into ``object_models``)."""
        T = np.eye(4)
        T[:3, :3] = self.data.xmat[self.index.obj_body[i]].reshape(3, 3)
        T[:3, 3] = self.data.xpos[self.index.obj_body[i]]
        return T

    def object_pose_cam(self, i: int) -> np.ndarray:
        """(4, 4) model frame -> OpenCV camera frame of object index ``i``."""
        return self.T_cam_world @ self.object_pose_world(i)

    def gripper_state(self) -> GripperState:
        """Measured TCP position (table frame, m), yaw (rad) and jaw opening (m)."""
        return self.gripper.state(self.data)

    # ------------------------------------------------------------------ camera
    def render_camera(self) -> np.ndarray:
        """(H, W, 3) uint8 camera image, row 0 at the top (OpenCV convention)."""
        return self.renderer.rgb(self.model, self.data, self.index.camera)

    def render_depth(self, camera: str = "fixed") -> np.ndarray:
        """(H, W) float32 depth along ``camera``'s (``"fixed"`` or ``"wrist"``) optical axis (OpenCV z), metres."""
        renderer, cam_id = self._camera(camera)
        return renderer.depth(self.model, self.data, cam_id)

    def segmentation(self, only: Iterable[int] | None = None, camera: str = "fixed") -> np.ndarray:
        """(H, W) int32 obj_id of the object seen at each pixel (0 = no object).

        Args:
            only: obj_ids of spawned objects to render alone: every other geom (other objects,
                table, gripper) is hidden for this render, so their masks are un-occluded
                silhouettes. None = the scene as the camera sees it.
            camera: ``"fixed"`` (the scene camera, ``camera_size``) or ``"wrist"`` (the wrist
                camera, ``wrist_camera_size``).

        Raises:
            ValueError: ``only`` names an obj_id that is not spawned in this episode, or an unknown camera.
            RuntimeError: ``camera="wrist"`` in a scene without a wrist camera.
        """
        if only is None:
            return self._segment(camera)
        only = [int(o) for o in only]
        spawned = {self.object_models[i].obj_id: int(i) for i in self.active}
        missing = sorted(set(only) - set(spawned))
        if missing:
            raise ValueError(f"segmentation(only=...) names obj_ids {missing} that are not spawned; "
                             f"spawned: {sorted(spawned)}")
        m = self.model
        saved = m.geom_group.copy()
        try:
            m.geom_group[:] = GROUP_HIDDEN
            for o in only:
                m.geom_group[self.index.obj_visual_geoms[spawned[o]]] = GROUP_VISUAL
            return self._segment(camera)
        finally:
            m.geom_group[:] = saved

    def visible_fraction(self, i: int, camera: str = "fixed") -> float:
        """Fraction of object index ``i``'s silhouette that ``camera`` (``"fixed"`` or ``"wrist"``) sees
        (BOP's ``visib_fract``): its pixels in the scene's segmentation over those of its un-occluded
        mask in the same image; 0 if out of view. The wrist camera's own fingers occlude too."""
        obj_id = self.object_models[i].obj_id
        full = int(np.count_nonzero(self.segmentation([obj_id], camera) == obj_id))
        return float(np.count_nonzero(self._segment(camera) == obj_id) / full) if full else 0.0

    def _camera(self, camera: str) -> tuple[OffscreenRenderer, int]:
        """The renderer and MuJoCo camera id of ``"fixed"`` or ``"wrist"``."""
        if camera == "fixed":
            return self.renderer, self.index.camera
        if camera == "wrist":
            self._check_wrist(f"camera={camera!r}")
            return self.wrist_renderer, self.index.wrist_camera
        raise ValueError(f"camera must be 'fixed' or 'wrist', got {camera!r}")

    def _segment(self, camera: str = "fixed") -> np.ndarray:
        renderer, cam_id = self._camera(camera)
        geom = renderer.segmentation(self.model, self.data, cam_id)  # geom ids, -1 = none
        owner = np.where(geom >= 0, self.index.geom_object[np.maximum(geom, 0)], -1)
        ids = np.array([m.obj_id for m in self.object_models] + [0], dtype=np.int32)
        return ids[owner]  # owner -1 picks the trailing 0

    @property
    def nominal_T_world_cam(self) -> np.ndarray:
        """(4, 4) OpenCV camera -> world of the camera as built, before randomisation or moves."""
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, self.look.cam_quat)
        return cam.T_world_cam_cv(self.look.cam_pos, R)

    def set_camera_pose(self, T_world_cam: np.ndarray) -> None:
        """Move the camera to ``T_world_cam`` ((4, 4) OpenCV camera -> world, metres) until the next
        spawn; the physics is untouched, ``T_world_cam``/``T_cam_world`` follow.

        Raises:
            ValueError: not a finite (4, 4) rigid transform.
        """
        T = np.asarray(T_world_cam, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError(f"T_world_cam must be a finite (4, 4) matrix; got shape {T.shape}")
        R = T[:3, :3]
        if not (np.allclose(R.T @ R, np.eye(3), atol=1e-6) and np.isclose(np.linalg.det(R), 1.0, atol=1e-6)
                and np.allclose(T[3], [0, 0, 0, 1])):
            raise ValueError("T_world_cam must be a rigid transform: an orthonormal rotation with det +1 "
                             "and last row [0, 0, 0, 1]")
        c = self.index.camera
        self.model.cam_pos[c], self.model.cam_quat[c] = cam.mj_camera_pose(T)
        self._refresh_camera()

    def shift_view(self, rng: np.random.Generator, shift: ViewShift) -> None:
        """Move the camera and change the lights beyond domain randomisation's ranges
        (:meth:`SceneLook.shift <ycb_grasp.sim.randomization.SceneLook.shift>`) until the next spawn."""
        self.look.shift(rng, shift)
        self._refresh_camera()

    def _refresh_camera(self) -> None:
        """Recompute the camera's world pose after its model placement changed."""
        flags = self.model.opt.enableflags  # island sleeping skips the resting world's cameras: not this once
        self.model.opt.enableflags = flags & ~int(mujoco.mjtEnableBit.mjENBL_SLEEP)
        try:
            mujoco.mj_camlight(self.model, self.data)
        finally:
            self.model.opt.enableflags = flags
        self.update_camera_pose()

    def update_camera_pose(self) -> None:
        """Read ``T_world_cam`` from the simulation (after a reset or a camera move)."""
        c = self.index.camera
        self.T_world_cam = cam.T_world_cam_cv(self.data.cam_xpos[c], self.data.cam_xmat[c])

    # ------------------------------------------------------------------ wrist camera
    def _wrist_renderer(self) -> OffscreenRenderer | None:
        """The wrist camera's renderer: the main one when the sizes match, else one of its own; None without it."""
        if self.wrist_camera_size is None:
            return None
        return self.renderer if self.wrist_camera_size == tuple(self.camera_size) else OffscreenRenderer(
            self.wrist_camera_size)

    def _check_wrist(self, call: str) -> None:
        if self.wrist_renderer is None:
            raise RuntimeError(f"{call} needs the wrist camera; build the env with wrist_camera=True")

    def render_wrist(self) -> np.ndarray:
        """(H, W, 3) uint8 wrist camera image, row 0 at the top (OpenCV convention); H, W from
        ``wrist_camera_size``.

        Raises:
            RuntimeError: the scene has no wrist camera.
        """
        self._check_wrist("render_wrist()")
        return self.wrist_renderer.rgb(self.model, self.data, self.index.wrist_camera)

    @property
    def T_world_wrist(self) -> np.ndarray:
        """(4, 4) OpenCV wrist camera -> world, metres: the pose the last physics step computed, the
        one :meth:`render_wrist` renders. The gripper's kinematic tree is actuated, so island sleeping
        never puts it to sleep (``tree_sleep_policy`` ``mjSLEEP_AUTO_NEVER``): every physics step
        recomputes this pose.

        Raises:
            RuntimeError: the scene has no wrist camera.
        """
        self._check_wrist("T_world_wrist")
        c = self.index.wrist_camera
        return cam.T_world_cam_cv(self.data.cam_xpos[c], self.data.cam_xmat[c])

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Free the GL contexts (idempotent)."""
        self.renderer.close()
        if self.wrist_renderer is not None:
            self.wrist_renderer.close()

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["renderer"] = OffscreenRenderer(self.camera_size)  # GL contexts do not pickle
        state["wrist_renderer"] = None
        # observers belong to the original, except those that are part of the simulated episode's state
        state["step_hooks"] = [h for h in self.step_hooks if getattr(h, "keep_on_copy", False)]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.wrist_renderer = self._wrist_renderer()  # shares the copy's main renderer when the sizes match
