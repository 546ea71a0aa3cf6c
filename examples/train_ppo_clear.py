"""PPO (stable-baselines3) that clears the table from *estimated* poses: ``YCBClear-v0``, ``ordering="policy"``.

One episode clears a 5-object scene: every step is one pick-and-place attempt, the estimator runs
again on the image after it, and the agent chooses which object to pick next.
:class:`ycb_grasp.policies.clear_grasp.ClearGraspWrapper` gives PPO a flat observation of every
estimated object (detected, estimated position and rotation in the table frame via
``T_world_cam``, box size, one-hot obj_id, score; whether an earlier attempt placed it and the
attempts spent on it; attempts left and objects placed in the episode) and the action (slot,
dx, dy, yaw, height): the slot to pick and the target-centric grasp of
:mod:`ycb_grasp.policies.target_grasp` around that slot's estimated centre. The reward is 1 per
object placed, so an episode's return is its objects placed (0..5).

Discounting: an episode is at most ``5 * (1 + retries)`` attempts and the objective is the
undiscounted count placed, so ``gamma`` = 0.99 (0.99^4 = 0.96 over a 5-attempt episode: nearly the
count itself). A wasted attempt (an empty or finished slot) or a pick that knocks another object off
the table costs later reward, which ``gamma`` = 0 (the single-grasp example) would not see.
``gae_lambda`` = 0.95, SB3's default: with episodes this short its bias and variance differ little.

Training scenes are a fresh set drawn by the stored set's procedure from ``--train-scene-seed``
(cached in ``<out>/train_scenes_seed<S>_<N>.json``), never the stored 20, which only the evaluation
uses: the trained policy (deterministic) and the scripted policy in ``nearest_first`` ordering
(:class:`ycb_grasp.tools.clear_eval.ClearRunner`, as ``ycb-grasp evaluate --scenario clear``) clear the
first ``--eval-scenes`` stored scenes with the same estimator and env seeds ``--eval-seed + i``.

Usage::

    MUJOCO_GL=egl python examples/train_ppo_clear.py --timesteps 10000 --out runs/ppo_clear

``--estimator`` defaults to ``yolopose`` when the shipped checkpoint exists and to ``noisy``
otherwise (said on stdout). ``--envs N`` trains on N envs in spawned processes, each with its own
estimator (``--vec subproc``) or with one estimator in the main process that estimates every env's
frame in one batch call (``--vec batched``, :class:`ycb_grasp.vector.BatchedEstimateVecEnv`).
``--max-minutes`` stops training at a wall-clock limit (the results say so).

Writes into ``--out``: ``model.zip``, ``progress.csv`` (per finished
training episode: timestep, placed, attempts, no_target, scene), ``learning_curve.png`` (objects
placed per episode against env steps), ``eval_episodes.jsonl`` (one record per policy and scene)
and ``results.json`` / ``results.md`` (objects placed by each policy, 95 % Wilson intervals).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import ycb_grasp
from ycb_grasp.estimators import estimator_names
from ycb_grasp.estimators.learned import DEFAULT_CHECKPOINT
from ycb_grasp.policies.clear_grasp import ClearGraspWrapper
from ycb_grasp.policies.episode_log import EpisodeLog

EVAL_SEED = 0  # env seeds of the evaluation episodes (as ycb-grasp evaluate --scenario clear's default)


def estimator_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    if args.estimator == "noisy":
        return {"sigma_t": args.noise_t, "sigma_r": args.noise_r, "miss_rate": args.miss}
    if args.estimator.startswith("yolopose"):
        return {} if args.checkpoint is None else {"checkpoint": str(args.checkpoint)}
    return {}


def training_scenes(args: argparse.Namespace, out: Path) -> Path:
    """The training scene set's JSON: ``--train-scene-file``, else drawn from ``--train-scene-seed`` (cached in ``out``)."""
    if args.train_scene_file is not None:
        return args.train_scene_file
    from ycb_grasp.tasks.clear_scenes import generate_scenes, scenes_to_json

    path = out / f"train_scenes_seed{args.train_scene_seed}_{args.train_scene_count}.json"
    if not path.is_file():
        candidates = 2 * args.train_scene_count
        print(f"drawing {args.train_scene_count} training scenes of {candidates} candidates "
              f"(seed {args.train_scene_seed}, about 1 s a candidate) -> {path}")
        scenes = generate_scenes(args.train_scene_seed, args.train_scene_count, candidates,
                                 progress=not args.no_progress)
        path.write_text(json.dumps(scenes_to_json(scenes, args.train_scene_seed, candidates)))
    return path


def make_env(args: argparse.Namespace, scenes: str | os.PathLike | None, ordering: str = "policy") -> gym.Env:
    """A ``YCBClear-v0`` pose env with the run's estimator; ``ordering="policy"`` wrapped for PPO
    (:class:`ClearGraspWrapper` in SB3's ``Monitor``), else the bare env (the scripted policy's)."""
    env = gym.make(ycb_grasp.CLEAR_ENV_ID, ordering=ordering, retries=args.retries, scenes=scenes,
                   obs_mode="pose", camera_size=tuple(args.camera_size), estimator=args.estimator,
                   estimator_kwargs=estimator_kwargs(args))
    if ordering != "policy":
        return env
    from stable_baselines3.common.monitor import Monitor

    return Monitor(ClearGraspWrapper(env))


def _env_factory(args: argparse.Namespace, scenes: Path):
    def build() -> gym.Env:
        from ycb_grasp.tools.episodes import limit_threads

        return limit_threads(args.threads, lambda: make_env(args, scenes))  # SB3 seeds env k with seed + k
    return build


def _batched_env_factory(args: argparse.Namespace, scenes: Path):
    """A factory of :class:`ycb_grasp.vector.BatchedEstimateVecEnv`: called in its worker with the estimator to use."""
    def build(estimator) -> gym.Env:
        from stable_baselines3.common.monitor import Monitor

        env = gym.make(ycb_grasp.CLEAR_ENV_ID, ordering="policy", retries=args.retries, scenes=scenes,
                       obs_mode="pose", camera_size=tuple(args.camera_size), estimator=estimator)
        return Monitor(ClearGraspWrapper(env))
    return build


def make_vec_env(args: argparse.Namespace, scenes: Path):
    """The training VecEnv: ``--vec subproc`` (each env with its own estimator; DummyVecEnv for one env)
    or ``--vec batched`` (:class:`ycb_grasp.vector.BatchedEstimateVecEnv`: one estimator in this process
    estimates every worker's frame in one batch call)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    if args.vec == "batched":
        from ycb_grasp.vector import BatchedEstimateVecEnv

        return BatchedEstimateVecEnv([_batched_env_factory(args, scenes) for _ in range(args.envs)], args.estimator,
                                     estimator_kwargs(args), worker_threads=args.threads)
    fns = [_env_factory(args, scenes) for _ in range(args.envs)]
    return SubprocVecEnv(fns, start_method="spawn") if args.envs > 1 else DummyVecEnv(fns)


def _episode_row(timestep: int, info: dict[str, Any]) -> tuple[int, int, int, int, int]:
    picks = info["picks"]
    return (timestep, len(info["placed"]), len(picks), sum(p["failure"] == "no_target" for p in picks), int(info["scene"]))


def curve_log(max_seconds: float | None, csv: Path) -> EpisodeLog:
    """The training log: per finished episode (timestep, placed, attempts, no_target, scene); logs the
    last 50 episodes' mean placed, stops after ``max_seconds`` and rewrites ``csv`` at every rollout's end."""
    return EpisodeLog(("timestep", "placed", "attempts", "no_target", "scene"), _episode_row,
                      metric=("rollout/placed_last50", "placed"), window=50, max_seconds=max_seconds, csv=csv)


def train(args: argparse.Namespace, out: Path):
    """Train PPO on the training scenes; writes ``model.zip`` and ``progress.csv``; returns (model, EpisodeLog, seconds)."""
    from stable_baselines3 import PPO

    scenes = training_scenes(args, out)
    venv = make_vec_env(args, scenes)
    log = curve_log(None if args.max_minutes is None else 60.0 * args.max_minutes, out / "progress.csv")
    start = time.perf_counter()
    try:
        model = PPO("MlpPolicy", venv, n_steps=args.n_steps, batch_size=args.batch_size, n_epochs=args.epochs,
                    learning_rate=args.lr, gamma=args.gamma, gae_lambda=args.gae_lambda, ent_coef=args.ent_coef,
                    seed=args.seed, policy_kwargs={"net_arch": [128, 128]}, verbose=0,
                    tensorboard_log=str(out / "tb") if args.tensorboard else None)
        model.learn(total_timesteps=args.timesteps, callback=log.callback(), progress_bar=not args.no_progress)
    finally:
        venv.close()
    seconds = time.perf_counter() - start
    model.save(out / "model.zip")
    log.write_csv(out / "progress.csv")
    return model, log, seconds


def _record(policy: str, scene: int, seed: int, info: dict[str, Any], seconds: float) -> dict[str, Any]:
    picks = info["picks"]
    return {"policy": policy, "scene": scene, "seed": seed, "placed": len(info["placed"]),
            "grasped": sum(bool(p["grasped"]) for p in picks), "attempts": len(picks),
            "failures": [p["failure"] for p in picks], "seconds": round(seconds, 3),
            "picks": [{k: p.get(k) for k in ("object", "grasped", "placed", "failure")} for p in picks]}


def evaluate_ppo(model, args: argparse.Namespace) -> list[dict[str, Any]]:
    """The trained policy, deterministic, on the first ``--eval-scenes`` stored scenes (env seed ``--eval-seed + i``)."""
    from tqdm import tqdm

    env = make_env(args, None)
    records = []
    try:
        for i in tqdm(range(args.eval_scenes), desc="eval PPO", disable=args.no_progress):
            start = time.perf_counter()
            obs, info = env.reset(seed=args.eval_seed + i, options={"scene": i})
            done = False
            while not done:
                action, _ = model.predict(obs, deterministic=True)
                obs, _, terminated, truncated, info = env.step(action)
                done = terminated or truncated
            records.append(_record("ppo", i, args.eval_seed + i, info, time.perf_counter() - start))
    finally:
        env.close()
    return records


def evaluate_scripted(args: argparse.Namespace) -> list[dict[str, Any]]:
    """The scripted policy in ``nearest_first`` ordering on the same scenes and seeds (the clear evaluation's runner)."""
    from tqdm import tqdm

    from ycb_grasp.tools.clear_eval import ClearConfig, ClearRunner
    from ycb_grasp.tools.episodes import EstimatorSpec, PolicySpec

    config = ClearConfig(scenes=args.eval_scenes, orderings=("nearest_first",), retries=args.retries,
                         seed=args.eval_seed, camera_size=tuple(args.camera_size))
    runner = ClearRunner(config, EstimatorSpec(args.estimator, estimator_kwargs(args)), PolicySpec())
    records = []
    try:
        for episode in tqdm(config.plan(), desc="eval scripted", disable=args.no_progress):
            rec = runner.run(episode)
            info = {"placed": [p["object"] for p in rec["picks"] if p["placed"]], "picks": rec["picks"]}
            records.append(_record("scripted nearest_first", rec["scene"], rec["seed"], info, rec["seconds"]))
    finally:
        runner.close()
    return records


def summarise(records: list[dict[str, Any]], objects_per_scene: int = 5) -> dict[str, Any]:
    """Objects placed (and grasped) out of all the scenes' objects, with 95 % Wilson intervals (%)."""
    from ycb_grasp.tools.report import success_interval

    n = objects_per_scene * len(records)
    out: dict[str, Any] = {"scenes": len(records), "objects": n}
    for key in ("placed", "grasped"):
        k = int(sum(r[key] for r in records))
        lo, hi = success_interval(k, n) if n else (float("nan"), float("nan"))
        out[key] = k
        out[f"{key}_ci95"] = [round(100 * lo, 1), round(100 * hi, 1)]
    failures: dict[str, int] = {}
    for r in records:
        for f in r["failures"]:
            if f is not None:
                failures[f] = failures.get(f, 0) + 1
    out["failures"] = dict(sorted(failures.items(), key=lambda kv: -kv[1]))
    out["median_seconds_per_scene"] = float(np.median([r["seconds"] for r in records])) if records else None
    return out


def plot_curve(log: EpisodeLog, path: Path, window: int, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.0))
    if log.rows:
        t, placed, wasted = log.column("timestep"), log.column("placed"), log.column("no_target")
        w = max(1, min(window, len(placed)))
        kernel = np.ones(w) / w
        ax.plot(t[w - 1:], np.convolve(placed, kernel, mode="valid"), label="objects placed")
        ax.plot(t[w - 1:], np.convolve(wasted, kernel, mode="valid"), label="attempts wasted (no_target)", alpha=0.7)
        ax.legend()
    ax.set_xlabel("environment steps (= pick-and-place attempts)")
    ax.set_ylabel(f"per training episode, mean of last {window}")
    ax.set_ylim(0, 5)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--estimator", choices=estimator_names(), default=None,
                   help="estimator in the loop; default yolopose if the shipped checkpoint exists, else noisy")
    p.add_argument("--checkpoint", type=Path, default=None, help="yolopose*: checkpoint (default: the shipped one)")
    p.add_argument("--noise-t", type=float, default=0.01, help="noisy: translation sigma per axis, m (default 0.01)")
    p.add_argument("--noise-r", type=float, default=5.0, help="noisy: rotation sigma, deg (default 5)")
    p.add_argument("--miss", type=float, default=0.0, help="noisy: miss rate (default 0)")
    p.add_argument("--retries", type=int, default=0, help="extra attempts per object (default 0, as the clear evaluation)")
    p.add_argument("--camera-size", nargs=2, type=int, default=(640, 480), metavar=("W", "H"))
    p.add_argument("--timesteps", type=int, default=10000, help="attempts to train on (default 10000)")
    p.add_argument("--n-steps", type=int, default=128, help="PPO rollout length per env (default 128)")
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--epochs", type=int, default=10)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--gamma", type=float, default=0.99, help="discount (default 0.99; see the module docstring)")
    p.add_argument("--gae-lambda", type=float, default=0.95)
    p.add_argument("--ent-coef", type=float, default=0.0)
    p.add_argument("--max-minutes", type=float, default=None,
                   help="stop training after this many minutes of wall-clock even if --timesteps are not reached")
    p.add_argument("--envs", type=int, default=1, help="parallel envs (SubprocVecEnv, spawn) (default 1)")
    p.add_argument("--vec", choices=("subproc", "batched"), default="subproc",
                   help="training VecEnv: subproc (default; an estimator per env) or batched (ycb_grasp.vector: "
                        "one estimator here, one batch call per step of all envs)")
    p.add_argument("--threads", type=int, default=None,
                   help="torch / OpenVINO threads per env process (default: max(1, cores // envs))")
    p.add_argument("--train-scene-seed", type=int, default=1,
                   help="seed of the training scene set (default 1; the stored set is for evaluation only)")
    p.add_argument("--train-scene-count", type=int, default=50, help="training scenes to draw (default 50)")
    p.add_argument("--train-scene-file", type=Path, default=None,
                   help="a scene set JSON to train on instead of drawing one")
    p.add_argument("--eval-scenes", type=int, default=20, help="stored scenes to evaluate on, 0..20 (default 20)")
    p.add_argument("--eval-seed", type=int, default=EVAL_SEED, help="env seed of evaluation scene 0 (default 0)")
    p.add_argument("--no-scripted", action="store_true", help="skip the scripted nearest_first evaluation")
    p.add_argument("--window", type=int, default=50, help="episodes in the learning curve's rolling mean")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("runs/ppo_clear"))
    p.add_argument("--tensorboard", action="store_true", help="also log to <out>/tb")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    for name in ("timesteps", "n_steps", "batch_size", "epochs", "envs", "train_scene_count"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.max_minutes is not None and args.max_minutes <= 0:
        p.error(f"--max-minutes must be > 0, got {args.max_minutes}")
    if args.retries < 0:
        p.error(f"--retries must be >= 0, got {args.retries}")
    if not 0 <= args.eval_scenes <= 20:
        p.error(f"--eval-scenes must be in 0..20 (the stored set holds 20), got {args.eval_scenes}")
    if not 0.0 <= args.gamma <= 1.0 or not 0.0 <= args.gae_lambda <= 1.0:
        p.error("--gamma and --gae-lambda must be in [0, 1]")
    if args.train_scene_file is not None and not args.train_scene_file.is_file():
        p.error(f"--train-scene-file {args.train_scene_file} is not a file")
    if args.threads is None:
        args.threads = max(1, (os.cpu_count() or 1) // args.envs)
    if args.estimator is None:
        args.estimator = "yolopose" if DEFAULT_CHECKPOINT.is_file() else "noisy"
        why = "shipped checkpoint found" if args.estimator == "yolopose" else f"no checkpoint at {DEFAULT_CHECKPOINT}"
        print(f"estimator: {args.estimator} ({why})")
    return args


def _cell(s: dict[str, Any]) -> str:
    lo, hi = s["placed_ci95"]
    return f"{s['placed']} / {s['objects']} ({lo:.1f}-{hi:.1f} %)"


def main(argv: list[str] | None = None) -> dict[str, Any]:
    args = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    load_start = os.getloadavg()[0]
    model, log, seconds = train(args, args.out)
    plot_curve(log, args.out / "learning_curve.png", args.window,
               f"PPO clears the table, {args.estimator} estimates ({model.num_timesteps} attempts)")
    results: dict[str, Any] = {
        "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
        "training": {"timesteps": int(model.num_timesteps), "episodes": len(log.rows), "seconds": round(seconds, 1),
                     "stopped_by_max_minutes": log.stopped_early,
                     "placed_per_episode_first50": float(np.mean(log.column("placed")[:50])) if log.rows else None,
                     "placed_per_episode_last50": log.recent_mean("placed", 50),
                     "load_average_1min": {"start": load_start,
                                           "mean": float(np.mean(log.load)) if log.load else None,
                                           "max": max(log.load) if log.load else None}},
        "evaluation": {}}
    records: list[dict[str, Any]] = []
    if args.eval_scenes:
        records += evaluate_ppo(model, args)
        if not args.no_scripted:
            records += evaluate_scripted(args)
        for policy in dict.fromkeys(r["policy"] for r in records):
            results["evaluation"][policy] = summarise([r for r in records if r["policy"] == policy])
    (args.out / "eval_episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    (args.out / "results.json").write_text(json.dumps(results, indent=2))
    lines = [f"| policy ({args.estimator} estimates, {args.eval_scenes} stored scenes) | placed (95 % Wilson) | grasped "
             "| wasted attempts (no_target) |", "|---|---:|---:|---:|"]
    for policy, s in results["evaluation"].items():
        lines.append(f"| {policy} | {_cell(s)} | {s['grasped']} | {s['failures'].get('no_target', 0)} |")
    if not results["evaluation"]:
        lines = ["no evaluation (--eval-scenes 0)"]
    (args.out / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return results


if __name__ == "__main__":
    main(sys.argv[1:])
    sys.exit(0)
