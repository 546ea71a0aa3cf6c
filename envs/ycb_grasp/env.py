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
-------------------------------------------------------------------
``"state"`` (Dict), S slots sorted by obj_id, padded with zeros (S = ``num_slots``: 5, or the
  most objects a scene holds when that is more, e.g. 10 in ``clutter``):
  ``obj_ids`` (S,) int64 (0 = empty slot), ``obj_mask`` (S,) int8, ``obj_rot`` (S, 9) float32
  (R_cam_obj row-major), ``obj_pos`` (S, 3) float32 (t_cam_obj, m), ``target_slot`` int,
  ``target_obj_id`` int, ``proprio`` (6,) float32.
``"rgb"`` (Dict): ``image`` (H, W, 3) uint8 (row 0 at the top), ``proprio``, ``target_obj_id``.
``"pose"`` (Dict): the output of a pose estimator (``estimator=``, see :mod:`ycb_grasp.estimators`)
  run on the rendered camera image at reset (and after every step with ``estimate_every_step``),
  S slots sorted by obj_id, padded with zeros: ``obj_ids``, ``obj_mask``, ``obj_score`` (S,) float32,
  ``obj_rot``, ``obj_pos`` (estimated, clipped to the space), ``target_slot`` (slot of the target's
  estimate, S = the target was not detected), ``target_obj_id``, ``proprio``. The best-scoring
  estimate per obj_id is kept (top S by score). ``info`` adds ``target_detected`` and
  ``target_add`` / ``target_add_s`` (m) of the target's estimate against the ground truth at the
  time of the estimate (inf when missed), and, in the info of a call that ran the estimator,
  ``estimator_latency`` (s, the ``estimate`` call alone; wall-clock, so kept out of other infos
  to leave them deterministic). The full-precision estimates are
  ``env.unwrapped.pose_estimates`` / ``target_estimate``.
``proprio`` = [tcp_x, tcp_y, tcp_z (table frame, m), yaw (rad), opening (m), is_grasped (0/1)].

Wrist camera (``wrist_camera=True``; :mod:`ycb_grasp.sim.wrist_camera`)
-----------------------------------------------------------------------
An eye-in-hand camera on the gripper, on the TCP axis 0.074 m above the TCP, looking down between
the fingers (image right = the hand's +x, image down = its -y; at yaw 0 world +x and -y). Its image
is ``wrist_camera_size`` (W, H) (default ``camera_size``); its K is the YCB-V K of that size with the
focal lengths x 0.4 (a 74 x 59 degree view). ``"rgb"`` observations gain ``wrist_image`` (H, W, 3)
uint8; every ``info`` gains ``K_wrist`` (3x3) and ``T_world_wrist`` (4x4, OpenCV wrist camera -> world,
the pose the image is rendered from); ``env.unwrapped.render_wrist()`` renders it in any ``obs_mode``.
The scenario's image corruption applies to the fixed camera only. The wrist camera changes neither
the physics nor the fixed camera's images; without it no key, space or renderer is added.

Actions (``control_mode``; :mod:`ycb_grasp.control`); out-of-range values are clipped to [-1, 1], NaN/inf raise ValueError
--------------------------------------------------------------------------------------------------------------
``"ee_delta"``: Box(-1, 1, (5,)): dx, dy, dz (x ``control.ee_delta.MAX_DELTA_POS`` = 0.02 m per step), dyaw
  (x ``MAX_DELTA_YAW`` = 0.2 rad per step), gripper (absolute: -1 fully open 0.18 m, +1 closed;
  opening = 0.09 * (1 - a)). The TCP target moves by the delta (table frame) and is clipped to the
  workspace; the force-limited servos track it for ``N_SUBSTEPS`` x 2 ms = 0.1 s (10 Hz control).
``"grasp"``: Box(-1, 1, (4,)) = (x, y, yaw, height): x = 0.22 a0, y = 0.22 a1 (m, table frame),
  yaw = (pi/2) a2, height = 0.022 + 0.114 (a3 + 1) m (TCP above the table: 0.022..0.25). One
  step runs the primitive of :mod:`ycb_grasp.control.grasp` (open hand placed above the grasp
  at the safe height -> descend -> close -> lift 0.2 m -> hold 1 s, stopping once the outcome is
  decided), and the episode terminates.

Reward (``reward_mode``; :mod:`ycb_grasp.tasks.pick`)
-----------------------------------------------------
``"sparse"``: 1 on the success step, else 0.
``"dense"``: 1 on the success step; otherwise ``(reach + grasped + lift) / 3 - 1`` in [-1, 0):
  reach = 1 - tanh(10 d) with d the TCP-to-target-centre distance (m), grasped = is_grasped,
  lift = clip(height gain / 0.10, 0, 1) while grasped. Every unsuccessful step costs, so
  finishing the task is always better than hovering.

Success (:mod:`ycb_grasp.tasks.pick`)
-------------------------------------
The target is lifted >= 0.10 m above its resting height (body origin z after settling) while
grasped (both pads touch it, no other object touches the gripper), continuously for 1.0 s of
simulated time (checked at every control step). The episode then terminates. A failed
episode's cause, read from the simulation's contacts, is ``failure_cause()``
(:mod:`ycb_grasp.tasks.outcome`).

Scenarios (:mod:`ycb_grasp.tasks.scenarios`)
--------------------------------------------
``scenario="pick"`` (default), ``"clutter"``, ``"shift"`` or a plugin's: a preset of
``num_objects``, ``spawn_area``, ``view_shift`` and ``image_corruption``; those keyword arguments,
when given, override the preset's.

Helpers for scripted policies and data generation (on ``env.unwrapped``)
------------------------------------------------------------------------
``K``, ``T_world_cam``, ``T_cam_world``, ``table_height``, ``workspace``, ``control_dt``;
``models`` (obj_id -> ObjectModel of the spawned objects), ``target_obj_id``,
``target_pose_cam()`` / ``object_pose_cam(i)`` / ``object_pose_world(i)`` (4x4),
``gripper_state()``, ``is_grasped()``, ``target_lift()``; ``action_towards(pos, yaw, opening)``
(the ee_delta action that drives the servo targets towards a TCP pose at full speed) and
``grasp_action(x, y, yaw, height)`` (metric grasp -> normalised grasp-mode action);
``render_camera()`` (with the scenario's image corruption), ``render_depth()``,
``segmentation(only=None)`` (per-pixel obj_id; ``only`` renders just the listed obj_ids,
un-occluded), ``target_visible_fraction(camera="fixed")``; ``set_camera_pose(T_world_cam)`` (move the camera
until the next reset; ``nominal_T_world_cam`` is its placement before randomisation).
With ``obs_mode="pose"`` and the wrist camera: ``look_wrist()`` (estimate on the wrist image now, the
slots unchanged: :class:`~ycb_grasp.perception.Look`) and, in ``grasp`` mode, ``move_hand_to(pos, yaw)``
(the open hand to a look pose the way the grasp primitive's transit goes).
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from ycb_grasp.control import make_controller
from ycb_grasp.control.ee_delta import EEDeltaController
from ycb_grasp.control.ee_delta import action_towards as servo_action_towards
from ycb_grasp.control.grasp import GraspCommand
from ycb_grasp.choices import OBS_MODES
from ycb_grasp.observations import DEFAULT_SLOTS, observation_space, observe
from ycb_grasp.perception import Perception
from ycb_grasp.sim import camera as cam
from ycb_grasp.sim.collision import DecompositionSettings
from ycb_grasp.sim.objects import ObjectModel, resolve_names, spec
from ycb_grasp.sim.randomization import ViewShift, randomization_parts
from ycb_grasp.sim.robot import MAX_OPENING, GripperState
from ycb_grasp.sim.scene import RenderSettings
from ycb_grasp.sim.sensor import CorruptedCamera, ImageCorruption
from ycb_grasp.sim.spawn import SpawnArea
from ycb_grasp.sim.world import World
from ycb_grasp.tasks.pick import MAX_OBJECTS, PickTask, parse_count
from ycb_grasp.tasks.scenarios import Scenario, make_scenario

if TYPE_CHECKING:
    from ycb_grasp.estimators import Estimate, PoseEstimator
    from ycb_grasp.perception import Look


class YCBGraspEnv(gym.Env):
    """Tabletop grasping of YCB-Video objects (see the module docstring for spaces and rules).

    A thin composition: the :class:`~ycb_grasp.sim.world.World` (scene, physics, camera), the
    controller of ``control_mode`` (:mod:`ycb_grasp.control`), the pick task (spawning, reward,
    success: :mod:`ycb_grasp.tasks.pick`), the observation builder (:mod:`ycb_grasp.observations`)
    and, for ``obs_mode="pose"``, a pose estimator (:mod:`ycb_grasp.perception`).

    Args:
        objects: names, short names, YCB codes or obj_ids the episodes draw from (default: all 21).
        num_objects: objects per episode, an int or an inclusive range (lo, hi), 1..10
            (default: the scenario's, else (1, min(5, len(objects)))).
        target: an object of ``objects`` to grasp (it is always spawned), or None for a random
            spawned object.
        obs_mode: ``"state"``, ``"rgb"`` or ``"pose"``.
        control_mode: ``"ee_delta"`` or ``"grasp"``.
        reward_mode: ``"sparse"`` or ``"dense"``.
        camera_size: (W, H) of the camera image; K is the YCB-V K scaled to it.
        render_mode: None or ``"rgb_array"`` (the camera image).
        render_settings: ``"fast"`` (default), ``"realistic"`` or a :class:`RenderSettings`.
        domain_randomization: vary the scene's look per episode: True = lighting, table look and
            camera pose (1 cm, 1 deg); a subset of :data:`ycb_grasp.sim.randomization.RANDOMIZABLE`
            (names or a comma list; ``place_zone`` shows the clear task's mark in half of the
            episodes) = only those parts; False = none.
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
            orientations that tumble to rest (~1 s).
        flat_slots: ``obj_rot`` (45,) and ``obj_pos`` (15,), the slots concatenated, instead of
            (5, 9) and (5, 3): 1-D vectors, as stable-baselines3's default policies expect.
        sleep: MuJoCo's island sleeping (``mjENBL_SLEEP``): bodies at rest (parked objects, objects
            nothing touches) are not simulated until a contact wakes them. Off = every body
            every step (slower, e.g. for a physics study).
        scenario: a registered scenario name (:func:`ycb_grasp.tasks.scenarios.scenario_names`;
            default ``"pick"``) or a :class:`~ycb_grasp.tasks.scenarios.Scenario`.
        spawn_area: where and how objects are dropped (default: the scenario's, else the
            workspace's spawn box).
        view_shift: camera and lights beyond domain randomisation's ranges, drawn per episode
            (default: the scenario's, else none).
        image_corruption: camera-sensor corruptions of every camera image, drawn per episode
            (default: the scenario's, else none).
        wrist_camera: add the eye-in-hand camera on the gripper (see the module docstring).
        wrist_camera_size: (W, H) of its image (default ``camera_size``); needs ``wrist_camera=True``.

    ``reset(options={"target": object})`` picks the episode's target (it must be in ``objects``),
    overriding ``target`` for that episode.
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
        scenario: str | Scenario | None = None,
        spawn_area: SpawnArea | None = None,
        view_shift: ViewShift | None = None,
        image_corruption: ImageCorruption | None = None,
        wrist_camera: bool = False,
        wrist_camera_size: tuple[int, int] | None = None,
    ) -> None:
        if obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode={obs_mode!r} is not supported; use one of {list(OBS_MODES)}")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode={render_mode!r} is not supported; use None or 'rgb_array' (headless)")
        preset = make_scenario(scenario)
        self.scenario = preset.name
        self.spawn_area = spawn_area if spawn_area is not None else preset.spawn_area
        self.view_shift = view_shift if view_shift is not None else preset.view_shift
        corruption = image_corruption if image_corruption is not None else preset.image_corruption
        self.sensor = None if corruption is None else CorruptedCamera(corruption)
        self.controller = make_controller(control_mode)
        self.obs_mode, self.control_mode, self.reward_mode = obs_mode, control_mode, reward_mode
        self.render_mode = render_mode
        self.camera_size = cam.validate_wh(camera_size)
        self.render_settings = RenderSettings.from_name(render_settings)
        self.randomized_parts = randomization_parts(domain_randomization)
        if not isinstance(wrist_camera, (bool, np.bool_)):
            raise TypeError(f"wrist_camera must be True or False; got {wrist_camera!r}")
        if wrist_camera_size is not None and not wrist_camera:
            raise ValueError("wrist_camera_size needs wrist_camera=True")
        self.wrist_camera = bool(wrist_camera)
        #: (W, H) of the wrist image, or None without a wrist camera.
        self.wrist_camera_size = (cam.validate_wh(wrist_camera_size, "wrist_camera_size")
                                  if wrist_camera_size is not None else self.camera_size if wrist_camera else None)
        self.domain_randomization = bool(self.randomized_parts)

        names = resolve_names(objects)
        if len(set(names)) != len(names):
            raise ValueError(f"the objects list names an object twice: {names}")
        self.num_objects = parse_count(num_objects if num_objects is not None else preset.num_objects, len(names),
                                       MAX_OBJECTS)
        self.num_slots = max(DEFAULT_SLOTS, self.num_objects[1])
        self.target_name = None if target is None else spec(target).name
        if self.target_name is not None and self.target_name not in names:
            raise ValueError(f"target {self.target_name} is not in the objects list {names}")

        self.world = World(names, self.camera_size, self.render_settings, models_root, collision_settings,
                           spawn_orientation, sleep, wrist_camera_size=self.wrist_camera_size)
        self.task = PickTask(self.world, reward_mode)
        self.spawn_orientation, self.flat_slots = spawn_orientation, bool(flat_slots)
        # the world's parts under the names policies, estimators and tools use
        w = self.world
        self.model, self.data, self.index, self.gripper, self.health = w.model, w.data, w.index, w.gripper, w.health
        self.object_models: list[ObjectModel] = w.object_models
        self.workspace, self.K = w.workspace, w.K
        self.K_wrist = w.K_wrist  # (3, 3), None without a wrist camera

        self.perception: Perception | None = None
        if obs_mode == "pose":
            self.perception = Perception(estimator, estimator_kwargs, estimate_every_step, self, self.num_slots)
        elif estimator is not None or estimator_kwargs or estimate_every_step:
            raise ValueError(f"estimator, estimator_kwargs and estimate_every_step need obs_mode='pose'; "
                             f"got obs_mode={obs_mode!r}")
        self.observation_space = observation_space(obs_mode, self.workspace, self.camera_size, self.flat_slots,
                                                   self.num_slots, self.wrist_camera_size)
        self.action_space = self.controller.action_space

        self.physics_error: str | None = None
        self._last_obs: dict[str, Any] | None = None
        self._closed = False

    # ------------------------------------------------------------------ reset and step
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
        target = None if target_name is None else self.index.object_names.index(target_name)
        self.task.reset(self.np_random, self.num_objects, target, self.randomized_parts, self.spawn_area)
        if self.view_shift is not None:
            self.world.shift_view(self.np_random, self.view_shift)
        if self.sensor is not None:
            self.sensor.reset(self.np_random)
        return self._begin_episode(seed), self._info(estimated=self.perception is not None)

    def _begin_episode(self, seed: int | None) -> dict[str, Any]:
        """After the scene is set: clear the physics error, run the estimator (``obs_mode="pose"``) and
        return the first observation."""
        self.physics_error = None
        if self.perception is not None:
            self.perception.reset(seed)
            self._estimate_poses()
        obs = observe(self)
        self._last_obs = obs
        return obs

    def _validate_action(self, action: Any) -> np.ndarray:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape} for control_mode="
                             f"{self.control_mode!r}; got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action contains NaN or inf: {a.tolist()}; actions must be finite numbers in [-1, 1]")
        return np.clip(a, -1.0, 1.0)

    def _check_steppable(self) -> None:
        self._check_open("step")
        if self._last_obs is None:
            raise RuntimeError("call reset() before step()")
        if self.physics_error is not None:
            raise RuntimeError(f"the episode was truncated by a physics error ({self.physics_error}); call reset()")

    def step(self, action: Any):
        self._check_steppable()
        self.physics_error = self.controller.step(self.world, self.task, self._validate_action(action))
        if self.physics_error is not None:
            return self._last_obs, 0.0, False, True, self._info()
        estimated = self.perception is not None and self.perception.every_step
        if estimated:
            self._estimate_poses()
        obs = observe(self)
        self._last_obs = obs
        terminated = self.task.success or self.controller.ends_episode
        return obs, self.task.reward(), terminated, False, self._info(estimated)

    def _estimate_poses(self) -> None:
        """Run the estimator on the current camera image; fill the slots and the target's pose error."""
        i = self.task.target_index
        self.perception.run(self.render_camera(), self.K.copy(), self.target_obj_id, self.target_pose_cam(),
                            self.object_models[i])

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
        if self.wrist_camera:
            info["K_wrist"] = self.K_wrist.copy()
            info["T_world_wrist"] = self.T_world_wrist
        if self.physics_error is not None:
            info["physics_error"] = self.physics_error
        if self.perception is not None:
            info.update(self.perception.info)
        if estimated:
            info["estimator_latency"] = self.perception.latency
        return info

    # ------------------------------------------------------------------ episode state
    @property
    def active(self) -> np.ndarray:
        """Object indices (into ``object_models``) spawned this episode, sorted by obj_id."""
        return self.world.active

    @property
    def target_index(self) -> int:
        return self.task.target_index

    @property
    def target_obj_id(self) -> int:
        return int(self.object_models[self.task.target_index].obj_id)

    @property
    def rest_height(self) -> float:
        return self.task.rest_height

    @property
    def hold_time(self) -> float:
        return self.task.hold_time

    @property
    def success(self) -> bool:
        return self.task.success

    @property
    def models(self) -> dict[int, ObjectModel]:
        """ObjectModel of each spawned object, keyed by obj_id."""
        return {self.object_models[i].obj_id: self.object_models[i] for i in self.active}

    # ------------------------------------------------------------------ estimates (obs_mode="pose")
    @property
    def estimator(self) -> PoseEstimator | None:
        return None if self.perception is None else self.perception.estimator

    @property
    def estimate_every_step(self) -> bool:
        return self.perception is not None and self.perception.every_step

    @property
    def pose_estimates(self) -> list[Estimate]:
        """The last estimates in the observation's slots (best per obj_id, sorted by obj_id)."""
        return [] if self.perception is None else self.perception.estimates

    @property
    def target_estimate(self) -> Estimate | None:
        return None if self.perception is None else self.perception.target_estimate

    @property
    def estimator_latency(self) -> float:
        """Wall-clock seconds of the last ``estimate`` call (NaN before the first)."""
        return float("nan") if self.perception is None else self.perception.latency

    # ------------------------------------------------------------------ helpers (scripted policies, tests, tools)
    @property
    def control_dt(self) -> float:
        """Simulated seconds per env step in ee_delta mode."""
        return EEDeltaController.control_dt(self.world)

    @property
    def table_height(self) -> float:
        """z of the table surface in the world (= table) frame, metres."""
        return self.world.table_height

    @property
    def T_world_cam(self) -> np.ndarray:
        """(4, 4) OpenCV camera -> world transform."""
        return self.world.T_world_cam

    @property
    def T_cam_world(self) -> np.ndarray:
        """(4, 4) world -> OpenCV camera transform."""
        return self.world.T_cam_world

    @property
    def nominal_T_world_cam(self) -> np.ndarray:
        """(4, 4) OpenCV camera -> world of the camera as built, before randomisation or moves."""
        return self.world.nominal_T_world_cam

    @property
    def T_world_wrist(self) -> np.ndarray:
        """(4, 4) OpenCV wrist camera -> world, metres (RuntimeError without ``wrist_camera=True``)."""
        return self.world.T_world_wrist

    def object_pose_world(self, i: int) -> np.ndarray:
        """(4, 4) model frame -> world of object index ``i`` (index into ``object_models``)."""
        return self.world.object_pose_world(i)

    def object_pose_cam(self, i: int) -> np.ndarray:
        """(4, 4) model frame -> OpenCV camera frame of object index ``i``."""
        return self.world.object_pose_cam(i)

    def target_pose_cam(self) -> np.ndarray:
        """(4, 4) ground-truth pose of the target in the camera frame (what a pose estimator returns)."""
        return self.world.object_pose_cam(self.task.target_index)

    def gripper_state(self) -> GripperState:
        """Measured TCP position (table frame, m), yaw (rad) and jaw opening (m)."""
        return self.world.gripper_state()

    def is_grasped(self) -> bool:
        """Both pads touch the target and no other object touches the gripper."""
        return self.task.is_grasped()

    def failure_cause(self) -> str | None:
        """Why the episode has not (yet) succeeded, from the simulation (:mod:`ycb_grasp.tasks.outcome`:
        ``collision``, ``pose_off``, ``slip`` or ``physics_error``); None once it has succeeded."""
        return self.task.failure_cause(self.physics_error)

    def target_visible_fraction(self, camera: str = "fixed") -> float:
        """Fraction of the target's silhouette ``camera`` (``"fixed"`` or ``"wrist"``) sees now (0..1;
        BOP's ``visib_fract``)."""
        return self.world.visible_fraction(self.task.target_index, camera)

    # ------------------------------------------------------------------ looks from the wrist camera
    def look_wrist(self, hypotheses: dict[int, np.ndarray] | None = None) -> Look:
        """Run the estimator on the wrist camera's image now, under its view (poses in the wrist camera's
        frame), leaving the observation's slots as they are; the target's scores are kept in
        ``perception.looks`` (:meth:`Perception.look <ycb_grasp.perception.Perception.look>`).
        ``hypotheses`` (obj_id -> (4, 4) model -> world, m: earlier estimates) go to the estimator
        (:meth:`~ycb_grasp.estimators.base.PoseEstimator.hypotheses`).

        Raises:
            RuntimeError: without ``obs_mode="pose"`` or without ``wrist_camera=True`` (the message says which).
        """
        if self.perception is None or not self.wrist_camera:
            raise RuntimeError("look_wrist() needs obs_mode='pose' and wrist_camera=True; got "
                               f"obs_mode={self.obs_mode!r}, wrist_camera={self.wrist_camera}")
        i = self.task.target_index
        return self.perception.look("wrist", self.render_wrist(), self.K_wrist.copy(), self.T_world_wrist,
                                    self.target_obj_id, self.object_pose_world(i), self.object_models[i],
                                    self.target_visible_fraction("wrist"), hypotheses)

    def move_hand_to(self, pos: np.ndarray, yaw: float, opening: float = MAX_OPENING) -> str | None:
        """``grasp`` mode: take the hand to a TCP pose ``pos`` (3,) m, ``yaw`` rad (table frame), e.g. to look
        with the wrist camera. As the grasp primitive's transit: placed at rest at the safe height above
        ``pos`` (a flight above every object, skipped), then driven straight down to ``pos``
        (0.5 m/s, simulated), and 0.1 s to come to rest. Returns the physics error, or None.

        Raises:
            RuntimeError: in ``ee_delta`` mode (move the hand with actions there) or before reset.
        """
        from ycb_grasp.control.grasp import drive, wait

        if self.control_mode != "grasp":
            raise RuntimeError("move_hand_to() is for the grasp control mode; in ee_delta mode the actions move the hand")
        self._check_steppable()
        p = np.asarray(pos, dtype=np.float64)
        safe = self.table_height + self.workspace.safe_z
        self.gripper.teleport(self.data, np.array([p[0], p[1], max(safe, p[2])]), float(yaw), float(opening))
        err = drive(self.world, self.task, p, self.gripper.target(self.data)[1], float(opening), 0.5)
        return err or wait(self.world, self.task, 0.1)  # the hand at rest for the picture

    def target_lift(self) -> float:
        """Height of the target's body origin above its resting height after settling, metres."""
        return self.task.target_lift()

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
        """(H, W, 3) uint8 camera image, row 0 at the top (OpenCV convention), with the
        ``image_corruption`` of the episode applied (fresh sensor noise per call)."""
        rgb = self.world.render_camera()
        return rgb if self.sensor is None else self.sensor(rgb)

    def render_depth(self, camera: str = "fixed") -> np.ndarray:
        """(H, W) float32 depth along ``camera``'s (``"fixed"`` or ``"wrist"``) optical axis (OpenCV z), metres."""
        return self.world.render_depth(camera)

    def render_wrist(self) -> np.ndarray:
        """(H, W, 3) uint8 wrist camera image (``wrist_camera_size``), row 0 at the top; RuntimeError
        without ``wrist_camera=True``."""
        return self.world.render_wrist()

    def segmentation(self, only: Iterable[int] | None = None, camera: str = "fixed") -> np.ndarray:
        """(H, W) int32 obj_id seen at each pixel of ``camera``'s (``"fixed"`` or ``"wrist"``) image (0 = none);
        ``only``: render just these spawned obj_ids, un-occluded
        (:meth:`World.segmentation <ycb_grasp.sim.world.World.segmentation>`)."""
        return self.world.segmentation(only, camera)

    def set_camera_pose(self, T_world_cam: np.ndarray) -> None:
        """Move the camera to ``T_world_cam`` ((4, 4) OpenCV camera -> world, m) until the next reset."""
        self.world.set_camera_pose(T_world_cam)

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
        if self.perception is not None:
            self.perception.close()
        self.world.close()
        self._closed = True
        super().close()

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_closed"] = False  # a copy gets a renderer of its own (World.__getstate__)
        return state
