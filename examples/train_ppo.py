"""PPO (stable-baselines3) that learns to grasp from *estimated* poses: ``obs_mode="pose"``, ``grasp`` control.

The agent sees what a pose estimator reports about the target, never the simulator's state:
:class:`ycb_grasp.policies.target_grasp.TargetGraspWrapper` turns the env's padded pose observation into a flat vector (whether
the target was detected, its estimated position and rotation in the table frame via the camera
calibration ``T_world_cam``, the bounding-box size and a one-hot obj_id of the target's known
model) and makes the action relative to the estimate: (dx, dy) offsets of up to
``OFFSET`` = 3 cm around the estimated target centre, the jaw yaw (+-90 deg) and the TCP height
(the env's grasp-mode height range). One step runs a whole grasp (open, approach, close, lift,
hold); the reward is the env's sparse success (1 or 0), so the mean reward is the success rate.
A saved ``model.zip`` is scored in the closed loop by ``ycb-grasp evaluate --policy sb3 --policy-arg
path=<out>/<estimator>/model.zip --control-mode grasp``.

Usage::

    MUJOCO_GL=egl python examples/train_ppo.py --timesteps 6000 --out runs/ppo            # one policy
    MUJOCO_GL=egl python examples/train_ppo.py --compare --timesteps 6000 --out runs/ppo  # oracle vs --estimator

``--envs N`` trains on N spawned workers (``SubprocVecEnv``); with ``--batched-estimates`` the workers run
without their estimator and one estimator in this process estimates all their frames in one call per step
(:class:`ycb_grasp.vector.BatchedEstimateVecEnv`). ``--estimator`` defaults to ``yolopose`` when the shipped checkpoint exists and to ``noisy``
otherwise (said on stdout). ``--compare`` trains one policy on ``oracle`` estimates and one on
``--estimator`` estimates and evaluates both policies with both estimators on the same seeded
episodes. Writes into ``--out``: per policy ``<estimator>/model.zip`` and ``<estimator>/progress.csv``
(timestep, success per finished episode), ``learning_curve.png`` and ``results.json`` /
``results.md`` (success of each policy on each estimator, ``--eval-episodes`` each).
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import ycb_grasp
from ycb_grasp.estimators import PoseEstimator, estimator_names
from ycb_grasp.estimators.learned import DEFAULT_CHECKPOINT
from ycb_grasp.policies.episode_log import EpisodeLog
from ycb_grasp.policies.target_grasp import TargetGraspWrapper

DEFAULT_OBJECTS = ("004_sugar_box", "005_tomato_soup_can", "006_mustard_bottle", "008_pudding_box", "009_gelatin_box",
                   "010_potted_meat_can", "011_banana", "061_foam_brick")
EVAL_SEED = 1_000_000  # evaluation episodes use seeds EVAL_SEED + i, disjoint from training


def estimator_kwargs(name: str, args: argparse.Namespace) -> dict[str, Any]:
    if name == "noisy":
        return {"sigma_t": args.noise_t, "sigma_r": args.noise_r, "miss_rate": args.miss}
    if name.startswith("yolopose"):
        return {} if args.checkpoint is None else {"checkpoint": str(args.checkpoint)}
    return {}


def make_env(estimator: str | PoseEstimator, args: argparse.Namespace) -> gym.Env:
    """One wrapped training/evaluation env with the given estimator (a name, or an instance to use as it is)."""
    from stable_baselines3.common.monitor import Monitor

    kwargs = estimator_kwargs(estimator, args) if isinstance(estimator, str) else None
    env = gym.make(ycb_grasp.ENV_ID, objects=list(args.objects), num_objects=tuple(args.num_objects),
                   obs_mode="pose", control_mode="grasp", reward_mode="sparse", camera_size=tuple(args.camera_size),
                   estimator=estimator, estimator_kwargs=kwargs)
    return Monitor(TargetGraspWrapper(env), info_keywords=("success",))


def _env_factory(estimator: str, args: argparse.Namespace):
    def build() -> gym.Env:
        return make_env(estimator, args)  # SB3 seeds env k of the VecEnv with seed + k
    return build


def success_log() -> EpisodeLog:
    """The training log: (timestep, success) of every finished episode; logs the last 100 episodes' rate."""
    return EpisodeLog(("timestep", "success"), lambda t, info: (t, bool(info["success"])),
                      metric=("rollout/success_rate_last100", "success"), window=100)


def train(estimator: str, args: argparse.Namespace, out: Path):
    """Train one PPO policy on ``estimator`` estimates; returns (model, EpisodeLog)."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    if args.batched_estimates:  # workers: physics and rendering; one estimator here, one batch call per step
        from ycb_grasp.vector import BatchedEstimateVecEnv

        venv = BatchedEstimateVecEnv([functools.partial(make_env, args=args)] * args.envs, estimator,
                                     estimator_kwargs(estimator, args))
    else:
        fns = [_env_factory(estimator, args) for _ in range(args.envs)]
        venv = SubprocVecEnv(fns, start_method="spawn") if args.envs > 1 else DummyVecEnv(fns)
    log = success_log()
    try:
        model = PPO("MlpPolicy", venv, n_steps=args.n_steps, batch_size=args.batch_size, n_epochs=args.epochs,
                    learning_rate=args.lr, gamma=0.0, gae_lambda=0.0, ent_coef=args.ent_coef, seed=args.seed,
                    policy_kwargs={"net_arch": [128, 128]}, verbose=0,
                    tensorboard_log=str(out / "tb") if args.tensorboard else None)
        model.learn(total_timesteps=args.timesteps, callback=log.callback(), progress_bar=not args.no_progress)
    finally:
        venv.close()
    run_dir = out / estimator
    run_dir.mkdir(parents=True, exist_ok=True)
    model.save(run_dir / "model.zip")
    log.write_csv(run_dir / "progress.csv")
    return model, log


def evaluate_policy(model, estimator: str, args: argparse.Namespace) -> dict[str, Any]:
    """Deterministic success rate of ``model`` on ``args.eval_episodes`` seeded episodes with ``estimator``."""
    from tqdm import tqdm

    env = make_env(estimator, args)
    successes = []
    try:
        for i in tqdm(range(args.eval_episodes), desc=f"eval on {estimator}", disable=args.no_progress):
            obs, _ = env.reset(seed=EVAL_SEED + i)
            action, _ = model.predict(obs, deterministic=True)
            _, _, _, _, info = env.step(action)
            successes.append(bool(info["success"]))
    finally:
        env.close()
    return {"episodes": len(successes), "successes": int(sum(successes)),
            "success_rate": 100.0 * float(np.mean(successes))}


def plot_curves(logs: dict[str, EpisodeLog], path: Path, window: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.0))
    for name, log in logs.items():
        if not log.rows:
            continue
        t, s = log.column("timestep"), log.column("success")
        w = max(1, min(window, len(s)))
        rolling = np.convolve(s, np.ones(w) / w, mode="valid")
        ax.plot(t[w - 1:], 100.0 * rolling, label=f"trained on {name} estimates")
    ax.set_xlabel("environment steps (= grasp attempts)")
    ax.set_ylabel(f"training success (%), mean of last {window} episodes")
    ax.set_ylim(0, 100)
    ax.set_title("PPO, grasp control, estimated target pose")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--estimator", choices=estimator_names(), default=None,
                   help="estimator of the (second) policy; default yolopose if the shipped checkpoint exists, else noisy")
    p.add_argument("--compare", action="store_true",
                   help="also train on oracle estimates, and evaluate both policies with both estimators")
    p.add_argument("--checkpoint", type=Path, default=None, help="yolopose*: checkpoint (default: the shipped one)")
    p.add_argument("--noise-t", type=float, default=0.01, help="noisy: translation sigma per axis, m (default 0.01)")
    p.add_argument("--noise-r", type=float, default=5.0, help="noisy: rotation sigma, deg (default 5)")
    p.add_argument("--miss", type=float, default=0.0, help="noisy: miss rate (default 0)")
    p.add_argument("--objects", nargs="+", default=list(DEFAULT_OBJECTS), help="objects of the scenes")
    p.add_argument("--num-objects", nargs=2, type=int, default=(1, 1), metavar=("LO", "HI"))
    p.add_argument("--camera-size", nargs=2, type=int, default=(640, 480), metavar=("W", "H"))
    p.add_argument("--timesteps", type=int, default=6000, help="grasp attempts per policy (default 6000)")
    p.add_argument("--n-steps", type=int, default=256, help="PPO rollout length per env (default 256)")
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--epochs", type=int, default=10)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--ent-coef", type=float, default=0.0)
    p.add_argument("--envs", type=int, default=1, help="parallel envs (SubprocVecEnv, spawn) (default 1)")
    p.add_argument("--batched-estimates", action="store_true",
                   help="run the --envs envs in spawned workers without their estimator: one estimator in this process "
                        "estimates all their frames in one call per step (ycb_grasp.vector.BatchedEstimateVecEnv)")
    p.add_argument("--eval-episodes", type=int, default=100)
    p.add_argument("--window", type=int, default=200, help="episodes in the learning curve's rolling mean")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("runs/ppo"))
    p.add_argument("--tensorboard", action="store_true", help="also log to <out>/tb")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    if args.estimator is None:
        args.estimator = "yolopose" if DEFAULT_CHECKPOINT.is_file() else "noisy"
        print(f"estimator: {args.estimator} ({'shipped checkpoint found' if args.estimator == 'yolopose' else f'no checkpoint at {DEFAULT_CHECKPOINT}'})")
    if args.compare and args.estimator == "oracle":
        p.error("--compare trains on oracle and on --estimator; pick a non-oracle --estimator")
    return args


def main(argv: list[str] | None = None) -> dict[str, Any]:
    args = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    trained = ["oracle", args.estimator] if args.compare else [args.estimator]
    evaluated = trained if args.compare else [args.estimator]
    models, logs = {}, {}
    for name in trained:
        models[name], logs[name] = train(name, args, args.out)
    plot_curves(logs, args.out / "learning_curve.png", args.window)
    results = {"args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
               "training_success_rate": {n: 100.0 * float(np.mean(logs[n].column("success"))) if logs[n].rows else None
                                         for n in trained},
               "evaluation": {f"trained on {t}": {f"evaluated on {e}": evaluate_policy(models[t], e, args)
                                                  for e in evaluated} for t in trained}}
    (args.out / "results.json").write_text(json.dumps(results, indent=2))
    lines = ["| policy | " + " | ".join(f"evaluated on {e}" for e in evaluated) + " |",
             "|---|" + "---:|" * len(evaluated)]
    for t in trained:
        cells = [results["evaluation"][f"trained on {t}"][f"evaluated on {e}"] for e in evaluated]
        lines.append(f"| trained on {t} | " + " | ".join(f"{c['success_rate']:.1f} % ({c['successes']}/{c['episodes']})"
                                                          for c in cells) + " |")
    (args.out / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return results


if __name__ == "__main__":
    main(sys.argv[1:])
    sys.exit(0)
