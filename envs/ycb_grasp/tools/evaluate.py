"""Closed-loop evaluation (``ycb-grasp evaluate``): the scripted grasp policy on estimated poses.

Every episode resets a seeded scene with ``obs_mode="pose"``; the estimator runs once on the first
camera image, and the target's estimate (the best-scoring one of its obj_id) is all the
:class:`~ycb_grasp.policies.scripted.ScriptedGraspPolicy` gets of the target (the other estimates are
passed as obstacles). A missed target fails the episode. Episode ``i`` uses seed
``seed + i`` and target ``objects[i % len(objects)]``, so runs of different estimators with
the same :class:`EpisodeConfig` see the same scenes and success rates compare pairwise.

Output, per run (``<out>/<label>/``, label e.g. ``oracle``, ``noisy_t10mm_r5deg_m0``, ``yolopose``):

* ``run.json``: the estimator and episode configuration (``--resume`` refuses a different one);
* ``episodes.jsonl``: one record per finished episode, appended and flushed as it ends
  (``object``, ``obj_id``, ``seed``, ``episode``, ``estimator``, ``num_objects``, ``detected``,
  ``add`` / ``add_s`` (m, null when missed), ``latency_s``, ``success``, ``steps``, ``lift`` (m),
  ``failure`` (null, ``missed``, ``no_grasp``, ``out_of_range``, ``not_lifted``, ``physics_error``)
  and ``detail``). An interrupted run keeps every finished record; a resumed one runs only the
  (object, seed) pairs not yet recorded (a final line cut off by a kill is dropped first);
* ``table.md`` / ``table.json``: success per target object.

The report over all runs in ``<out>`` (summary table and plots) is :mod:`ycb_grasp.tools.evaluate_report`.
Episodes run in ``workers`` processes (``multiprocessing`` spawn context; each builds its own env,
estimator and policy), or with ``backend="ray"`` in as many Ray actors, on this machine or a cluster
(:mod:`ycb_grasp.tools.ray_backend`).
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import sys
from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import binomtest
from tqdm import tqdm

from ycb_grasp.estimators.registry import REGISTRY as ESTIMATOR_REGISTRY
from ycb_grasp.estimators.registry import run_label
from ycb_grasp.sim.objects import find_model_files, models_root, resolve_names
from ycb_grasp.sim.objects import spec as object_spec

RECORDS, RUN_FILE = "episodes.jsonl", "run.json"
CONTROL_MODES = ("ee_delta", "grasp")
FAILURES = ("missed", "no_grasp", "out_of_range", "not_lifted", "physics_error")


@dataclass(frozen=True)
class Episode:
    """One evaluation episode: its index in the plan, env seed and target object name."""

    index: int
    seed: int
    target: str


@dataclass(frozen=True)
class EpisodeConfig:
    """Everything that fixes the episodes (identical configs give identical scenes and targets).

    Attributes:
        objects: object names the scenes draw from; episode ``i`` targets ``objects[i % n]``.
        num_objects: objects per scene, inclusive (lo, hi) in 1..5 (None: the env's default).
        seed: seed of episode 0.
        control_mode: ``"ee_delta"`` (closed-loop state machine) or ``"grasp"`` (one grasp primitive).
        camera_size: (W, H) of the image the estimator sees.
        render_settings: render preset of that image (``"fast"`` or ``"realistic"``).
    """

    objects: tuple[str, ...] = ()
    num_objects: tuple[int, int] | None = None
    seed: int = 0
    control_mode: str = "ee_delta"
    camera_size: tuple[int, int] = (640, 480)
    render_settings: str = "fast"

    def __post_init__(self) -> None:
        object.__setattr__(self, "objects", tuple(resolve_names(list(self.objects) or None)))
        if self.num_objects is not None:
            object.__setattr__(self, "num_objects", tuple(int(v) for v in self.num_objects))
        object.__setattr__(self, "camera_size", tuple(int(v) for v in self.camera_size))
        if self.control_mode not in CONTROL_MODES:
            raise ValueError(f"control_mode={self.control_mode!r} is not supported; use one of {list(CONTROL_MODES)}")

    def episode(self, index: int) -> Episode:
        return Episode(index, self.seed + index, self.objects[index % len(self.objects)])

    def to_dict(self) -> dict[str, Any]:
        return json.loads(json.dumps(asdict(self)))  # tuples -> lists, as read back from run.json


@dataclass(frozen=True)
class EstimatorSpec:
    """An estimator by registry name and keyword arguments (picklable, for the worker processes)."""

    name: str
    kwargs: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        params = ESTIMATOR_REGISTRY.check_kwargs(self.name, self.kwargs)  # unknown names and arguments raise
        if self.name == "noisy":  # fill the defaults: the label and run.json name every noise setting
            defaults = {k: p.default for k, p in params.items()}
            object.__setattr__(self, "kwargs", {**defaults, **self.kwargs})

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
        from ycb_grasp.policies.api import REGISTRY

        REGISTRY.check_kwargs(self.name, self.kwargs)  # unknown names and arguments raise

    @property
    def is_default(self) -> bool:
        return self.name == "scripted" and not self.kwargs

    @property
    def label(self) -> str:
        from ycb_grasp.policies.api import REGISTRY

        return REGISTRY.run_label(self.name, self.kwargs)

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

    def __init__(self, config: EpisodeConfig, spec: EstimatorSpec, policy: PolicySpec = PolicySpec()) -> None:
        import gymnasium as gym

        from ycb_grasp import ENV_ID
        from ycb_grasp.policies.api import make_policy

        self.config, self.spec, self.policy_spec = config, spec, policy
        self.env = gym.make(ENV_ID, objects=list(config.objects), num_objects=config.num_objects,
                            obs_mode="pose", control_mode=config.control_mode, camera_size=config.camera_size,
                            render_settings=config.render_settings, estimator=spec.name,
                            estimator_kwargs=spec.kwargs)
        self.policy = make_policy(policy.name, **policy.kwargs)

    def run(self, episode: Episode) -> dict[str, Any]:
        """Play one episode; returns its record (see the module docstring)."""
        from ycb_grasp.policies.api import PolicyFailure

        obs, info = self.env.reset(seed=episode.seed, options={"target": episode.target})
        u = self.env.unwrapped
        rec: dict[str, Any] = {
            "object": episode.target, "obj_id": u.target_obj_id, "seed": episode.seed, "episode": episode.index,
            "estimator": run_name(self.spec, self.policy_spec), "num_objects": len(u.active), "detected": info["target_detected"],
            "add": finite_or_none(info["target_add"]), "add_s": finite_or_none(info["target_add_s"]),
            "latency_s": info["estimator_latency"], "success": False, "steps": 0, "lift": 0.0,
            "failure": None, "detail": None,
        }
        if u.target_estimate is None:
            rec["failure"] = "missed"
            return rec
        try:
            self.policy.reset(self.env, obs)
        except PolicyFailure as err:
            rec.update(failure=err.kind, detail=err.detail)
            return rec
        done, steps = False, 0
        while not done:
            obs, _, terminated, truncated, info = self.env.step(self.policy.act(obs))
            steps += 1
            done = terminated or truncated
        rec.update(success=bool(info["success"]), steps=steps, lift=float(info["lift"]))
        if "physics_error" in info:
            rec.update(failure="physics_error", detail=info["physics_error"])
        elif not info["success"]:
            rec["failure"] = "not_lifted"
        return rec

    def close(self) -> None:
        self.env.close()


# ---------------------------------------------------------------------- worker processes
_RUNNER: EpisodeRunner | None = None
_START_ERROR: Exception | None = None


def _check_models(config: EpisodeConfig) -> None:
    """Raise the library's missing-models error here, in the parent, before any worker is spawned."""
    root = models_root()
    for name in resolve_names(list(config.objects) or None):
        find_model_files(root, object_spec(name))


def worker_runner(config: EpisodeConfig, spec: EstimatorSpec, policy: PolicySpec, torch_threads: int) -> EpisodeRunner:
    """The runner of one worker process (local pool or Ray actor), torch limited to its share of the cores.

    ``OMP_NUM_THREADS`` is set before the estimator is built: a worker imports torch only then, and
    a runtime that fixes its threads when it compiles (OpenVINO) reads torch's count.
    """
    os.environ["OMP_NUM_THREADS"] = str(torch_threads)
    runner = EpisodeRunner(config, spec, policy)
    if "torch" in sys.modules:  # an estimator that runs torch (built-in or plugin)
        sys.modules["torch"].set_num_threads(torch_threads)
    return runner


def _init_worker(config: EpisodeConfig, spec: EstimatorSpec, policy: PolicySpec, torch_threads: int) -> None:
    """Build the worker's runner; a failure is kept for :func:`_run_in_worker` to raise (a Pool whose
    initializer raises respawns the worker forever instead of failing)."""
    global _RUNNER, _START_ERROR
    try:
        _RUNNER = worker_runner(config, spec, policy, torch_threads)
    except Exception as err:  # e.g. an estimator argument out of range, a bad camera size
        _START_ERROR = err


def _run_in_worker(episode: Episode) -> dict[str, Any]:
    if _START_ERROR is not None:
        raise _START_ERROR  # sent to the parent, which stops the pool and re-raises it
    return _RUNNER.run(episode)


def run_episodes(config: EpisodeConfig, spec: EstimatorSpec, episodes: list[Episode], workers: int = 1,
                 backend: str = "local", ray_address: str | None = None,
                 policy: PolicySpec = PolicySpec()) -> Iterator[dict[str, Any]]:
    """Records of ``episodes`` in completion order; ``workers > 1`` runs them in spawned processes,
    ``backend="ray"`` in Ray actors (:mod:`ycb_grasp.tools.ray_backend`; ``ray_address`` = a cluster)."""
    from ycb_grasp.tools.ray_backend import BACKENDS, ray_run_episodes

    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
    if ray_address and backend != "ray":
        raise ValueError("a Ray address needs backend='ray' (--backend ray)")
    if not episodes:
        return
    if backend == "ray":
        _check_models(config)
        yield from ray_run_episodes(config, spec, episodes, workers, ray_address, policy)
        return
    workers = min(workers, len(episodes))
    if workers == 1:
        runner = EpisodeRunner(config, spec, policy)
        try:
            yield from map(runner.run, episodes)
        finally:
            runner.close()
        return
    _check_models(config)
    threads = max(1, (os.cpu_count() or 1) // workers)
    pool = mp.get_context("spawn").Pool(workers, initializer=_init_worker,
                                        initargs=(config, spec, policy, threads))
    try:
        yield from pool.imap_unordered(_run_in_worker, episodes)
    except BaseException:  # interrupted, failed, or the caller stopped iterating: stop the workers now
        pool.terminate()
        raise
    else:
        pool.close()
    finally:
        pool.join()


# ---------------------------------------------------------------------- records
def load_records(path: str | os.PathLike, repair: bool = False) -> list[dict[str, Any]]:
    """Read an ``episodes.jsonl``; with ``repair``, rewrite the file for appending: drop a cut-off last
    line, and end a complete last record that lacks its newline with one.

    Raises:
        ValueError: on a malformed line other than the last, or a repeated (object, seed) pair.
    """
    path = Path(path)
    if not path.is_file():
        return []
    text = path.read_text()
    lines = text.splitlines()
    records = []
    for n, line in enumerate(lines, 1):
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError as err:
            last = n == len(lines)
            if not (repair and last):
                raise ValueError(f"{path}:{n}: not a JSON record ({err}); "
                                 + ("a run killed mid-write leaves such a last line: resume with --resume"
                                    if last else "the file is corrupt; delete the line or the file")) from err
    if repair and text and (len(records) < len(lines) or not text.endswith("\n")):
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text("".join(f"{ln}\n" for ln in lines[:len(records)]))
        os.replace(tmp, path)
    seen: set[tuple[str, int]] = set()
    for r in records:
        key = (r["object"], r["seed"])
        if key in seen:
            raise ValueError(f"{path}: episode (object {key[0]}, seed {key[1]}) is recorded twice")
        seen.add(key)
    return records


def _prepare_run(run_dir: Path, run_info: dict[str, Any], resume: bool) -> list[dict[str, Any]]:
    """Create or check ``run_dir``; returns the records already there (resume)."""
    records_path, run_file = run_dir / RECORDS, run_dir / RUN_FILE
    existing = records_path.is_file() and records_path.stat().st_size > 0
    if existing and not resume:
        raise ValueError(f"{records_path} already holds episodes; pass --resume to continue that run, "
                         "or choose another --out")
    if run_file.is_file():
        before = json.loads(run_file.read_text())
        if resume and before != run_info:
            diff = sorted(k for k in set(before) | set(run_info) if before.get(k) != run_info.get(k))
            raise ValueError(f"{run_file} was written for a different run ({', '.join(diff)} differ: "
                             f"{ {k: before.get(k) for k in diff} } there vs { {k: run_info.get(k) for k in diff} } now); "
                             "resume with the same settings or choose another --out")
    run_dir.mkdir(parents=True, exist_ok=True)
    run_file.write_text(json.dumps(run_info, indent=2))
    return load_records(records_path, repair=True)


def evaluate(config: EpisodeConfig, spec: EstimatorSpec, episodes: int, out: str | os.PathLike,
             workers: int = 1, resume: bool = False, progress: bool = True, backend: str = "local",
             ray_address: str | None = None, policy: PolicySpec = PolicySpec()) -> list[dict[str, Any]]:
    """Run (or, with ``resume``, continue) episodes ``0..episodes-1`` of one estimator; returns all its records.

    Writes ``<out>/<run name>/`` (``run.json``, ``episodes.jsonl``, ``table.md``, ``table.json``); the run
    name is the estimator's label, plus ``+<policy label>`` for a policy other than the scripted one.
    ``backend``/``ray_address``: where the episodes run (:func:`run_episodes`); the records and the
    resume logic are the same for both backends.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    label = run_name(spec, policy)
    run_dir = Path(out) / label
    run_info = {"label": label, "estimator": spec.to_dict(), "episode_config": config.to_dict()}
    if not policy.is_default:  # runs of the scripted policy keep the run.json of earlier versions
        run_info["policy"] = policy.to_dict()
    done = {(r["object"], r["seed"]) for r in _prepare_run(run_dir, run_info, resume)}
    plan = [config.episode(i) for i in range(episodes)]
    todo = [e for e in plan if (e.target, e.seed) not in done]
    with (run_dir / RECORDS).open("a") as f, tqdm(total=len(plan), initial=len(plan) - len(todo), desc=label,
                                                   unit="episode", disable=not progress) as bar:
        wins, runs = 0, 0
        for rec in run_episodes(config, spec, todo, workers, backend, ray_address, policy):
            f.write(json.dumps(rec) + "\n")
            f.flush()
            wins, runs = wins + bool(rec["success"]), runs + 1
            bar.update()
            bar.set_postfix(success=f"{wins}/{runs}")  # running rate of this session's episodes
    records = load_records(run_dir / RECORDS)
    write_object_table(records, run_dir)
    return records


# ---------------------------------------------------------------------- tables
def success_interval(successes: int, n: int) -> tuple[float, float]:
    """95 % Wilson score interval of a success rate (fractions)."""
    ci = binomtest(successes, n).proportion_ci(confidence_level=0.95, method="wilson")
    return float(ci.low), float(ci.high)


def _median_mm(values: Iterable[float | None]) -> float | None:
    v = [x for x in values if x is not None]
    return float(np.median(v) * 1000.0) if v else None


def group_stats(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Episodes, successes, rates (%), 95 % interval (%), detection rate, median ADD / ADD-S (mm), latency (ms)."""
    n = len(records)
    k = sum(bool(r["success"]) for r in records)
    lo, hi = success_interval(k, n)
    return {"episodes": n, "successes": k, "success_rate": 100.0 * k / n, "ci95": [100.0 * lo, 100.0 * hi],
            "detection_rate": 100.0 * sum(bool(r["detected"]) for r in records) / n,
            "median_add_mm": _median_mm(r["add"] for r in records),
            "median_add_s_mm": _median_mm(r["add_s"] for r in records),
            "mean_latency_ms": 1000.0 * float(np.mean([r["latency_s"] for r in records])),
            "failures": {f: sum(r["failure"] == f for r in records) for f in FAILURES}}


def object_table(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Per-object success (rows in obj_id order) and the total, as a JSON-able dict."""
    if not records:
        raise ValueError("no episode records to tabulate")
    by_obj: dict[tuple[int, str], list[dict[str, Any]]] = {}
    for r in records:
        by_obj.setdefault((r["obj_id"], r["object"]), []).append(r)
    rows = [{"obj_id": oid, "object": name, **group_stats(rs)} for (oid, name), rs in sorted(by_obj.items())]
    return {"estimator": records[0]["estimator"], "objects": rows, "total": group_stats(records)}


def _fmt(v: float | None, digits: int = 1) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def object_table_markdown(table: dict[str, Any]) -> str:
    lines = [f"Closed-loop grasp success with estimator `{table['estimator']}`", "",
             "| Object | Episodes | Success % | Detected % | Median ADD (mm) | Median ADD-S (mm) |",
             "|---|---:|---:|---:|---:|---:|"]
    for r in [*table["objects"], {"object": "**ALL**", **table["total"]}]:
        lines.append(f"| {r['object']} | {r['episodes']} | {r['success_rate']:.1f} | {r['detection_rate']:.1f} | "
                     f"{_fmt(r['median_add_mm'])} | {_fmt(r['median_add_s_mm'])} |")
    t = table["total"]
    lines += ["", f"Success {t['successes']}/{t['episodes']} = {t['success_rate']:.1f} % "
              f"(95 % CI {t['ci95'][0]:.1f}-{t['ci95'][1]:.1f}); mean estimator latency {t['mean_latency_ms']:.1f} ms; "
              "failures: " + ", ".join(f"{k} {v}" for k, v in t["failures"].items())]
    return "\n".join(lines) + "\n"


def write_object_table(records: list[dict[str, Any]], run_dir: str | os.PathLike) -> dict[str, Any]:
    """Write ``table.json`` and ``table.md`` into ``run_dir``; returns the table."""
    table = object_table(records)
    run_dir = Path(run_dir)
    (run_dir / "table.json").write_text(json.dumps(table, indent=2))
    (run_dir / "table.md").write_text(object_table_markdown(table))
    return table
