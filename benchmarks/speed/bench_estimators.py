"""Per-frame latency of the pose estimators on rendered YCBGrasp camera images.

Resets ``--frames`` seeded scenes (640x480 by default) and times each estimator's
``estimate(rgb, K)`` on each camera image (the same call the env times for ``info["estimator_latency"]``),
each estimator on all frames in turn after an untimed pass (its per-object caches filled). The YOLOPose estimators use ``--checkpoint``
(default: the shipped one), once per ``--runtimes`` entry (torch eager, OpenVINO; precision auto);
``--untrained PRESET`` instead times a randomly initialised network of that preset, which costs
the same compute as a trained one (the number of detections, and so the EPnP work, differs).
``--batch-sizes B ...`` also times ``estimate_batch`` (one network call for B frames, as for a
vector env's cameras) of each YOLOPose estimator on the same frames in groups of B: its rows give
ms per frame (a group's time / B) and frames/s, and their ratio to the same groups estimated one
by one right before each batch.
Writes ``benchmarks/results/estimator_latency.md``.

    MUJOCO_GL=egl python benchmarks/speed/bench_estimators.py --frames 40
    MUJOCO_GL=egl python benchmarks/speed/bench_estimators.py --frames 40 --batch-sizes 2 4 8 --runtimes openvino \
        --out benchmarks/results/estimator_batch.md
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from ycb_grasp.choices import CAMERA_WH
from ycb_grasp.estimators import make_estimator

from machine import cpu_name, write_report  # benchmarks/speed/machine.py

RESULTS = Path(__file__).resolve().parents[1] / "results" / "estimator_latency.md"


def untrained_checkpoint(preset: str, folder: Path) -> Path:
    from yolopose import YOLOPose, get_config, save_checkpoint
    from ycbv import CLASS_NAMES as YCBV_CLASS_NAMES

    config = get_config(preset)
    torch.manual_seed(0)
    path = folder / f"untrained_{preset}"
    save_checkpoint(path, YOLOPose(config, YCBV_CLASS_NAMES), config, YCBV_CLASS_NAMES, "untrained")
    return path


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=20)
    p.add_argument("--camera-size", nargs=2, type=int, default=CAMERA_WH, metavar=("W", "H"))
    p.add_argument("--checkpoint", type=Path, default=None)
    p.add_argument("--untrained", default=None, metavar="PRESET", help="time a random-weight network of this preset")
    p.add_argument("--device", default="cpu")
    p.add_argument("--warmup", type=int, default=1, help="untimed passes over the frames per estimator first")
    p.add_argument("--runtimes", nargs="+", default=["torch", "openvino"], choices=["torch", "openvino"])
    p.add_argument("--batch-sizes", type=int, nargs="*", default=[], metavar="B",
                   help="also time estimate_batch of the YOLOPose estimators in groups of B frames")
    p.add_argument("--out", type=Path, default=RESULTS)
    args = p.parse_args()
    import gymnasium as gym
    load_before = os.getloadavg()[0]

    import ycb_grasp

    env = gym.make(ycb_grasp.ENV_ID, camera_size=tuple(args.camera_size))
    u = env.unwrapped
    with tempfile.TemporaryDirectory() as tmp:
        ckpt = untrained_checkpoint(args.untrained, Path(tmp)) if args.untrained else args.checkpoint
        estimators = {"oracle": make_estimator("oracle"), "noisy": make_estimator("noisy")}
        for runtime in args.runtimes:
            learned = {"checkpoint": ckpt, "device": args.device, "runtime": runtime}
            for name in ("yolopose", "yolopose-epnp"):
                estimators[f"{name} ({runtime})"] = make_estimator(name, **learned)
    times = {name: [] for name in estimators}
    paired: dict[str, list[float]] = {}  # batch rows: ms per frame of the same groups one by one, timed beside them
    counts = {name: [] for name in estimators}

    def timed(name: str, rgb: np.ndarray) -> None:
        start = time.perf_counter()
        out = estimators[name].estimate(rgb, u.K)
        times[name].append(1000.0 * (time.perf_counter() - start))
        counts[name].append(len(out))

    for est in estimators.values():
        est.bind(env)
    state_based = ("oracle", "noisy")  # they read the scene's state: timed right after each reset
    frames = []
    for k in range(args.frames):
        env.reset(seed=k)
        frames.append(u.render_camera())
        for name in state_based:
            timed(name, frames[-1])
    for name, est in estimators.items():  # the image-based ones one at a time, as in a run
        if name in state_based:
            continue
        for _ in range(args.warmup):  # untimed passes: per-object caches (model hulls) filled
            for rgb in frames:
                est.estimate(rgb, u.K)
        for rgb in frames:
            timed(name, rgb)
        for B in args.batch_sizes:  # one network call per group of B frames; ms per frame = group time / B
            key = f"{name}, batch {B}"
            times[key], counts[key], paired[key] = [], [], []
            groups = [frames[i:i + B] for i in range(0, len(frames) - B + 1, B)]
            est.estimate_batch(groups[0], u.K)  # untimed: this batch size's graph compiled
            for group in groups:  # each group one by one, then batched: the ratio holds if the machine drifts
                start = time.perf_counter()
                for rgb in group:
                    est.estimate(rgb, u.K)
                paired[key].append(1000.0 * (time.perf_counter() - start) / B)
                start = time.perf_counter()
                out = est.estimate_batch(group, u.K)
                times[key] += [1000.0 * (time.perf_counter() - start) / B] * B
                counts[key] += [len(o) for o in out]
    env.close()
    rows = [f"| {name} | {np.mean(t):.1f} | {np.median(t):.1f} | {np.percentile(t, 90):.1f} | {np.mean(counts[name]):.1f} "
            f"| {1000.0 / np.mean(t):.0f} | {np.mean(paired.get(name, t)) / np.mean(t):.2f} |"
            for name, t in times.items()]
    source = f"untrained {args.untrained} preset" if args.untrained else str(args.checkpoint or "shipped checkpoint")
    lines = ["| estimator | mean ms/frame | median | p90 | estimates/frame | frames/s | x one by one |",
             "|---|---:|---:|---:|---:|---:|---:|", *rows, "",
             f"{args.frames} rendered frames {args.camera_size[0]}x{args.camera_size[1]} (seeds 0..{args.frames - 1}), each estimator "
             f"timed on all of them after {args.warmup} untimed pass(es), "
             f"network: {source}, device {args.device}, torch threads {torch.get_num_threads()} (OpenVINO: the same), "
             f"OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY')}; {cpu_name()}, {os.cpu_count()} CPUs, torch {torch.__version__}; "
             f"1-min load average {load_before:.1f} before, {os.getloadavg()[0]:.1f} after.",
             f"Command: `MUJOCO_GL=egl python benchmarks/speed/bench_estimators.py {' '.join(sys.argv[1:])}`"]
    write_report(args.out, "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
