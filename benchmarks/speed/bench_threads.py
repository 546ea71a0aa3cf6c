"""Estimator latency per 640x480 frame, alone and beside a competing process, per OpenMP wait policy.

On a 2-core machine the estimator shares the cores with MuJoCo (same process) and with other
processes (evaluation workers). OpenMP threads that spin (``OMP_WAIT_POLICY=ACTIVE``, libgomp's
behaviour for a while after each parallel region) then fight the other work. For each wait
runtime x policy x thread count, a fresh process (the policy is read when OpenMP loads) times
:func:`yolopose.models.inference.predict` (precision auto: bf16 where native) on one frame, first
alone, then while a second process keeps one core busy. Runtimes: torch eager (OpenMP threads,
so each wait policy) and OpenVINO (its own TBB threads, unpinned; the OpenMP policy only touches
the few torch ops of the decoding). Writes ``benchmarks/results/thread_latency.md``.

    python benchmarks/speed/bench_threads.py --checkpoint assets/checkpoints/yolopose_cpu
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from machine import write_report  # benchmarks/speed/machine.py

RESULTS = Path(__file__).resolve().parents[1] / "results" / "thread_latency.md"

CHILD = r"""
import json, statistics, sys, time
import numpy as np, torch
from yolopose import YOLOPose, get_config
from yolopose.engine.checkpoint import load
from yolopose.engine.runtime import build_runtime
from yolopose.models.inference import predict
ckpt, threads, repeats, runtime = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
torch.set_num_threads(threads)
model = build_runtime(load(ckpt).model if ckpt != "-" else YOLOPose(get_config("cpu")).eval(), runtime)
frame = np.random.default_rng(0).integers(0, 256, (480, 640, 3), dtype=np.uint8)
K = np.array([[1066.8, 0, 312.99], [0, 1067.5, 241.31], [0, 0, 1.0]])
for _ in range(3):
    predict(model, frame, K)
times = []
for _ in range(repeats):
    t = time.perf_counter(); predict(model, frame, K); times.append(time.perf_counter() - t)
    time.sleep(0.02)  # a gap between frames, as in the loop (the simulator runs in between)
print(json.dumps({"median_ms": 1000 * statistics.median(times), "p90_ms": 1000 * sorted(times)[int(0.9 * len(times))]}))
"""
BURN = "import time\nend = time.time() + 600\nwhile time.time() < end:\n    pass\n"


def run_child(checkpoint: str, threads: int, repeats: int, policy: str, runtime: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    if policy != "default":  # "default": unset, libgomp's spin-then-sleep
        env["OMP_WAIT_POLICY"] = policy
    out = subprocess.run([sys.executable, "-c", CHILD, checkpoint, str(threads), str(repeats), runtime], env=env,
                         capture_output=True, text=True, check=True, timeout=900).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--checkpoint", default="-", help="checkpoint to time (default: an untrained cpu-preset model)")
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--policies", nargs="+", default=["ACTIVE", "default", "PASSIVE"],
                        help="OMP_WAIT_POLICY values; 'default' leaves it unset (libgomp spins briefly, then sleeps)")
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--runtimes", nargs="+", default=["torch", "openvino"], choices=["torch", "openvino"])
    args = parser.parse_args()
    settings = [(runtime, policy, threads) for runtime in args.runtimes
                for policy in (args.policies if runtime == "torch" else args.policies[-1:]) for threads in args.threads]
    rows = []
    for runtime, policy, threads in settings:
        alone = run_child(args.checkpoint, threads, args.repeats, policy, runtime)
        burner = subprocess.Popen([sys.executable, "-c", BURN])
        try:
            time.sleep(0.5)
            loaded = run_child(args.checkpoint, threads, args.repeats, policy, runtime)
        finally:
            burner.kill()
            burner.wait()
        rows.append((runtime, policy, threads, alone, loaded))
        print(rows[-1], flush=True)
    lines = ["| runtime | OMP_WAIT_POLICY | threads | alone: median (p90) ms | one core busy elsewhere: median (p90) ms "
             "| slow-down |", "|---|---|---:|---:|---:|---:|"]
    for runtime, policy, threads, a, b in rows:
        lines.append(f"| {runtime} | {policy} | {threads} | {a['median_ms']:.1f} ({a['p90_ms']:.1f}) | {b['median_ms']:.1f} "
                     f"({b['p90_ms']:.1f}) | {b['median_ms'] / a['median_ms']:.1f}x |")
    lines += ["", f"`predict()` on one 640x480 frame (precision auto), {args.repeats} frames 20 ms apart after 3 "
              f"warm-up frames, each setting in a fresh process; checkpoint {args.checkpoint}. The competing process "
              "is a Python busy loop on one core.", f"Command: `python benchmarks/speed/bench_threads.py {' '.join(sys.argv[1:])}`"]
    text = "\n".join(lines) + "\n"
    write_report(RESULTS, text)


if __name__ == "__main__":
    main()
