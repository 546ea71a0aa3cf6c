"""The episodes of a closed-loop evaluation and the runner that plays them.

Every episode resets a seeded scene with ``obs_mode="pose"``; the estimator runs once on the first
camera image, and the target's estimate (the best-scoring one of its obj_id) is all the policy
gets of the target (the scripted one, :class:`~ycb_grasp.policies.scripted.ScriptedGraspPolicy`,
gets the other estimates as obstacles). A missed target fails the episode, unless the policy's
``rescues_missed`` is true (the scripted policy's wrist-camera rescue). Episode ``i`` uses
seed ``seed + i`` and target ``objects[i % len(objects)]``, so runs of different estimators with
the same :class:`EpisodeConfig` see the same scenes and success rates compare pairwise.

A record (:meth:`EpisodeRunner.run`) holds ``object``, ``obj_id``, ``seed``, ``episode``,
``estimator``, ``scenario``, ``num_objects`` (spawned), ``target_visib_fract`` (the target's visible
fraction in the estimator's image, from the segmentation), ``detected``, ``add`` / ``add_s`` (m, null
when missed), ``err_t_table`` ([dx, dy, dz] m: estimate minus truth of the target's model origin,
table frame) and ``err_r_obj`` ([rx, ry, rz] rad: rotation vector of R_truth^T R_estimate, object
frame; both null when missed), ``latency_s``, ``success``, ``steps``, ``lift`` (m), ``failure`` (one
of :data:`ycb_grasp.tasks.outcome.FAILURES` or null) and ``detail`` (why the planner found no grasp; for a
``collision``, which object the gripper touched first and that object's ADD at the estimate, or that it was
missed). A policy with a second look
(``scripted`` with ``second_look=True``) adds the fields of :mod:`ycb_grasp.tools.look_records`.
"""

from __future__ import annotations

import json
import math
import os
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any
from collections.abc import Callable

import gymnasium as gym

from ycb_grasp import ENV_ID
from ycb_grasp.choices import CAMERA_WH, CONTROL_MODES, RENDER_PRESETS
from ycb_grasp.tasks.scenarios import make_scenario
from ycb_grasp.estimators.registry import REGISTRY as ESTIMATOR_REGISTRY
from ycb_grasp.estimators.registry import run_label
from ycb_grasp.policies.api import REGISTRY as POLICY_REGISTRY
from ycb_grasp.policies.api import PolicyFailure, make_policy, policy_env_kwargs
from ycb_grasp.sim.objects import resolve_names
from ycb_grasp.tools.records import plan_name


@dataclass(frozen=True)
class Episode:
    """One evaluation episode: its index in the plan, env seed and target object name."""

    index: int
    seed: int
    target: str

    @property
    def key(self) -> tuple:
        """The key of its record (:func:`ycb_grasp.tools.records.record_key`)."""
        return (self.target, self.seed)


@dataclass(frozen=True)
class EpisodeConfig:
    """Everything that fixes the episodes (identical configs give identical scenes and targets).

    Attributes:
        objects: object names the scenes draw from; episode ``i`` targets ``objects[i % n]``.
        num_objects: objects per scene, inclusive (lo, hi) in 1..10 (None: the scenario's default).
        seed: seed of episode 0.
        control_mode: ``"ee_delta"`` (closed-loop state machine) or ``"grasp"`` (one grasp primitive).
        camera_size: (W, H) of the image the estimator sees.
        render_settings: render preset of that image (one of :data:`ycb_grasp.choices.RENDER_PRESETS`).
        scenario: a registered scenario (:mod:`ycb_grasp.tasks.scenarios`).
        target_visibility_below: run only the episodes whose target is less than this visible in the fixed
            camera's image at reset (0..1; :mod:`ycb_grasp.tools.screening`); None: every episode.
    """

    objects: tuple[str, ...] = ()
    num_objects: tuple[int, int] | None = None
    seed: int = 0
    control_mode: str = "ee_delta"
    camera_size: tuple[int, int] = CAMERA_WH
    render_settings: str = "fast"
    scenario: str = "pick"
    target_visibility_below: float | None = None

    def __post_init__(self) -> None:
        make_scenario(self.scenario)  # unknown names raise, listing the installed ones
        object.__setattr__(self, "objects", tuple(resolve_names(list(self.objects) or None)))
        if self.num_objects is not None:
            object.__setattr__(self, "num_objects", tuple(int(v) for v in self.num_objects))
        object.__setattr__(self, "camera_size", tuple(int(v) for v in self.camera_size))
        if self.control_mode not in CONTROL_MODES:
            raise ValueError(f"control_mode={self.control_mode!r} is not supported; use one of {list(CONTROL_MODES)}")
        if self.render_settings not in RENDER_PRESETS:
            raise ValueError(f"render_settings={self.render_settings!r} is not a preset; use one of {list(RENDER_PRESETS)}")
        v = self.target_visibility_below
        if v is not None and not (isinstance(v, (int, float)) and 0.0 < v <= 1.0):
            raise ValueError(f"target_visibility_below={v!r} is not a visible fraction in (0, 1]; e.g. 0.9 keeps the "
                             "episodes whose target is partly hidden, 0.5 those with more than half of it hidden")

    def episode(self, index: int) -> Episode:
        return Episode(index, self.seed + index, self.objects[index % len(self.objects)])

    def make_env(self, obs_mode: str, **extra: Any) -> gym.Env:
        """``YCBGrasp-v0`` with this configuration's scenes, control, camera and render settings;
        ``extra`` adds env keyword arguments (the estimator, the policy's own)."""
        return gym.make(ENV_ID, objects=list(self.objects), num_objects=self.num_objects, obs_mode=obs_mode,
                        control_mode=self.control_mode, camera_size=self.camera_size,
                        render_settings=self.render_settings, scenario=self.scenario, **extra)

    def to_dict(self) -> dict[str, Any]:
        """As ``run.json`` holds it (tuples as lists); ``scenario`` only when it is not ``pick``, so
        runs of the default task keep the configuration of runs recorded before scenarios."""
        d = json.loads(json.dumps(asdict(self)))
        if d["scenario"] == "pick":
            del d["scenario"]
        if d["target_visibility_below"] is None:
            del d["target_visibility_below"]
        return d

    @property
    def plan_name(self) -> str:
        """The scenario's name, with ``-visib<V>`` for a plan screened by the target's visibility."""
        return plan_name(self.scenario, self.target_visibility_below)

    def run_folder(self, out: str | os.PathLike, label: str) -> Path:
        """``<out>/<label>`` for ``pick``, ``<out>/<plan_name>/<label>`` for other scenarios and screened plans."""
        name = self.plan_name
        return Path(out) / label if name == "pick" else Path(out) / name / label


@dataclass(frozen=True)
class EstimatorSpec:
    """An estimator by registry name and keyword arguments (picklable, for the worker processes)."""

    name: str
    kwargs: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        ESTIMATOR_REGISTRY.check_kwargs(self.name, self.kwargs)  # unknown names and arguments raise
        object.__setattr__(self, "kwargs", ESTIMATOR_REGISTRY.run_kwargs(self.name, self.kwargs))

    @property
    def label(self) -> str:
        """Run name: the estimator's ``run_label(kwargs)`` (e.g. noisy's noise levels), else its name."""
        return run_label(self.name, self.kwargs)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "kwargs": json.loads(json.dumps(self.kwargs))}


@dataclass(frozen=True)
class PolicySpec:
    """A policy by registry name (:mod:`ycb_grasp.policies.api`) and keyword arguments (picklable)."""

    name: str = "scripted"
    kwargs: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        POLICY_REGISTRY.check_kwargs(self.name, self.kwargs)  # unknown names and arguments raise

    @property
    def is_default(self) -> bool:
        return self.name == "scripted" and self.label == "scripted"  # no argument that changes what it does

    @property
    def label(self) -> str:
        return POLICY_REGISTRY.run_label(self.name, self.kwargs)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "kwargs": json.loads(json.dumps(self.kwargs))}


def run_name(spec: EstimatorSpec, policy: PolicySpec) -> str:
    """``<estimator label>``, or ``<estimator label>+<policy label>`` for a policy other than the scripted one."""
    return spec.label if policy.is_default else f"{spec.label}+{policy.label}"


def finite_or_none(value: float) -> float | None:
    """JSON has no inf: a missed estimate's error is stored as null."""
    return float(value) if math.isfinite(value) else None


class EpisodeRunner:
    """An env (``obs_mode="pose"``), its estimator and a policy (default: scripted); runs episodes one by one."""

    def __init__(self, config: EpisodeConfig, spec: EstimatorSpec, policy: PolicySpec = PolicySpec(),
                 videos: int = 0, run_dir: str | os.PathLike | None = None) -> None:
        """``videos``: replay the first ``videos`` episodes to ``<run_dir>/videos/`` (:mod:`ycb_grasp.tools.replay`)."""
        if videos < 0 or (videos and run_dir is None):
            raise ValueError(f"videos must be >= 0 and needs run_dir; got videos={videos}, run_dir={run_dir}")
        self.config, self.spec, self.policy_spec = config, spec, policy
        self.videos, self.run_dir = int(videos), run_dir
        self.env = config.make_env("pose", estimator=spec.name, estimator_kwargs=spec.kwargs,
                                   **policy_env_kwargs(policy.name, policy.kwargs))
        self.policy = make_policy(policy.name, **policy.kwargs)
        self.second_look = bool(getattr(self.policy, "second_look", False))
        self.rescues_missed = bool(getattr(self.policy, "rescues_missed", False))  # reset() takes missed targets

    def run(self, episode: Episode) -> dict[str, Any]:
        """Play one episode (recording its replay when it is one of the first ``videos``); returns its
        record (see the module docstring)."""
        if episode.index >= self.videos:
            return self._play(episode, None)
        from ycb_grasp.tools.replay import ReplayRecorder, video_path

        recorder = ReplayRecorder(video_path(self.run_dir, episode.index))
        try:
            rec = self._play(episode, recorder)
        except BaseException:
            recorder.abort()
            raise
        recorder.finish(rec)
        return rec

    def run_into(self, path: str | os.PathLike, episodes: list[Episode], desc: str = "episodes",
                 label: str | None = None) -> list[dict[str, Any]]:
        """Play ``episodes`` into the JSON-lines file ``path``, resuming: episodes recorded there already are
        skipped, each new record is appended and flushed as it ends (with ``label`` as its ``estimator``, e.g. a
        probe's variant). Returns every record of the file. For probes; ``ycb-grasp evaluate`` keeps run folders."""
        from tqdm import tqdm

        from ycb_grasp.tools.records import load_records, record_key

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        done = {record_key(r) for r in load_records(path, repair=True)}
        with path.open("a") as f:
            for episode in tqdm([e for e in episodes if e.key not in done], desc=desc):
                rec = self.run(episode)
                if label is not None:
                    rec["estimator"] = label
                f.write(json.dumps(rec) + "\n")
                f.flush()
        return load_records(path)

    def _play(self, episode: Episode, recorder: Any) -> dict[str, Any]:
        rec = self._play_episode(episode, recorder)
        if self.second_look:
            from ycb_grasp.tools.look_records import look_fields

            looked = rec["detected"] or self.rescues_missed  # reset() ran and set the report
            rec.update(look_fields(self.env, self.policy.look_report if looked else None))
        return rec

    def _play_episode(self, episode: Episode, recorder: Any) -> dict[str, Any]:
        obs, info = self.env.reset(seed=episode.seed, options={"target": episode.target})
        u = self.env.unwrapped
        rec: dict[str, Any] = {
            "object": episode.target, "obj_id": u.target_obj_id, "seed": episode.seed, "episode": episode.index,
            "estimator": run_name(self.spec, self.policy_spec), "scenario": u.scenario, "num_objects": len(u.active),
            "target_visib_fract": round(u.target_visible_fraction(), 4), "detected": info["target_detected"],
            "add": finite_or_none(info["target_add"]), "add_s": finite_or_none(info["target_add_s"]),
            **pose_error_components(u), "latency_s": info["estimator_latency"], "success": False, "steps": 0,
            "lift": 0.0, "failure": None, "detail": None,
        }
        poses_at_estimate = {i: u.object_pose_cam(i) for i in u.active}  # a collision's detail scores against them
        if recorder is not None:
            recorder.start(self.env)
        if u.target_estimate is None and not self.rescues_missed:
            rec["failure"] = "missed"
            return rec
        done, steps = False, 0
        try:
            self.policy.reset(self.env, obs)
            while not done:
                obs, _, terminated, truncated, info = self.env.step(self.policy.act(obs))
                steps += 1
                done = terminated or truncated
        except PolicyFailure as err:  # from reset, or from a step's act (a rescue look that found nothing)
            rec.update(failure=err.kind, detail=err.detail, steps=steps)
            return rec
        rec.update(success=bool(info["success"]), steps=steps, lift=float(info["lift"]), failure=u.failure_cause())
        if "physics_error" in info:
            rec["detail"] = info["physics_error"]
        elif rec["failure"] == "collision":
            i = u.task.contacts.collided_with
            touched = u.object_models[i]
            rec["detail"] = collision_detail(touched, u.perception.errors({touched.obj_id: (poses_at_estimate[i], touched)}))
        return rec

    def close(self) -> None:
        self.env.close()



def collision_detail(touched: Any, others_add: dict[int, float | None]) -> str:
    """A ``collision`` record's ``detail``: the object the gripper touched first (an ObjectModel) and how the
    estimator had it at the start (``others_add``: obj_id -> ADD in m, None = not estimated)."""
    add = others_add.get(touched.obj_id)
    how = "the estimator missed it" if add is None else f"its estimate was {add * 1000:.0f} mm off (ADD)"
    return f"touched {touched.name} first; {how}"


def pose_error_components(env: Any) -> dict[str, list[float] | None]:
    """``err_t_table`` and ``err_r_obj`` of the target's estimate (module docstring;
    :func:`ycb_grasp.tools.pose_errors.pose_errors`), from the unwrapped env right after the
    estimate; None for both when the target was missed."""
    from ycb_grasp.tools.pose_errors import pose_errors

    e = env.target_estimate
    if e is None:
        return {"err_t_table": None, "err_r_obj": None}
    T = env.target_pose_cam()
    dt, dr = pose_errors(T[:3, :3], T[:3, 3], e.R, e.t, env.T_world_cam[:3, :3])
    return {"err_t_table": [round(float(v), 6) for v in dt], "err_r_obj": [round(float(v), 6) for v in dr]}


def worker_runner(config: EpisodeConfig, spec: EstimatorSpec, policy: PolicySpec, videos: int = 0,
                  run_dir: str | None = None, threads: int | None = None) -> EpisodeRunner:
    """The runner of one worker (:func:`ycb_grasp.tools.backends.map_workers`), torch limited to its
    share of the cores (``threads``, :func:`limit_threads`)."""
    return limit_threads(threads, lambda: EpisodeRunner(config, spec, policy, videos, run_dir))


def limit_threads(threads: int | None, build: Callable[[], Any]) -> Any:
    """``build()`` with torch limited to ``threads`` (None: leave this process's settings as they are).

    ``OMP_NUM_THREADS`` is set before the estimator is built: a worker imports torch only then, and
    a runtime that fixes its threads when it compiles (OpenVINO) reads torch's count.
    """
    if threads is None:
        return build()
    os.environ["OMP_NUM_THREADS"] = str(threads)
    runner = build()
    if "torch" in sys.modules:  # an estimator that runs torch (built-in or plugin)
        sys.modules["torch"].set_num_threads(threads)
    return runner
