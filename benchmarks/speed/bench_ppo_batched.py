"""PPO in grasp mode with the yolopose estimator in the loop: env steps/s of training, the batched vector env
against SubprocVecEnv, paired in one run.

Every configuration trains ``examples/train_ppo.py``'s policy on its env (``make_env``: the target-centric
grasp wrapper over ``obs_mode="pose"``, ``control_mode="grasp"``, the shipped yolopose checkpoint, the
script's PPO settings) with ``--envs`` workers, in a fresh process of its own, for ``--budget`` seconds
of training after ``--warmup`` env steps (the first batch sizes compiled, the meshes read); the rounds
alternate the configurations, so a change of the host's load falls on all of them alike. Configurations:

* ``subproc``: ``SubprocVecEnv(start_method="spawn")``, an estimator in every worker (the script's
  ``--envs N``);
* ``batched``: :class:`ycb_grasp.vector.BatchedEstimateVecEnv`, one estimator in the training process
  (``--envs N --batched-estimates``), every worker's frame in one call per round (``batch="all"``);
* ``batched-ready``: the same with ``batch="ready"`` (the frames that have arrived whenever the
  estimator is free);
* a ``@WxH`` suffix renders the camera at W x H instead of ``--camera-size`` (e.g. ``batched@320x240``,
  the network's input size).

For the batched env the step time is split into the wait for the workers (physics, rendering,
observation, pipes), the batch estimate and the rest (PPO: policy forward, rollout buffer, updates).
``--profile-frames N`` adds a profile of one plain env (yolopose in it) at 640x480 and 320x240 on the
same N seeded episodes: the grasp's physics, the reset's render, estimate and the rest, and the
target's detection and ADD-S at each size (the network reads 320x240 either way). Writes
``<out>/ppo_batched_speed.md`` / ``.json``.

    python benchmarks/speed/bench_ppo_batched.py --configs subproc batched batched@320x240 --rounds 2 --budget 60
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from machine import cpu_name, write_report

REPO = Path(__file__).resolve().parents[2]
RESULTS = REPO / "benchmarks" / "results"

TRAIN = r"""
import json, sys, time
sys.path.insert(0, "examples")
import numpy as np
import train_ppo
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback

config, envs, budget, warmup, W, H = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4]), sys.argv[5], sys.argv[6]
batched = config.startswith("batched")
args = train_ppo.parse_args(["--estimator", "yolopose", "--camera-size", W, H, "--envs", str(envs), "--no-progress"]
                            + (["--batched-estimates"] if batched else []))
if batched:
    import functools
    from ycb_grasp.vector import BatchedEstimateVecEnv
    venv = BatchedEstimateVecEnv([functools.partial(train_ppo.make_env, args=args)] * envs, "yolopose",
                                 batch="ready" if config.partition("@")[0] == "batched-ready" else "all")
else:
    from stable_baselines3.common.vec_env import SubprocVecEnv
    venv = SubprocVecEnv([train_ppo._env_factory("yolopose", args)] * envs, start_method="spawn")

class Budget(BaseCallback):
    start = None
    def _on_step(self):
        if self.start is None and self.num_timesteps >= warmup:
            self.start, self.steps0 = time.perf_counter(), self.num_timesteps
            self.times0 = dict(vars(venv.estimate_times)) if batched else None
            self.load0 = __import__("os").getloadavg()
        return self.start is None or time.perf_counter() - self.start < budget

model = PPO("MlpPolicy", venv, n_steps=args.n_steps, batch_size=args.batch_size, n_epochs=args.epochs,
            learning_rate=args.lr, gamma=0.0, gae_lambda=0.0, seed=args.seed, policy_kwargs={"net_arch": [128, 128]})
cb = Budget()
model.learn(total_timesteps=10**8, callback=cb)
seconds, steps = time.perf_counter() - cb.start, model.num_timesteps - cb.steps0
out = {"config": config, "seconds": seconds, "steps": steps, "load_before": cb.load0, "load_after": __import__("os").getloadavg()}
if batched:
    t = {k: v - cb.times0[k] for k, v in vars(venv.estimate_times).items()}
    out.update(estimate_s=t["seconds"], wait_s=t["wait_seconds"], calls=t["calls"], frames=t["frames"])
venv.close()
print(json.dumps(out))
"""


PROFILE = r"""
import json, sys, time
sys.path.insert(0, "examples")
import numpy as np
import train_ppo

frames, W, H = int(sys.argv[1]), sys.argv[2], sys.argv[3]
args = train_ppo.parse_args(["--estimator", "yolopose", "--camera-size", W, H, "--no-progress"])
env = train_ppo.make_env("yolopose", args)
u = env.unwrapped
clock = {"render": 0.0}
render = u.world.render_camera
def timed_render():
    start = time.perf_counter()
    try:
        return render()
    finally:
        clock["render"] += time.perf_counter() - start
u.world.render_camera = timed_render
rng = np.random.default_rng(0)
rows = []
for i in range(frames + 2):  # the first two untimed (batch-size compile, meshes read)
    clock["render"] = 0.0
    start = time.perf_counter()
    env.reset(seed=i)
    reset_s = time.perf_counter() - start
    render_s, estimate_s = clock["render"], u.estimator_latency
    start = time.perf_counter()
    env.step(rng.uniform(-1, 1, 4).astype(np.float32))
    rows.append({"reset_s": reset_s, "render_s": render_s, "estimate_s": estimate_s, "step_s": time.perf_counter() - start,
                 "detected": bool(u.perception.info["target_detected"]), "add_s": float(u.perception.info["target_add_s"])})
env.close()
print(json.dumps(rows[2:]))
"""


def profile(frames: int, size: list[str]) -> list[dict]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO / "envs"), str(REPO)])}
    proc = subprocess.run([sys.executable, "-c", PROFILE, str(frames), *size], env=env, cwd=REPO,
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"profile {size} failed:\n{proc.stderr[-4000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def profile_table(frames: int, sizes: list[list[str]]) -> list[str]:
    """One plain env per camera size, the same seeds: ms per episode of each part, and the target's estimate."""
    import statistics

    lines = [f"One plain env with yolopose in it (the script's env, one process), {frames} seeded episodes per camera "
             "size, the same seeds: median ms of each part of a grasp-mode env step (the grasp, then the reset "
             "that starts the next episode: spawn and settle, render, estimate), and the target's estimate.", "",
             "| camera | grasp (physics) | reset | of which render | of which estimate | rest of the reset (spawn, settle, "
             "obs) | target detected | median ADD-S of the detected (mm) |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for size in sizes:
        rows = profile(frames, size)
        med = {k: 1000 * statistics.median(r[k] for r in rows) for k in ("step_s", "reset_s", "render_s", "estimate_s")}
        rest = 1000 * statistics.median(r["reset_s"] - r["render_s"] - r["estimate_s"] for r in rows)
        found = [r["add_s"] for r in rows if r["detected"]]
        lines.append(f"| {'x'.join(size)} | {med['step_s']:.1f} | {med['reset_s']:.1f} | {med['render_s']:.1f} | "
                     f"{med['estimate_s']:.1f} | {rest:.1f} | {len(found)}/{len(rows)} | "
                     f"{1000 * statistics.median(found) if found else float('nan'):.1f} |")
    return lines


def parse_config(name: str, camera: list[str]) -> tuple[str, list[str]]:
    kind, _, size = name.partition("@")
    if kind not in ("subproc", "batched", "batched-ready"):
        raise SystemExit(f"unknown configuration {name!r}: subproc, batched or batched-ready, optionally @WxH")
    return kind, (size.split("x") if size else camera)


def run(name: str, envs: int, budget: float, warmup: int, camera: list[str]) -> dict:
    _, (w, h) = parse_config(name, camera)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO / "envs"), str(REPO)])}
    proc = subprocess.run([sys.executable, "-c", TRAIN, name, str(envs), str(budget), str(warmup), w, h],
                          env=env, cwd=REPO, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"{name} failed:\n{proc.stderr[-4000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--configs", nargs="+", default=["subproc", "batched", "batched@320x240"])
    parser.add_argument("--envs", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=2, help="0: only the --profile-frames table")
    parser.add_argument("--budget", type=float, default=60.0, help="timed training seconds per run")
    parser.add_argument("--warmup", type=int, default=64, help="env steps before the clock starts")
    parser.add_argument("--camera-size", nargs=2, default=["640", "480"], metavar=("W", "H"),
                        help="camera of the configurations without @WxH (default: train_ppo.py's 640 480)")
    parser.add_argument("--profile-frames", type=int, default=0,
                        help="also profile a plain env's step at 640x480 and 320x240 on this many seeded episodes")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    for name in args.configs:
        parse_config(name, args.camera_size)
    started = time.strftime("%Y-%m-%d %H:%M")
    runs = []
    for r in range(args.rounds):
        for name in args.configs:
            result = run(name, args.envs, args.budget, args.warmup, args.camera_size)
            result["round"] = r
            runs.append(result)
            print(json.dumps(result), flush=True)
    rate = {n: [x["steps"] / x["seconds"] for x in runs if x["config"] == n] for n in args.configs}
    base = args.configs[0]
    lines = [f"PPO in grasp mode with the shipped yolopose checkpoint in the loop (`examples/train_ppo.py`'s env and "
             f"PPO settings), {args.envs} envs, {args.budget:.0f} s of training per run after {args.warmup} warm-up "
             f"env steps, {args.rounds} rounds alternating the configurations ({started}). Camera "
             f"{'x'.join(args.camera_size)} unless the name says. Machine: {cpu_name()}, {os.cpu_count()} CPUs, no GPU.",
             "", "| configuration | env steps/s per round | mean | x " + base + " (paired per round) | 1-min load during |",
             "|---|---|---:|---:|---|"]
    for n in args.configs if runs else []:
        ratios = [a / b for a, b in zip(rate[n], rate[base])]
        loads = [f"{x['load_before'][0]:.1f}-{x['load_after'][0]:.1f}" for x in runs if x["config"] == n]
        lines.append(f"| {n} | {' / '.join(f'{v:.1f}' for v in rate[n])} | {sum(rate[n]) / len(rate[n]):.1f} | "
                     f"{' / '.join(f'{v:.2f}' for v in ratios)} | {' / '.join(loads)} |")
    batched = [x for x in runs if "estimate_s" in x]
    if batched:
        lines += ["", "Where a batched step's time goes (ms per vector step of " + str(args.envs) + " env steps, mean over rounds):", "",
                  "| configuration | vector step | waiting for the workers (physics, render, obs, pipes) | batch estimate "
                  "| rest (PPO) | frames per batch call |", "|---|---:|---:|---:|---:|---:|"]
        for n in args.configs:
            xs = [x for x in batched if x["config"] == n]
            if not xs:
                continue
            vsteps = sum(x["steps"] for x in xs) / args.envs
            total, wait, est = (1000 * sum(x[k] for x in xs) / vsteps for k in ("seconds", "wait_s", "estimate_s"))
            lines.append(f"| {n} | {total:.1f} | {wait:.1f} | {est:.1f} | {total - wait - est:.1f} | "
                         f"{sum(x['frames'] for x in xs) / max(1, sum(x['calls'] for x in xs)):.2f} |")
    if args.profile_frames:
        load = os.getloadavg()[0]
        lines += ["", *profile_table(args.profile_frames, [["640", "480"], ["320", "240"]]),
                  "", f"1-min load average {load:.1f} before the profile, {os.getloadavg()[0]:.1f} after."]
    lines += ["", f"Command: `MUJOCO_GL=egl python benchmarks/speed/bench_ppo_batched.py --configs {' '.join(args.configs)} "
              f"--envs {args.envs} --rounds {args.rounds} --budget {args.budget:g} --warmup {args.warmup}"
              + (f" --profile-frames {args.profile_frames}" if args.profile_frames else "") + "`"]
    write_report(args.out / "ppo_batched_speed.md", "\n".join(lines) + "\n")
    (args.out / "ppo_batched_speed.json").write_text(json.dumps(runs, indent=2) + "\n")


if __name__ == "__main__":
    main()
