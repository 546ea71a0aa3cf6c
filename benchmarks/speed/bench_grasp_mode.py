"""Grasp-mode speed and outcomes of this tree against a baseline commit, in one run.

RL in ``control_mode="grasp"`` pays one reset plus one grasp primitive per env step (every
episode is one step). Two measurements, each made for the baseline commit (checked out into
a temporary git worktree and imported from there) and for this tree:

* **random actions** (what a fresh RL policy sends): ``gym.make(..., control_mode="grasp",
  obs_mode="state")``, episode i = ``reset(seed=S+i)`` + one seeded uniform action. The trees
  alternate in ``--rounds`` chunks so that a change of machine load hits both alike.
  Steps/s counts env steps including their resets (what SB3's rollout sees).
* **scripted grasps on ground truth**: ``ycb-grasp evaluate --estimator oracle --control-mode
  grasp --episodes N`` (the scripted planner's grasp as the one action): success (95 % Wilson
  interval) and episodes/s. Same seeds, same targets in both trees.

Writes ``<out>/grasp_mode_speed.md`` and ``.json``.

    python benchmarks/speed/bench_grasp_mode.py --baseline-commit 5e85d17 --random-steps 120 --episodes 210
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
RESULTS = REPO / "benchmarks" / "results"

RANDOM_ACTIONS = r"""
import json, sys, time
import gymnasium as gym, numpy as np
import ycb_grasp
n, seed = int(sys.argv[1]), int(sys.argv[2])
env = gym.make(ycb_grasp.ENV_ID, control_mode="grasp", obs_mode="state")
env.reset(seed=10**6)  # warm-up: collision cache, first compile
env.step(env.action_space.sample())
rng = np.random.default_rng(seed)
successes, start = 0, time.perf_counter()
for i in range(n):
    env.reset(seed=seed + i)
    successes += bool(env.step(rng.uniform(-1, 1, 4).astype(np.float32))[4]["success"])
print(json.dumps({"seconds": time.perf_counter() - start, "steps": n, "successes": successes}))
"""


@contextmanager
def worktree(commit: str):
    """A temporary checkout of ``commit`` (removed afterwards)."""
    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / "baseline"
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", str(tree), commit],
                       check=True, capture_output=True)
        try:
            yield tree
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(tree)], capture_output=True)


def tree_env(tree: Path) -> dict[str, str]:
    """Environment that imports ``ycb_grasp`` and ``yolopose`` from ``tree``."""
    return {**os.environ, "PYTHONPATH": f"{tree}{os.pathsep}{tree / 'envs'}", "OMP_WAIT_POLICY": "PASSIVE"}


def random_chunk(tree: Path, steps: int, seed: int) -> dict:
    out = subprocess.run([sys.executable, "-c", RANDOM_ACTIONS, str(steps), str(seed)], env=tree_env(tree),
                         check=True, capture_output=True, text=True, cwd=tree).stdout
    return json.loads(out.strip().splitlines()[-1])


def scripted(tree: Path, episodes: int, out: Path) -> dict:
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "ycb_grasp.cli", "evaluate", "--estimator", "oracle", "--control-mode", "grasp",
                    "--episodes", str(episodes), "--workers", "1", "--out", str(out), "--no-progress"],
                   env=tree_env(tree), check=True, capture_output=True, text=True, cwd=tree)
    seconds = time.perf_counter() - start
    records = [json.loads(line) for line in (out / "oracle" / "episodes.jsonl").read_text().splitlines()]
    return {"seconds": seconds, "episodes": len(records), "successes": sum(bool(r["success"]) for r in records),
            "success_by_seed": {r["seed"]: bool(r["success"]) for r in records}}


def main() -> None:
    from ycb_grasp.tools.report import success_interval  # the evaluation's own 95 % Wilson interval

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--baseline-commit", default="5e85d17")
    parser.add_argument("--random-steps", type=int, default=120, help="random-action env steps per tree")
    parser.add_argument("--rounds", type=int, default=3, help="alternating chunks the random steps are split into")
    parser.add_argument("--episodes", type=int, default=210, help="scripted ground-truth episodes per tree")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    load_start = os.getloadavg()
    with worktree(args.baseline_commit) as base, tempfile.TemporaryDirectory() as tmp:
        trees = {f"commit {args.baseline_commit}": base, "this tree": REPO}
        random = {name: {"seconds": 0.0, "steps": 0, "successes": 0} for name in trees}
        per_round = math.ceil(args.random_steps / args.rounds)
        for r in range(args.rounds):
            for name, tree in trees.items():
                chunk = random_chunk(tree, per_round, args.seed + r * per_round)
                for k in random[name]:
                    random[name][k] += chunk[k]
        script = {name: scripted(tree, args.episodes, Path(tmp) / name.replace(" ", "_")) for name, tree in trees.items()}
    base_name, ours = list(trees)
    rate = {n: random[n]["steps"] / random[n]["seconds"] for n in trees}
    script_rate = {n: script[n]["episodes"] / script[n]["seconds"] for n in trees}
    flips = sum(script[base_name]["success_by_seed"][s] != script[ours]["success_by_seed"].get(s)
                for s in script[base_name]["success_by_seed"])
    lines = [f"Grasp-mode speed, this tree vs commit {args.baseline_commit}, one run. Machine: {os.cpu_count()}-core CPU "
             f"({platform.machine()}), MUJOCO_GL={os.environ.get('MUJOCO_GL', '')}. Load average before: "
             f"{'/'.join(f'{v:.2f}' for v in load_start)}, after: {'/'.join(f'{v:.2f}' for v in os.getloadavg())}.",
             "", "| measurement | " + " | ".join(trees) + " | ratio |", "|---|---:|---:|---:|",
             f"| random actions: env steps/s (reset + 1 grasp each, {args.random_steps} steps, {args.rounds} alternating "
             f"rounds) | {rate[base_name]:.2f} | {rate[ours]:.2f} | {rate[ours] / rate[base_name]:.2f}x |",
             f"| scripted on ground truth: episodes/s ({args.episodes} episodes) | {script_rate[base_name]:.2f} | "
             f"{script_rate[ours]:.2f} | {script_rate[ours] / script_rate[base_name]:.2f}x |"]
    cells = []
    for name in trees:
        k, n = script[name]["successes"], script[name]["episodes"]
        lo, hi = success_interval(k, n)
        cells.append(f"{k}/{n} = {100 * k / n:.1f} % ({100 * lo:.1f}-{100 * hi:.1f})")
    lines.append(f"| scripted on ground truth: success (95 % CI) | {cells[0]} | {cells[1]} | {flips} episodes differ |")
    lines.append(f"| random actions: successes | {random[base_name]['successes']}/{random[base_name]['steps']} | "
                 f"{random[ours]['successes']}/{random[ours]['steps']} | |")
    lines += ["", f"Command: `python benchmarks/speed/bench_grasp_mode.py --baseline-commit {args.baseline_commit} "
              f"--random-steps {args.random_steps} --rounds {args.rounds} --episodes {args.episodes}`"]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "grasp_mode_speed.md").write_text("\n".join(lines) + "\n")
    for s in script.values():
        s.pop("success_by_seed")
    (args.out / "grasp_mode_speed.json").write_text(json.dumps({"random": random, "scripted": script, "flips": flips,
                                                                "baseline": args.baseline_commit}, indent=2) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
