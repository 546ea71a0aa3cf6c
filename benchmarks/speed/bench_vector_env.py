"""When vectorising pays: env steps/s of one env, SyncVectorEnv x N and AsyncVectorEnv x N (spawn), one run.

Each configuration steps ``--steps`` seeded random actions per sub-env (grasp mode by default: every
step is a grasp plus the reset that follows it; ``--control-mode ee_delta`` for 0.1 s steps); a
finished episode is reset within the step that ends it (``AutoresetMode.SAME_STEP``, as SB3). Construction is not
timed. AsyncVectorEnv pays off when a step costs much more than the inter-process round trip and
there are idle cores; on a 2-core machine that is shared it may not. Writes ``<out>/vector_env_speed_<control>_<obs>.md``.

    python benchmarks/speed/bench_vector_env.py --envs 2 --steps 60
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import ycb_grasp

RESULTS = Path(__file__).resolve().parents[1] / "results"


def make(control_mode: str, obs_mode: str):
    return lambda: gym.make(ycb_grasp.ENV_ID, control_mode=control_mode, obs_mode=obs_mode, flat_slots=True)


def steps_per_s(env, steps: int, n: int, seed: int, vector: bool) -> float:
    """Env steps per second; a finished episode is reset within its step, as SB3's VecEnvs do."""
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    low, high = env.action_space.low, env.action_space.high
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(rng.uniform(low, high).astype(np.float32))
        if not vector and (terminated or truncated):
            env.reset()
    return steps * n / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--envs", type=int, default=2)
    parser.add_argument("--steps", type=int, default=60, help="steps per sub-env")
    parser.add_argument("--control-mode", default="grasp", choices=("grasp", "ee_delta"))
    parser.add_argument("--obs-mode", default="state", choices=("state", "rgb"))
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    fn = make(args.control_mode, args.obs_mode)
    load = os.getloadavg()
    rows = []
    single = fn()
    rows.append(("one env", steps_per_s(single, args.steps, 1, 0, vector=False)))
    single.close()
    same_step = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}  # reset inside the finishing step
    for name, cls, kw in (("SyncVectorEnv", gym.vector.SyncVectorEnv, same_step),
                          ("AsyncVectorEnv (spawn)", gym.vector.AsyncVectorEnv, {"context": "spawn", **same_step})):
        venv = cls([fn for _ in range(args.envs)], **kw)
        rows.append((f"{name} x {args.envs}", steps_per_s(venv, args.steps, args.envs, 0, vector=True)))
        venv.close()
    lines = [f"Env steps/s (all sub-envs together), {args.control_mode} control, {args.obs_mode} obs, random actions, "
             f"{args.steps} steps per sub-env. Machine: {os.cpu_count()}-core CPU ({platform.machine()}); load average "
             f"before {'/'.join(f'{v:.2f}' for v in load)}, after {'/'.join(f'{v:.2f}' for v in os.getloadavg())}.", "",
             "| configuration | env steps/s | x one env |", "|---|---:|---:|"]
    lines += [f"| {name} | {rate:.1f} | {rate / rows[0][1]:.2f} |" for name, rate in rows]
    lines += ["", f"Command: `python benchmarks/speed/bench_vector_env.py --envs {args.envs} --steps {args.steps} "
              f"--control-mode {args.control_mode} --obs-mode {args.obs_mode}`"]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / f"vector_env_speed_{args.control_mode}_{args.obs_mode}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
