"""``YCBGrasp-v0``: grasp a target YCB-Video object from a cluttered table with a parallel-jaw gripper.

Frames and units
----------------
* Table frame = world frame: origin at the centre of the table top, z up, metres. The table
  surface is ``z = table_height`` (0.0).
* Camera frame: OpenCV convention (x right, y down, z forward), metres. ``K`` (3x3) and
  ``T_world_cam`` (4x4, camera -> world) are in ``info`` and on the env
  (``env.unwrapped.K``, ``env.unwrapped.T_world_cam``).
* Object frame = model frame of :class:`ycb_grasp.sim.objects.ObjectModel` (bbox-centred,
  the BOP YCB-V convention). Object poses are camera-frame ``R`` (row-major 9 floats) and ``t``.

Observations (``obs_mode``; built by :mod:`ycb_grasp.observations`)
--------------------------------------------------------------------
``"state"`` (Dict), 5 slots sorted by obj_id, padded with zeros:
  ``obj_ids`` (5,) int64 (0 = empty slot), ``obj_mask`` (5,) int8, ``obj_rot`` (5, 9) float32
  (R_cam_obj row-major), ``obj_pos`` (5, 3) float32 (t_cam_obj, m), ``target_slot`` int,
  ``target_obj_id`` int, ``proprio`` (6,) float32.
``"rgb"`` (Dict): ``image`` (H, W, 3) uint8 (row 0 at the top), ``proprio``, ``target_obj_id``.
``"pose"`` (Dict): the output of a pose estimator (``estimator=``, see :mod:`ycb_grasp.estimators`)
  run on the rendered camera image at reset (and after every step with ``estimate_every_step``),
  5 slots sorted by obj_id, padded with zeros: ``obj_ids``, ``obj_mask``, ``obj_score`` (5,) float32,
  ``obj_rot``, ``obj_pos`` (estimated, clipped to the space), ``target_slot`` (slot of the target's
  estimate, 5 = the target was not detected), ``target_obj_id``, ``proprio``. The best-scoring
  estimate per obj_id is kept (top 5 by score). ``info`` adds ``target_detected`` and
  ``target_add`` / ``target_add_s`` (m) of the target's estimate against the ground truth at the
  time of the estimate (inf when missed), and, in the info of a call that ran the estimator,
  ``estimator_latency`` (s, the ``estimate`` call alone; wall-clock, so kept out of other infos
  to leave them deterministic). The full-precision estimates are
  ``env.unwrapped.pose_estimates`` / ``target_estimate``.
``proprio`` = [tcp_x, tcp_y, tcp_z (table frame, m), yaw (rad), opening (m), is_grasped (0/1)].

Actions (``control_mode``); out-of-range values are clipped to [-1, 1], NaN/inf raise ValueError
------------------------------------------------------------------------------------------------
``"ee_delta"``: Box(-1, 1, (5,)): dx, dy, dz (x ``servo.MAX_DELTA_POS`` = 0.02 m per step), dyaw
  (x ``servo.MAX_DELTA_YAW`` = 0.2 rad per step), gripper (absolute: -1 fully open 0.18 m, +1 closed;
  opening = 0.09 * (1 - a)). The TCP target moves by the delta (table frame) and is clipped to the
  workspace; the force-limited servos track it for ``N_SUBSTEPS`` x 2 ms = 0.1 s (10 Hz control).
``"grasp"``: Box(-1, 1, (4,)) = (x, y, yaw, height): x = 0.22 a0, y = 0.22 a1 (m, table frame),
  yaw = (pi/2) a2, height = 0.022 + 0.114 (a3 + 1) m (TCP above the table: 0.022..0.25). One
  step runs the primitive of :mod:`ycb_grasp.control.grasp` (open hand placed above the grasp
  at the safe height -> descend -> close -> lift 0.2 m -> hold 1 s, stopping once the outcome is
  decided), and the episode terminates.

Reward (``reward_mode``)
------------------------
``"sparse"``: 1 on the success step, else 0.
``"dense"``: 1 on the success step; otherwise ``(reach + grasped + lift) / 3 - 1`` in [-1, 0):
  reach = 1 - tanh(10 d) with d the TCP-to-target-centre distance (m), grasped = is_grasped,
  lift = clip(height gain / 0.10, 0, 1) while grasped. Every unsuccessful step costs, so
  finishing the task is always better than hovering.

Success
-------
The target is lifted >= 0.10 m above its resting height (body origin z after settling) while
grasped (both pads touch it, no other object touches the gripper), continuously for 1.0 s of
simulated time (checked at every control step). The episode then terminates.

Helpers for scripted policies and data generation (on ``env.unwrapped``)
-----------------------------------------------------------------------
``K``, ``T_world_cam``, ``T_cam_world``, ``table_height``, ``workspace``, ``control_dt``;
``models`` (obj_id -> ObjectModel of the spawned objects), ``target_obj_id``,
``target_pose_cam()`` / ``object_pose_cam(i)`` / ``object_pose_world(i)`` (4x4),
``gripper_state()``, ``is_grasped()``, ``target_lift()``; ``action_towards(pos, yaw, opening)``
(the ee_delta action that drives the servo targets towards a TCP pose at full speed) and
``grasp_action(x, y, yaw, height)`` (metric grasp -> normalised grasp-mode action);
``render_camera()``, ``render_depth()``, ``segmentation(only=None)`` (per-pixel obj_id; ``only``
renders just the listed obj_ids, un-occluded); ``set_camera_pose(T_world_cam)`` (move the camera
until the next reset; ``nominal_T_world_cam`` is its placement before randomisation).
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from scipy.spatial import ConvexHull

from ycb_grasp.sim import camera as cam
from ycb_grasp.sim.collision import DecompositionSettings, collision_geometries
from ycb_grasp.control.grasp import GraspCommand, execute_grasp
from ycb_grasp.sim.health import HealthMonitor
from ycb_grasp.sim.objects import ObjectModel, load_model, resolve_names, spec
from ycb_grasp.observations import MAX_SLOTS, OBS_MODES, observation_space, observe, pose_errors, select_slots
from ycb_grasp.sim.randomization import SceneLook, randomization_parts
from ycb_grasp.sim.render import OffscreenRenderer
from ycb_grasp.sim.robot import MAX_OPENING, Gripper, GripperState
from ycb_grasp.sim.scene import GROUP_HIDDEN, GROUP_VISUAL, RenderSettings, Workspace, build_model
from ycb_grasp.control.ee_delta import next_targets, opening_of
from ycb_grasp.control.ee_delta import action_towards as servo_action_towards
from ycb_grasp.sim.spawn import deepest_penetration, max_speeds, sample_layout
from ycb_grasp.sim.stable_poses import stable_poses

if TYPE_CHECKING:
    from ycb_grasp.estimators import Estimate, PoseEstimator

N_SUBSTEPS = 50
LIFT_SUCCESS = 0.10
HOLD_TIME = 1.0
#: grasp-mode mapping of the normalised action (see the module docstring)
#: settling at reset
SETTLE_MAX_TIME = 3.0
SETTLE_SPEED, SETTLE_SPIN = 0.005, 0.05
MAX_PENETRATION = 0.003
MAX_LAYOUT_ATTEMPTS = 50
SPAWN_ORIENTATIONS = ("resting", "random")


def _parse_count(num_objects: int | tuple[int, int] | None, n_available: int) -> tuple[int, int]:
    if num_objects is None:
        return 1, min(MAX_SLOTS, n_available)
    lo, hi = (num_objects, num_objects) if np.isscalar(num_objects) else tuple(num_objects)
    if not (isinstance(lo, (int, np.integer)) and isinstance(hi, (int, np.integer)) and 1 <= lo <= hi <= MAX_SLOTS):
        raise ValueError(f"num_objects must be an int or (lo, hi) with 1 <= lo <= hi <= {MAX_SLOTS}; got {num_objects!r}")
    if hi > n_available:
        raise ValueError(f"num_objects={num_objects!r} needs at least {hi} objects but the objects list has {n_available}")
    return int(lo), int(hi)


class YCBGraspEnv(gym.Env):
    """Tabletop grasping of YCB-Video objects (see the module docstring for spaces and rules).

    Args:
        objects: names or obj_ids the episodes draw from (default: all 21).
        num_objects: objects per episode, an int or an inclusive range (lo, hi), 1..5
            (default: (1, min(5, len(objects)))).
        target: name/obj_id of the object to grasp (must be in ``objects``; it is always spawned),
            or None for a random spawned object.
        obs_mode: ``"state"``, ``"rgb"`` or ``"pose"``.
        control_mode: ``"ee_delta"`` or ``"grasp"``.
        reward_mode: ``"sparse"`` or ``"dense"``.
        camera_size: (W, H) of the camera image; K is the YCB-V K scaled to it.
        render_mode: None or ``"rgb_array"`` (the camera image).
        render_settings: ``"fast"`` (default), ``"realistic"`` or a :class:`RenderSettings`.
        domain_randomization: vary the scene's look per episode: True = all of lighting, table look
            and camera pose (1 cm, 1 deg); a subset of :data:`ycb_grasp.sim.randomization.RANDOMIZABLE` (names or a comma list)
            = only those parts; False = none.
        models_root: folder of the YCB models (default: ``$YCB_GRASP_MODELS`` or the download cache).
        collision_settings: CoACD settings for the concave objects.
        estimator: ``obs_mode="pose"`` only: a registered estimator name (:func:`ycb_grasp.estimators.estimator_names`)
            (default ``"oracle"``) or a :class:`~ycb_grasp.estimators.PoseEstimator` instance.
        estimator_kwargs: keyword arguments for ``make_estimator`` when ``estimator`` is a name.
        estimate_every_step: ``obs_mode="pose"``: run the estimator after every step too (by default
            it runs once per episode, at reset, before the gripper enters the view).
        spawn_orientation: ``"resting"`` (default): objects start in one of their resting poses
            (:mod:`ycb_grasp.sim.stable_poses`, drawn by how often a random drop ends there) with a
            uniform yaw, and settle in ~0.2 s of simulated time; ``"random"``: uniformly random
            orientations that tumble to rest (~1 s; the only layouts before this option).
        flat_slots: ``obj_rot`` (45,) and ``obj_pos`` (15,), the slots concatenated, instead of
            (5, 9) and (5, 3): 1-D vectors, as stable-baselines3's default policies expect.
        sleep: MuJoCo's island sleeping (``mjENBL_SLEEP``): bodies at rest (parked objects, objects
            nothing touches) are not simulated until a contact wakes them. Off = every body
            every step (slower, e.g. for a physics study).

    ``reset(options={"target": name_or_obj_id})`` picks the episode's target (it must be in
    ``objects``), overriding ``target`` for that episode.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        objects: list[str | int] | None = None,
        num_objects: int | tuple[int, int] | None = None,
        target: str | int | None = None,
        obs_mode: str = "state",
        control_mode: str = "ee_delta",
        reward_mode: str = "sparse",
        camera_size: tuple[int, int] = cam.YCBV_WH,
        render_mode: str | None = None,
        render_settings: str | RenderSettings = "fast",
        domain_randomization: bool | str | Iterable[str] = False,
        models_root: str | os.PathLike | None = None,
        collision_settings: DecompositionSettings | None = None,
        estimator: str | PoseEstimator | None = None,
        estimator_kwargs: dict[str, Any] | None = None,
        estimate_every_step: bool = False,
        spawn_orientation: str = "resting",
        flat_slots: bool = False,
        sleep: bool = True,
    ) -> None:
        for arg, value, allowed in (("obs_mode", obs_mode, OBS_MODES),
                                    ("control_mode", control_mode, ("ee_delta", "grasp")),
                                    ("reward_mode", reward_mode, ("sparse", "dense")),
                                    ("spawn_orientation", spawn_orientation, SPAWN_ORIENTATIONS)):
            if value not in allowed:
                raise ValueError(f"{arg}={value!r} is not supported; use one of {list(allowed)}")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode={render_mode!r} is not supported; use None or 'rgb_array' (headless)")
        self.obs_mode, self.control_mode, self.reward_mode = obs_mode, control_mode, reward_mode
        self.render_mode = render_mode
        self.camera_size = cam.validate_wh(camera_size)
        self.render_settings = RenderSettings.from_name(render_settings)
        self.randomized_parts = randomization_parts(domain_randomization)
        self.domain_randomization = bool(self.randomized_parts)
        self.workspace = Workspace()

        names = resolve_names(objects)
        if len(set(names)) != len(names):
            raise ValueError(f"the objects list names an object twice: {names}")
        self.num_objects = _parse_count(num_objects, len(names))
        self.target_name = None if target is None else spec(target).name
        if self.target_name is not None and self.target_name not in names:
            raise ValueError(f"target {self.target_name} is not in the objects list {names}")

        self.object_models: list[ObjectModel] = [load_model(n, models_root) for n in names]
        geometry = collision_geometries(self.object_models, collision_settings)
        self.model, self.index = build_model(
            [(m, geometry[m.name]) for m in self.object_models], self.camera_size, self.render_settings,
            workspace=self.workspace)
        if sleep:
            self.model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_SLEEP
        self.data = mujoco.MjData(self.model)
        self.gripper = Gripper(self.model, self.index, self.workspace)
        self.health = HealthMonitor()
        self._hulls = [m.vertices[ConvexHull(m.vertices).vertices] for m in self.object_models]
        self._footprint = [float(np.prod(np.sort(m.extents)[1:])) for m in self.object_models]  # m^2
        self.spawn_orientation, self.flat_slots = spawn_orientation, bool(flat_slots)
        self._resting = ([stable_poses(m.name, h, self.model.body_ipos[self.index.obj_body[i]])
                          for i, (m, h) in enumerate(zip(self.object_models, self._hulls))]
                         if spawn_orientation == "resting" else None)
        self._look = SceneLook(self.model, self.index)
        self.K = cam.intrinsics(self.camera_size)
        self._renderer = OffscreenRenderer(self.camera_size)

        self._setup_estimator(estimator, estimator_kwargs, estimate_every_step)
        self.observation_space = observation_space(obs_mode, self.workspace, self.camera_size, self.flat_slots)
        if control_mode == "ee_delta":
            self.action_space = spaces.Box(-1.0, 1.0, (5,), np.float32)
        else:
            self.action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)

        # episode state (set by reset)
        self.active: np.ndarray = np.zeros(0, dtype=int)  # object indices spawned, sorted by obj_id
        self.target_index = -1
        self.rest_height = 0.0
        self.hold_time = 0.0
        self.success = False
        self.physics_error: str | None = None
        self.T_world_cam = np.eye(4)
        self._last_obs: dict[str, Any] | None = None
        self._closed = False

    # ------------------------------------------------------------------ pose estimation (obs_mode="pose")
    def _setup_estimator(self, estimator: "str | PoseEstimator | None", kwargs: dict[str, Any] | None,
                         every_step: bool) -> None:
        self.estimator: PoseEstimator | None = None
        self.pose_estimates: list[Estimate] = []
        self.target_estimate: Estimate | None = None
        if self.obs_mode != "pose":
            if estimator is not None or kwargs or every_step:
                raise ValueError(f"estimator, estimator_kwargs and estimate_every_step need obs_mode='pose'; "
                                 f"got obs_mode={self.obs_mode!r}")
            return
        from ycb_grasp.estimators import PoseEstimator, make_estimator

        self._owns_estimator = not isinstance(estimator, PoseEstimator)
        if isinstance(estimator, PoseEstimator):
            if kwargs:
                raise ValueError("estimator_kwargs only apply to an estimator given by name, not an instance")
            self.estimator = estimator
        elif estimator is None or isinstance(estimator, str):
            self.estimator = make_estimator(estimator or "oracle", **(kwargs or {}))
        else:
            raise ValueError(f"estimator must be a name or a PoseEstimator instance, got {type(estimator).__name__}")
        self.estimator.bind(self)
        self.estimate_every_step = bool(every_step)
        self._pose_info: dict[str, Any] = {}
        self.estimator_latency = float("nan")  # seconds of the last estimate() call
        self._model_points: dict[int, np.ndarray] = {}  # object index -> (P, 3) model points, m

    def _estimate_poses(self) -> None:
        """Run the estimator on the current camera image; fill the slots and the target's pose error."""
        rgb = self.render_camera()
        start = time.perf_counter()
        raw = self.estimator.estimate(rgb, self.K.copy())
        latency = time.perf_counter() - start
        self.pose_estimates = select_slots(raw, MAX_SLOTS)
        self.target_estimate = next((e for e in self.pose_estimates if e.obj_id == self.target_obj_id), None)
        i = self.target_index
        if i not in self._model_points:
            self._model_points[i] = self.object_models[i].sample_points(1500, seed=0)
        T = self.target_pose_cam()
        add_m, add_s_m = pose_errors(self._model_points[i], T[:3, :3], T[:3, 3], self.target_estimate)
        self.estimator_latency = latency
        self._pose_info = {"target_detected": self.target_estimate is not None, "target_add": add_m,
                           "target_add_s": add_s_m}

    # ------------------------------------------------------------------ public helpers (scripted policies, tests)
    @property
    def control_dt(self) -> float:
        """Simulated seconds per env step in ee_delta mode."""
        return N_SUBSTEPS * self.model.opt.timestep

    @property
    def table_height(self) -> float:
        """z of the table surface in the world (= table) frame, metres."""
        return self.workspace.table_height

    @property
    def T_cam_world(self) -> np.ndarray:
        """(4, 4) world -> OpenCV camera transform."""
        return cam.invert(self.T_world_cam)

    @property
    def models(self) -> dict[int, ObjectModel]:
        """ObjectModel of each spawned object, keyed by obj_id."""
        return {self.object_models[i].obj_id: self.object_models[i] for i in self.active}

    @property
    def target_obj_id(self) -> int:
        return int(self.object_models[self.target_index].obj_id)

    def object_pose_world(self, i: int) -> np.ndarray:
        """(4, 4) model frame -> world of object index ``i`` (index into ``object_models``)."""
        T = np.eye(4)
        T[:3, :3] = self.data.xmat[self.index.obj_body[i]].reshape(3, 3)
        T[:3, 3] = self.data.xpos[self.index.obj_body[i]]
        return T

    def object_pose_cam(self, i: int) -> np.ndarray:
        """(4, 4) model frame -> OpenCV camera frame of object index ``i``."""
        return self.T_cam_world @ self.object_pose_world(i)

    def target_pose_cam(self) -> np.ndarray:
        """(4, 4) ground-truth pose of the target in the camera frame (what a pose estimator returns)."""
        return self.object_pose_cam(self.target_index)

    def gripper_state(self) -> GripperState:
        """Measured TCP position (table frame, m), yaw (rad) and jaw opening (m)."""
        return self.gripper.state(self.data)

    def is_grasped(self) -> bool:
        """Both pads touch the target and no other object touches the gripper."""
        return self.target_index >= 0 and self.gripper.is_grasping(self.data, self.target_index)

    def target_lift(self) -> float:
        """Height of the target's body origin above its resting height after settling, metres."""
        return float(self.data.xpos[self.index.obj_body[self.target_index], 2] - self.rest_height)

    def action_towards(self, pos: np.ndarray, yaw: float, opening: float) -> np.ndarray:
        """ee_delta action (5,) that moves the servo targets towards a TCP pose (table frame).

        The position/yaw deltas are clipped to one step's maximum, so calling this every step
        drives the gripper to ``pos``/``yaw`` at full speed; the jaw is commanded to ``opening``
        (metres, 0..0.18) directly.
        """
        tpos, tyaw, _ = self.gripper.target(self.data)
        return servo_action_towards(tpos, tyaw, pos, yaw, opening, MAX_OPENING)

    def grasp_action(self, x: float, y: float, yaw: float, height: float) -> np.ndarray:
        """Normalised grasp-mode action (4,) for a grasp at (x, y) m, yaw rad, TCP height m above the table."""
        return GraspCommand(x, y, yaw, height).to_action()

    def render_camera(self) -> np.ndarray:
        """(H, W, 3) uint8 camera image, row 0 at the top (OpenCV convention)."""
        return self._renderer.rgb(self.model, self.data, self.index.camera)

    def render_depth(self) -> np.ndarray:
        """(H, W) float32 depth along the camera's optical axis (OpenCV z), metres."""
        return self._renderer.depth(self.model, self.data, self.index.camera)

    def segmentation(self, only: Sequence[int] | None = None) -> np.ndarray:
        """(H, W) int32 obj_id of the object seen at each pixel (0 = no object).

        Args:
            only: obj_ids of spawned objects to render alone: every other geom (other objects,
                table, gripper) is hidden for this render, so their masks are un-occluded
                silhouettes. None = the scene as the camera sees it.

        Raises:
            ValueError: ``only`` names an obj_id that is not spawned in this episode.
        """
        if only is None:
            return self._segment()
        spawned = {self.object_models[i].obj_id: int(i) for i in self.active}
        missing = sorted(set(int(o) for o in only) - set(spawned))
        if missing:
            raise ValueError(f"segmentation(only=...) names obj_ids {missing} that are not spawned; "
                             f"spawned: {sorted(spawned)}")
        m = self.model
        saved = m.geom_group.copy()
        try:
            m.geom_group[:] = GROUP_HIDDEN
            for o in only:
                m.geom_group[self.index.obj_visual_geoms[spawned[int(o)]]] = GROUP_VISUAL
            return self._segment()
        finally:
            m.geom_group[:] = saved

    def _segment(self) -> np.ndarray:
        geom = self._renderer.segmentation(self.model, self.data, self.index.camera)  # geom ids, -1 = none
        owner = np.where(geom >= 0, self.index.geom_object[np.maximum(geom, 0)], -1)
        ids = np.array([m.obj_id for m in self.object_models] + [0], dtype=np.int32)
        return ids[owner]  # owner -1 picks the trailing 0

    @property
    def nominal_T_world_cam(self) -> np.ndarray:
        """(4, 4) OpenCV camera -> world of the camera as built, before randomisation or moves."""
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, self._look.cam_quat)
        return cam.T_world_cam_cv(self._look.cam_pos, R)

    def set_camera_pose(self, T_world_cam: np.ndarray) -> None:
        """Move the camera to ``T_world_cam`` ((4, 4) OpenCV camera -> world, metres) until the next
        reset; the physics is untouched, ``T_world_cam``/``T_cam_world`` follow.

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
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, (R @ cam.MJ_TO_CV).reshape(-1))  # OpenCV -> MuJoCo camera axes
        c = self.index.camera
        self.model.cam_pos[c], self.model.cam_quat[c] = T[:3, 3], quat
        flags = self.model.opt.enableflags  # island sleeping skips the resting world's cameras: not this once
        self.model.opt.enableflags = flags & ~int(mujoco.mjtEnableBit.mjENBL_SLEEP)
        try:
            mujoco.mj_camlight(self.model, self.data)
        finally:
            self.model.opt.enableflags = flags
        self._update_camera_pose()

    # ------------------------------------------------------------------ reset
    def _check_open(self, call: str) -> None:
        if self._closed:
            raise RuntimeError(f"{call}() on a closed YCBGrasp env: close() freed its renderer and estimator; "
                               "make a new env with gym.make")

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        self._check_open("reset")
        super().reset(seed=seed)
        options = options or {}
        if set(options) - {"target"}:
            raise ValueError(f"unknown reset options {sorted(set(options) - {'target'})}; the only option is 'target'")
        target_name = spec(options["target"]).name if "target" in options else self.target_name
        if target_name is not None and target_name not in self.index.object_names:
            raise ValueError(f"reset target {target_name} is not in the objects list {list(self.index.object_names)}")
        rng = self.np_random
        m, d, idx = self.model, self.data, self.index
        lo, hi = self.num_objects
        n = int(rng.integers(lo, hi + 1))
        for _ in range(MAX_LAYOUT_ATTEMPTS):
            chosen = self._choose_objects(rng, n, target_name)
            self._look.restore()
            if self.domain_randomization:
                self._look.randomize(rng, self.randomized_parts)
            mujoco.mj_resetData(m, d)
            self._park_all()
            chosen.sort(key=lambda i: -self._footprint[i])  # big objects first: they are hardest to fit
            layout = sample_layout(rng, [self._hulls[i] for i in chosen], self.workspace.spawn_x,
                                   self.workspace.spawn_y, self.table_height,
                                   orientations=None if self._resting is None else [self._resting[i] for i in chosen])
            if layout is None:
                continue
            for i, p in zip(chosen, layout):
                self._activate(i, p.pos, p.quat)
            self.gripper.teleport(d, np.array(self.workspace.home), 0.0, MAX_OPENING)
            self.active = np.array(sorted(chosen, key=lambda i: self.object_models[i].obj_id), dtype=int)
            if self._settle():
                break
        else:
            raise RuntimeError(
                f"could not settle a layout of {n} objects in {MAX_LAYOUT_ATTEMPTS} attempts; "
                "use fewer or smaller objects")
        if target_name is not None:
            self.target_index = self.index.object_names.index(target_name)
        else:
            self.target_index = int(rng.choice(self.active))
        self.rest_height = float(d.xpos[idx.obj_body[self.target_index], 2])
        self.hold_time, self.success, self.physics_error = 0.0, False, None
        self.health.reset(d)
        self._update_camera_pose()
        if self.estimator is not None:
            self.estimator.reset(seed)
            self._estimate_poses()
        obs = observe(self)
        self._last_obs = obs
        return obs, self._info(estimated=self.estimator is not None)

    def _choose_objects(self, rng: np.random.Generator, n: int, target_name: str | None) -> list[int]:
        pool = list(range(len(self.object_models)))
        if target_name is None:
            return [int(i) for i in rng.choice(pool, n, replace=False)]
        t = self.index.object_names.index(target_name)
        rest = [i for i in pool if i != t]
        return [t] + [int(i) for i in rng.choice(rest, n - 1, replace=False)]

    def _park_all(self) -> None:
        """Hide every object below the floor: no collisions, gravity-compensated, at rest."""
        m, d, idx = self.model, self.data, self.index
        for i in range(len(self.object_models)):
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

    def _settle(self) -> bool:
        """Simulate until the active objects rest; False if they do not, leave the table or interpenetrate."""
        m, d, idx = self.model, self.data, self.index
        qvel = idx.obj_qvel[self.active]
        qpos = idx.obj_qpos[self.active]
        self.health.reset(d)
        mujoco.mj_forward(m, d)
        steps = 0
        at_rest = False
        while steps * m.opt.timestep < SETTLE_MAX_TIME:
            mujoco.mj_step(m, d, nstep=25)
            steps += 25
            speed, spin = max_speeds(d, qvel)
            if speed < SETTLE_SPEED and spin < SETTLE_SPIN and steps * m.opt.timestep >= 0.2:
                at_rest = True
                break
        if not at_rest or self.health.check(d, qpos, qvel) is not None:
            return False
        xyz = d.qpos[qpos[:, None] + np.arange(3)]
        ws = self.workspace
        e = ws.settled_margin
        inside = ((xyz[:, 0] > ws.spawn_x[0] - e) & (xyz[:, 0] < ws.spawn_x[1] + e)
                  & (xyz[:, 1] > ws.spawn_y[0] - e) & (xyz[:, 1] < ws.spawn_y[1] + e)
                  & (xyz[:, 2] > self.table_height))
        if not inside.all():
            return False
        return deepest_penetration(d, idx.geom_object, self.active) <= MAX_PENETRATION

    def _update_camera_pose(self) -> None:
        c = self.index.camera
        self.T_world_cam = cam.T_world_cam_cv(self.data.cam_xpos[c], self.data.cam_xmat[c])

    # ------------------------------------------------------------------ step
    def _validate_action(self, action: Any) -> np.ndarray:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape} for control_mode="
                             f"{self.control_mode!r}; got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action contains NaN or inf: {a.tolist()}; actions must be finite numbers in [-1, 1]")
        return np.clip(a, -1.0, 1.0)

    def step(self, action: Any):
        self._check_open("step")
        if self._last_obs is None:
            raise RuntimeError("call reset() before step()")
        if self.physics_error is not None:
            raise RuntimeError(f"the episode was truncated by a physics error ({self.physics_error}); call reset()")
        a = self._validate_action(action)
        if self.control_mode == "ee_delta":
            self._apply_delta(a)
            self.physics_error = self._simulate(N_SUBSTEPS)
            if self.physics_error is None:
                self._update_hold(self.control_dt)
        else:
            self.physics_error = execute_grasp(self, GraspCommand.from_action(a))
        if self.physics_error is not None:
            info = self._info()
            return self._last_obs, 0.0, False, True, info
        estimated = self.estimator is not None and self.estimate_every_step
        if estimated:
            self._estimate_poses()
        obs = observe(self)
        self._last_obs = obs
        terminated = self.success or self.control_mode == "grasp"
        return obs, self._reward(), terminated, False, self._info(estimated)

    def _apply_delta(self, a: np.ndarray) -> None:
        tpos, tyaw, _ = self.gripper.target(self.data)
        st = self.gripper_state()
        pos, yaw = next_targets(tpos, tyaw, st.pos, st.yaw, a)  # anti-windup: at most 2 steps ahead of the TCP
        self.gripper.command(self.data, pos, yaw, opening_of(a[4], MAX_OPENING))

    def _simulate(self, nstep: int) -> str | None:
        mujoco.mj_step(self.model, self.data, nstep=nstep)
        return self.health.check(self.data, self.index.obj_qpos[self.active], self.index.obj_qvel[self.active])

    def _holding(self) -> bool:
        return self.is_grasped() and self.target_lift() >= LIFT_SUCCESS

    def _update_hold(self, dt: float) -> None:
        self.hold_time = self.hold_time + dt if self._holding() else 0.0
        if self.hold_time >= HOLD_TIME - 1e-9:
            self.success = True

    def _reward(self) -> float:
        if self.success:
            return 1.0
        if self.reward_mode == "sparse":
            return 0.0
        tcp = self.gripper_state().pos
        centre = self.data.xpos[self.index.obj_body[self.target_index]]
        reach = 1.0 - np.tanh(10.0 * np.linalg.norm(tcp - centre))
        grasped = float(self.is_grasped())
        lift = grasped * float(np.clip(self.target_lift() / LIFT_SUCCESS, 0.0, 1.0))
        return float((reach + grasped + lift) / 3.0 - 1.0)

    def _info(self, estimated: bool = False) -> dict[str, Any]:
        """The info dict; ``estimated``: the estimator ran in this call (its wall-clock latency is added)."""
        info = {
            "success": bool(self.success),
            "is_grasped": bool(self.physics_error is None and self.is_grasped()),
            "target_obj_id": self.target_obj_id,
            "K": self.K.copy(),
            "T_world_cam": self.T_world_cam.copy(),
            "lift": self.target_lift() if self.physics_error is None else 0.0,
            "hold_time": float(self.hold_time),
        }
        if self.physics_error is not None:
            info["physics_error"] = self.physics_error
        if self.estimator is not None:
            info.update(self._pose_info)
        if estimated:
            info["estimator_latency"] = self.estimator_latency
        return info

    # ------------------------------------------------------------------ rendering and lifetime
    def render(self) -> np.ndarray | None:
        self._check_open("render")
        if self.render_mode == "rgb_array":
            return self.render_camera()
        return None

    def close(self) -> None:
        """Free the GL context and an owned estimator; idempotent. reset/step/render then raise."""
        if self._closed:
            return
        if self.estimator is not None and self._owns_estimator:
            self.estimator.close()
        self._renderer.close()
        self._closed = True
        super().close()

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = OffscreenRenderer(self.camera_size)  # GL contexts do not pickle
        state["_closed"] = False  # a copy gets a renderer of its own
        return state
