"""Scripted grasping of a target object from its estimated pose (no simulator ground truth inside).

:class:`ScriptedGraspPolicy` receives, once per episode, the target's pose in the camera frame
(``R`` (3, 3), ``t`` (3,) metres: what a 6D pose estimator returns), its
:class:`~ycb_grasp.sim.objects.ObjectModel` and optionally the other objects' poses. It plans an
antipodal grasp with :class:`~ycb_grasp.policies.planner.GraspPlanner` and then drives the
``ee_delta`` controls with a small state machine:

``approach`` (rise to the travel height, move above the grasp, turn the hand, open the jaw to
the planned opening) -> ``descend`` (straight down to the grasp height) -> ``close``
(squeeze until the jaw stops) -> ``lift`` -> ``hold`` (keep the object up until the episode ends).

During the episode it reads only the proprioception of the observation (TCP pose and jaw
opening). It re-plans only when told to: :meth:`ScriptedGraspPolicy.look_at` first takes the open
hand to a look pose (``to_look``: rise, travel at the travel height, straight down to the pose) and,
on arrival (``look``), calls back, e.g. to take a wrist-camera look and :meth:`ScriptedGraspPolicy.replan`
from the fused estimate (:mod:`ycb_grasp.policies.second_look`). The servo targets the env moves with each ``ee_delta`` action are
tracked inside the policy with the env's own rule (delta scaling, workspace clip, and the
2-step anti-windup limit around the measured pose), so commands converge without overshoot.

Frames and units: world = table frame (z up, metres); camera = OpenCV frame, metres;
``T_world_cam`` (4, 4) maps camera to world. Yaw in radians about world z.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from ycb_grasp.policies.planner import GraspCandidate, GraspPlanner, GripperGeometry, PlannerConfig, check_pose
from ycb_grasp.control.grasp import GraspCommand
from ycb_grasp.sim.objects import ObjectModel
from ycb_grasp.sim.robot import MAX_OPENING, wrap_half_turn
from ycb_grasp.sim.scene import Workspace
from ycb_grasp.control.ee_delta import MAX_DELTA_POS, MAX_DELTA_YAW, action_towards, next_targets


@dataclass(frozen=True)
class ControlSpec:
    """What the policy must know about the robot and camera (no object state).

    Attributes:
        workspace: TCP limits, travel height and table height (table frame, metres).
        T_world_cam: (4, 4) camera -> world transform of the episode, or None to pass it to
            :meth:`ScriptedGraspPolicy.reset` each episode.
        max_delta_pos: metres per step of a full ee_delta position action.
        max_delta_yaw: radians per step of a full ee_delta yaw action.
        max_opening: jaw stroke, metres (gripper action -1 = fully open).
        gripper: the hand's dimensions for the planner.
    """

    workspace: Workspace = field(default_factory=Workspace)
    T_world_cam: np.ndarray | None = None
    max_delta_pos: float = MAX_DELTA_POS
    max_delta_yaw: float = MAX_DELTA_YAW
    max_opening: float = MAX_OPENING
    gripper: GripperGeometry = field(default_factory=GripperGeometry)

    @classmethod
    def from_env(cls, env: gym.Env) -> "ControlSpec":
        """Spec of a YCBGrasp env: its workspace, current ``T_world_cam`` and the hand read from its model."""
        u = env.unwrapped
        g = gripper_geometry(u.model, min_tcp_z=u.workspace.tcp_z[0] - u.table_height)
        return cls(workspace=u.workspace, T_world_cam=np.array(u.T_world_cam), gripper=g)


def gripper_geometry(model: mujoco.MjModel, min_tcp_z: float) -> GripperGeometry:
    """The hand's dimensions read from a compiled YCBGrasp model (geoms ``pad_left``, ``finger_left``, ``palm``).

    Args:
        model: the env's MuJoCo model.
        min_tcp_z: lowest TCP height above the table the workspace allows, metres.
    """
    def geom(name: str) -> tuple[np.ndarray, np.ndarray]:
        gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
        if gid < 0:
            raise ValueError(f"the model has no geom {name!r}; is it a YCBGrasp model (assets/gripper.xml)?")
        return model.geom_pos[gid], model.geom_size[gid]

    (pad_pos, pad_size), (fin_pos, fin_size), (palm_pos, palm_size) = geom("pad_left"), geom("finger_left"), geom("palm")
    pad_inner = pad_pos[1] - pad_size[1]  # the pad's inner face, at the finger joint's origin
    return GripperGeometry(
        max_opening=MAX_OPENING, pad_half_width=float(pad_size[0]), pad_half_height=float(pad_size[2]),
        pad_thickness=float(2 * pad_size[1]), finger_half_width=float(max(pad_size[0], fin_size[0])),
        finger_thickness=float(fin_pos[1] + fin_size[1] - pad_inner),
        finger_top=float(palm_pos[2] - palm_size[2]), palm_half_width=float(palm_size[0]),
        palm_half_length=float(palm_size[1]), min_tcp_z=float(min_tcp_z))


@dataclass(frozen=True)
class PolicyConfig:
    """Timing and tolerances of the state machine (metres, radians, env steps).

    Attributes:
        position_tolerance: the measured TCP must be this close to a waypoint to move on.
        yaw_tolerance: same for the yaw.
        lift_height: how far the TCP rises after closing.
        lift_speed: fraction of the full ee_delta speed used while lifting.
        close_steps_min, close_steps_max: steps spent closing (at least / at most).
        close_still: the jaw counts as stopped when its opening changes less than this per step.
        phase_timeout: a motion phase moves on after this many steps even if not converged.
        stall_steps, stall_distance: the descent also ends when the TCP moved less than
            ``stall_distance`` over the last ``stall_steps`` steps (a finger rests on something).
        retries: when the descent stalls more than ``retry_height`` above the grasp (a finger landed
            on something the plan did not expect: a neighbour missed or misplaced by the estimator),
            rise and try the next planned candidate that differs from those tried by at least
            ``retry_yaw`` in yaw or ``retry_distance`` in position, at most this many times (default 2;
            on ground truth it changed nothing, see docs/grasping.md); 0 closes where the hand stalled.
            Only proprioception is read: the stall is the TCP not moving down.
    """

    position_tolerance: float = 0.004
    yaw_tolerance: float = 0.03
    lift_height: float = 0.16
    lift_speed: float = 0.5
    close_steps_min: int = 3
    close_steps_max: int = 12
    close_still: float = 0.0005
    phase_timeout: int = 60
    stall_steps: int = 5
    stall_distance: float = 0.001
    retries: int = 2
    retry_height: float = 0.01
    retry_yaw: float = np.deg2rad(25.0)
    retry_distance: float = 0.02

    def __post_init__(self) -> None:
        if not (isinstance(self.retries, int) and self.retries >= 0):
            raise ValueError(f"retries must be an int >= 0; got {self.retries!r}")


@dataclass
class GraspPlan:
    """The grasp an episode executes, world frame (see :class:`GraspCandidate`)."""

    grasp: GraspCandidate
    travel_z: float  # TCP height for the horizontal approach, metres


class ScriptedGraspPolicy:
    """Pick the target from its pose: plan once at :meth:`reset`, then :meth:`act` every step.

    Args:
        env_or_spec: a YCBGrasp env (its spec and, each episode, its current ``T_world_cam``
            are read: camera calibration, never object state) or a :class:`ControlSpec`.
        planner_config: the grasp planner's settings.
        config: the state machine's settings.

    Example::

        policy = ScriptedGraspPolicy(env)
        obs, info = env.reset(seed=0)
        T = env.unwrapped.target_pose_cam()            # or a pose estimator's output
        policy.reset(T[:3, :3], T[:3, 3], env.unwrapped.models[obs["target_obj_id"]])
        done = False
        while not done:
            obs, reward, terminated, truncated, info = env.step(policy.act(obs))
            done = terminated or truncated
    """

    def __init__(self, env_or_spec: gym.Env | ControlSpec, planner_config: PlannerConfig | None = None,
                 config: PolicyConfig | None = None) -> None:
        if isinstance(env_or_spec, ControlSpec):
            self._env, self.spec = None, env_or_spec
        elif isinstance(env_or_spec, gym.Env):
            self._env, self.spec = env_or_spec.unwrapped, ControlSpec.from_env(env_or_spec)
        else:
            raise TypeError(f"env_or_spec must be a YCBGrasp env or a ControlSpec; got {type(env_or_spec).__name__}")
        self.config = config or PolicyConfig()
        ws = self.spec.workspace
        self.planner = GraspPlanner(self.spec.gripper, planner_config, table_height=ws.table_height)
        self._lo = np.array([ws.tcp_x[0], ws.tcp_y[0], ws.tcp_z[0]])
        self._hi = np.array([ws.tcp_x[1], ws.tcp_y[1], ws.tcp_z[1]])
        self.plan: GraspPlan | None = None
        self.phase = "idle"
        self._target_pos = np.zeros(3)
        self._target_yaw = 0.0
        self._steps_in_phase = 0
        self._last_opening = np.inf
        self._descent_z: list[float] = []
        self._tracking = False
        self._look: tuple[np.ndarray, float, Callable[[], None]] | None = None  # pose, yaw, callback
        self._candidates: list[GraspCandidate] = []  # the plan's candidates, best first
        self.tried: list[GraspCandidate] = []  # grasps whose descent stalled high, this plan

    # ------------------------------------------------------------------ planning
    def _T_world_cam(self, T_world_cam: np.ndarray | None) -> np.ndarray:
        if T_world_cam is not None:
            T = np.asarray(T_world_cam, dtype=np.float64)
        elif self._env is not None:
            T = np.asarray(self._env.T_world_cam, dtype=np.float64)
        elif self.spec.T_world_cam is not None:
            T = np.asarray(self.spec.T_world_cam, dtype=np.float64)
        else:
            raise ValueError("no camera pose: pass T_world_cam to reset() or set ControlSpec.T_world_cam")
        if T.shape != (4, 4):
            raise ValueError(f"T_world_cam must be (4, 4); got {T.shape}")
        check_pose(T[:3, :3], T[:3, 3], "T_world_cam")
        return T

    @staticmethod
    def _to_world(T_world_cam: np.ndarray, R_cam: np.ndarray, t_cam: np.ndarray, what: str) -> np.ndarray:
        R, t = check_pose(R_cam, t_cam, what)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, t
        return T_world_cam @ T

    def reset(self, target_R_cam: np.ndarray, target_t_cam: np.ndarray, model: ObjectModel,
              others: list[tuple[np.ndarray, np.ndarray, ObjectModel]] | None = None,
              T_world_cam: np.ndarray | None = None, opening: float | None = None) -> GraspPlan:
        """Plan the episode's grasp from the target pose (camera frame) and start the state machine.

        Args:
            target_R_cam: (3, 3) rotation model -> camera of the target.
            target_t_cam: (3,) position of the target's model origin in the camera frame, metres.
            model: the target's model.
            others: (R_cam (3, 3), t_cam (3,), model) of other objects, for clutter-aware grasp choice.
            T_world_cam: (4, 4) camera -> world; default: the env's current one (or the spec's).
            opening: plan for a fixed jaw opening (metres), e.g. :data:`MAX_OPENING` for the
                ``grasp`` control mode, whose primitive descends fully open.

        Raises:
            ValueError: on NaN/inf or malformed poses (the message names which one).
            NoGraspError: if no parallel-jaw grasp fits the object in that pose.
        """
        T_wc = self._T_world_cam(T_world_cam)
        T_target = self._to_world(T_wc, target_R_cam, target_t_cam, "target pose")
        other_world = [(self._to_world(T_wc, R, t, f"pose of other object {k} ({m.name})"), m)
                       for k, (R, t, m) in enumerate(others or [])]
        self._tracking = False
        return self.replan(T_target, model, other_world, opening)

    def replan(self, T_world_target: np.ndarray, model: ObjectModel,
               others: list[tuple[np.ndarray, ObjectModel]] | None = None, opening: float | None = None) -> GraspPlan:
        """Plan again from world-frame poses and approach the new grasp, from wherever the hand is now.

        Args:
            T_world_target: (4, 4) model -> world of the target (e.g. a fused estimate), metres.
            model: the target's model.
            others: ((4, 4) model -> world, model) of the other objects.
            opening: as for :meth:`reset`.

        Raises:
            NoGraspError: no grasp fits that pose; the plan and phase are then left as they were.
        """
        T = np.asarray(T_world_target, dtype=np.float64)
        check_pose(T[:3, :3], T[:3, 3], "target pose")
        self._candidates = self.planner.plan(T, model, list(others or []), opening)
        self.tried = []
        self.plan = GraspPlan(self._candidates[0], travel_z=self._travel_z())
        self._next("approach")
        self._last_opening = np.inf
        self._descent_z = []
        self._look = None
        return self.plan

    def _travel_z(self) -> float:
        """TCP height of the hand's travel between poses: the workspace's safe height, in its TCP range (m)."""
        ws = self.spec.workspace
        return float(np.clip(ws.table_height + ws.safe_z, *ws.tcp_z))

    def look_first(self, pos: np.ndarray, yaw: float, on_arrival: Callable[[], None]) -> None:
        """Look before any plan (the target unseen, or no grasp fits its estimate): as :meth:`look_at`,
        from the pose at reset, with no plan to fall back on. ``on_arrival`` must :meth:`replan`,
        :meth:`look_at` again or raise (e.g. :class:`~ycb_grasp.policies.api.PolicyFailure`)."""
        self.plan, self._candidates, self.tried, self._descent_z = None, [], [], []
        self._tracking = False
        self._look = (np.clip(np.asarray(pos, dtype=np.float64), self._lo, self._hi), float(yaw), on_arrival)
        self._next("to_look")

    def look_at(self, pos: np.ndarray, yaw: float, on_arrival: Callable[[], None]) -> None:
        """Take the fully open hand to the TCP pose ``pos`` (3,) m, ``yaw`` rad (``to_look``) and, once there
        (``look``), call ``on_arrival()`` inside that step's :meth:`act`. The callback calls :meth:`replan`
        or :meth:`look_at` again; if it calls neither, the current plan goes on (``approach``).

        Raises:
            RuntimeError: before a plan exists or a :meth:`look_first` began.
        """
        if self.plan is None and self._look is None:
            raise RuntimeError("call reset(...) or look_first(...) before look_at()")
        p = np.clip(np.asarray(pos, dtype=np.float64), self._lo, self._hi)
        self._look = (p, float(yaw), on_arrival)
        self._next("to_look")

    # ------------------------------------------------------------------ acting
    def _sync(self, proprio: np.ndarray) -> None:
        """On the first step, take the servo targets to be the measured pose (true right after reset)."""
        if not self._tracking:
            self._target_pos = np.array(proprio[:3], dtype=np.float64)
            self._target_yaw = float(proprio[3])
            self._tracking = True

    def _drive(self, proprio: np.ndarray, pos: np.ndarray, yaw: float, opening: float, speed: float = 1.0) -> np.ndarray:
        """ee_delta action towards a TCP pose; mirrors the env's servo-target update to stay exact."""
        sp = self.spec
        action = action_towards(self._target_pos, self._target_yaw, pos, yaw, opening, sp.max_opening, speed,
                                sp.max_delta_pos, sp.max_delta_yaw)
        new, yaw_new = next_targets(self._target_pos, self._target_yaw, proprio[:3], float(proprio[3]),
                                    action, sp.max_delta_pos, sp.max_delta_yaw)
        self._target_pos = np.clip(new, self._lo, self._hi)  # as the gripper clips its targets
        self._target_yaw = float(np.clip(yaw_new, *sp.workspace.yaw))
        return action

    def _arrived(self, proprio: np.ndarray, pos: np.ndarray, yaw: float) -> bool:
        c = self.config
        return bool(np.linalg.norm(proprio[:3] - pos) < c.position_tolerance and abs(proprio[3] - yaw) < c.yaw_tolerance)

    def _next(self, phase: str) -> None:
        self.phase, self._steps_in_phase = phase, 0

    def act(self, obs: dict[str, Any]) -> np.ndarray:
        """The ee_delta action (5,) float32 for this step; uses only ``obs["proprio"]``.

        Raises:
            RuntimeError: if :meth:`reset` has not planned a grasp yet.
        """
        looking = self.phase in ("to_look", "look") and self._look is not None
        if self.plan is None and not looking:
            raise RuntimeError("call reset(target_R_cam, target_t_cam, model) or look_first(...) before act()")
        proprio = np.asarray(obs["proprio"], dtype=np.float64)
        self._sync(proprio)
        c = self.config
        self._steps_in_phase += 1
        timeout = self._steps_in_phase > c.phase_timeout
        if looking:
            action = self._look_step(proprio)
            if action is not None:
                return action
            timeout = False  # the callback re-planned or left the plan as it was: approach it
        g = self.plan.grasp
        above = np.array([g.position[0], g.position[1], self.plan.travel_z])
        lifted = np.array([g.position[0], g.position[1],
                           min(g.position[2] + c.lift_height, self.spec.workspace.tcp_z[1])])
        if self.phase == "approach":
            # rise first, then travel: the hand never sweeps low over the table
            high = proprio[2] >= self.plan.travel_z - 0.02
            goal = above if high else np.array([proprio[0], proprio[1], self.plan.travel_z])
            if (self._arrived(proprio, above, g.yaw) and abs(proprio[4] - g.opening) < 0.005) or timeout:
                self._next("descend")
            else:
                return self._drive(proprio, goal, g.yaw if high else proprio[3], g.opening)
        if self.phase == "descend":
            self._descent_z.append(float(proprio[2]))
            recent = self._descent_z[-c.stall_steps - 1:]
            stalled = len(recent) > c.stall_steps and recent[0] - recent[-1] < c.stall_distance
            if stalled and proprio[2] > g.position[2] + c.retry_height and self._retry():
                return self._drive(proprio, np.array([proprio[0], proprio[1], self.plan.travel_z]), proprio[3],
                                   self.plan.grasp.opening)
            if self._arrived(proprio, g.position, g.yaw) or stalled or timeout:
                self._next("close")
            else:
                return self._drive(proprio, g.position, g.yaw, g.opening)
        if self.phase == "close":
            still = abs(proprio[4] - self._last_opening) < c.close_still
            self._last_opening = float(proprio[4])
            if (still and self._steps_in_phase > c.close_steps_min) or self._steps_in_phase > c.close_steps_max:
                self._next("lift")
            else:
                return self._drive(proprio, g.position, g.yaw, 0.0)
        if self.phase == "lift":
            if self._arrived(proprio, lifted, g.yaw) or timeout:
                self._next("hold")
            else:
                return self._drive(proprio, lifted, g.yaw, 0.0, speed=c.lift_speed)
        return self._drive(proprio, lifted, g.yaw, 0.0)

    def _look_step(self, proprio: np.ndarray) -> np.ndarray | None:
        """The ``to_look`` / ``look`` phases: the action towards the look pose, or None once the arrival
        callback left them (the caller goes on with ``approach``)."""
        c, opening = self.config, self.spec.max_opening
        for _ in range(c.phase_timeout):  # each pass either acts or changes the look
            pos, yaw, on_arrival = self._look
            if self.phase == "to_look":
                arrived = self._arrived(proprio, pos, yaw) and abs(proprio[4] - opening) < 0.005
                if not (arrived or self._steps_in_phase > 2 * c.phase_timeout):  # rise, travel and descend
                    travel = max(self._travel_z(), pos[2])
                    high = proprio[2] >= travel - 0.02
                    over = np.linalg.norm(proprio[:2] - pos[:2]) < c.position_tolerance
                    goal = pos if over else (np.array([pos[0], pos[1], travel]) if high
                                             else np.array([proprio[0], proprio[1], travel]))
                    return self._drive(proprio, goal, yaw if high else proprio[3], opening)
                self._next("look")
            look = self._look
            on_arrival()
            if self.plan is None and self._look is look:
                raise RuntimeError("a look before any plan (look_first) must end with replan(), look_at() or an "
                                   "exception: there is no plan to go on with")
            if self._look is look and self.phase == "look":  # neither re-planned nor moved: the plan goes on
                self._look = None
                self._next("approach")
            if self.phase != "to_look":
                return None
        raise RuntimeError("the look callback kept asking for looks without moving; it must end with replan() "
                           "or leave the plan as it is")

    def _retry(self) -> bool:
        """After a descent stalled high: take the next candidate unlike every one tried (``approach`` it,
        rising first), or return False when the retries are spent or none is left."""
        c = self.config
        self.tried.append(self.plan.grasp)
        if len(self.tried) > c.retries:
            return False

        def unlike(a: GraspCandidate, b: GraspCandidate) -> bool:
            return (abs(wrap_half_turn(a.yaw - b.yaw)) >= c.retry_yaw
                    or np.linalg.norm(a.position[:2] - b.position[:2]) >= c.retry_distance)

        nxt = next((g for g in self._candidates if all(unlike(g, t) for t in self.tried)), None)
        if nxt is None:
            return False
        self.plan = GraspPlan(nxt, self.plan.travel_z)
        self._next("approach")
        self._descent_z = []
        return True

    # ------------------------------------------------------------------ grasp control mode
    def grasp_mode_action(self) -> np.ndarray:
        """The planned grasp as a normalised ``grasp``-mode action (4,): (x, y, yaw, TCP height).

        Plan with ``reset(..., opening=MAX_OPENING)`` for this mode: its primitive descends with
        the jaw fully open.

        Raises:
            RuntimeError: before :meth:`reset`.
            ValueError: if the grasp lies outside what the grasp mode can express.
        """
        if self.plan is None:
            raise RuntimeError("call reset(...) before grasp_mode_action()")
        return grasp_mode_action(self.plan.grasp)


def grasp_mode_action(grasp: GraspCandidate) -> np.ndarray:
    """Normalised ``grasp``-mode action (4,) float32 of a grasp (the inverse of the env's mapping).

    Raises:
        ValueError: if x, y or the TCP height are outside the grasp mode's range
            (x, y within +-0.22 m, height 0.022..0.25 m above the table).
    """
    return GraspCommand(float(grasp.position[0]), float(grasp.position[1]), grasp.yaw, grasp.tcp_height).to_action(strict=True)
