"""PPO in grasp mode on the oracle for a fixed wall-clock budget: this tree vs a baseline commit, one run.

Each tree (the baseline checked out into a temporary git worktree) runs its own
``examples/train_ppo.py`` pieces, so the policy, wrapper and hyper-parameters are that tree's:
``make_env("oracle", args)`` (the target-centric grasp wrapper over ``obs_mode="pose"``,
``control_mode="grasp"``), SB3 PPO stopped by a callback after ``--budget`` seconds of training,
then ``evaluate_policy`` on ``--eval-episodes`` deterministic seeded episodes. Reported: env steps
(= grasp attempts) per second of training, steps reached, training success of the last 200
episodes and the evaluated success. Writes ``<out>/ppo_grasp_speed.md`` / ``.json``.

    python benchmarks/speed/bench_ppo_grasp.py --baseline-commit 5e85d17 --budget 180
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

from bench_grasp_mode import RESULTS, tree_env, worktree

TRAIN = r"""
import json, sys, time
import numpy as np
sys.path.insert(0, "examples")
import train_ppo
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
budget, episodes, camera = float(sys.argv[1]), int(sys.argv[2]), sys.argv[3:5]
args = train_ppo.parse_args(["--estimator", "noisy", "--camera-size", *camera, "--eval-episodes", str(episodes),
                             "--no-progress"])
env = train_ppo.make_env("oracle", args)
outcomes = []
class Budget(BaseCallback):
    def _on_step(self):
        outcomes.extend(bool(i["success"]) for d, i in zip(self.locals["dones"], self.locals["infos"]) if d)
        return time.perf_counter() - self.start < budget
model = PPO("MlpPolicy", env, n_steps=args.n_steps, batch_size=args.batch_size, n_epochs=args.epochs,
            learning_rate=args.lr, gamma=0.0, gae_lambda=0.0, seed=args.seed, policy_kwargs={"net_arch": [128, 128]})
callback = Budget()
callback.start = time.perf_counter()
model.learn(total_timesteps=10**8, callback=callback)
seconds = time.perf_counter() - callback.start
result = train_ppo.evaluate_policy(model, "oracle", args)
print(json.dumps({"seconds": seconds, "steps": int(model.num_timesteps), "train_last200": float(np.mean(outcomes[-200:])),
                  "eval_successes": result["successes"], "eval_episodes": result["episodes"]}))
"""


def run(tree: Path, budget: float, episodes: int, camera: list[str]) -> dict:
    out = subprocess.run([sys.executable, "-c", TRAIN, str(budget), str(episodes), *camera], env=tree_env(tree),
                         check=True, capture_output=True, text=True, cwd=tree).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    from ycb_grasp.tools.report import success_interval  # the evaluation's own 95 % Wilson interval

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--baseline-commit", default="5e85d17")
    parser.add_argument("--budget", type=float, default=180.0, help="training seconds per tree")
    parser.add_argument("--eval-episodes", type=int, default=50)
    parser.add_argument("--camera-size", nargs=2, default=["160", "120"], metavar=("W", "H"))
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    load_before = os.getloadavg()
    with worktree(args.baseline_commit) as base:
        trees = {f"commit {args.baseline_commit}": base, "this tree": Path(__file__).resolve().parents[2]}
        results = {name: run(tree, args.budget, args.eval_episodes, args.camera_size) for name, tree in trees.items()}
    names = list(trees)
    rate = {n: r["steps"] / r["seconds"] for n, r in results.items()}
    evals = []
    for n in names:
        k, m = results[n]["eval_successes"], results[n]["eval_episodes"]
        lo, hi = success_interval(k, m)
        evals.append(f"{k}/{m} = {100 * k / m:.0f} % ({100 * lo:.0f}-{100 * hi:.0f})")
    lines = [f"PPO in grasp mode on the oracle (`examples/train_ppo.py`'s env and settings of each tree), "
             f"{args.budget:.0f} s of training each, camera {'x'.join(args.camera_size)}. Machine: {os.cpu_count()}-core "
             f"CPU ({platform.machine()}); load average before {'/'.join(f'{v:.2f}' for v in load_before)}, after "
             f"{'/'.join(f'{v:.2f}' for v in os.getloadavg())}.", "",
             "| measurement | " + " | ".join(names) + " | ratio |", "|---|---:|---:|---:|",
             f"| env steps/s while training | {rate[names[0]]:.2f} | {rate[names[1]]:.2f} | {rate[names[1]] / rate[names[0]]:.2f}x |",
             f"| steps in the budget | {results[names[0]]['steps']} | {results[names[1]]['steps']} | |",
             f"| training success, last 200 episodes | {100 * results[names[0]]['train_last200']:.0f} % | "
             f"{100 * results[names[1]]['train_last200']:.0f} % | |",
             f"| deterministic evaluation (95 % CI) | {evals[0]} | {evals[1]} | |", "",
             f"Command: `python benchmarks/speed/bench_ppo_grasp.py --baseline-commit {args.baseline_commit} --budget {args.budget:.0f}`"]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "ppo_grasp_speed.md").write_text("\n".join(lines) + "\n")
    (args.out / "ppo_grasp_speed.json").write_text(json.dumps(results, indent=2) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
