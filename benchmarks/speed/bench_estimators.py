"""Per-frame latency of the pose estimators on rendered YCBGrasp camera images.

Resets ``--frames`` seeded scenes (640x480 by default) and times each estimator's
``estimate(rgb, K)`` on each camera image (the same call the env times for ``info["estimator_latency"]``).
The YOLOPose estimators use ``--checkpoint`` (default: the shipped one); ``--untrained PRESET``
instead times a randomly initialised network of that preset, which costs the same compute
as a trained one (the number of detections, and so the EPnP work, differs).

    MUJOCO_GL=egl python benchmarks/speed/bench_estimators.py --untrained small --frames 20
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from ycb_grasp.estimators import make_estimator


def untrained_checkpoint(preset: str, folder: Path) -> Path:
    from yolopose import YOLOPose, get_config, save_checkpoint
    from yolopose.data.ycbv import YCBV_CLASS_NAMES

    config = get_config(preset)
    torch.manual_seed(0)
    path = folder / f"untrained_{preset}"
    save_checkpoint(path, YOLOPose(config, YCBV_CLASS_NAMES), config, YCBV_CLASS_NAMES, "untrained")
    return path


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=20)
    p.add_argument("--camera-size", nargs=2, type=int, default=(640, 480), metavar=("W", "H"))
    p.add_argument("--checkpoint", type=Path, default=None)
    p.add_argument("--untrained", default=None, metavar="PRESET", help="time a random-weight network of this preset")
    p.add_argument("--device", default="cpu")
    p.add_argument("--warmup", type=int, default=2, help="untimed calls per estimator first")
    args = p.parse_args()
    import gymnasium as gym

    import ycb_grasp

    env = gym.make(ycb_grasp.ENV_ID, camera_size=tuple(args.camera_size))
    u = env.unwrapped
    with tempfile.TemporaryDirectory() as tmp:
        ckpt = untrained_checkpoint(args.untrained, Path(tmp)) if args.untrained else args.checkpoint
        learned = {"checkpoint": ckpt, "device": args.device}
        estimators = {name: make_estimator(name, **kw) for name, kw in
                      [("oracle", {}), ("noisy", {}), ("yolopose", learned), ("yolopose-epnp", learned)]}
    times = {name: [] for name in estimators}
    counts = {name: [] for name in estimators}
    for est in estimators.values():
        est.bind(env)
    for k in range(args.warmup + args.frames):
        env.reset(seed=k)
        rgb = u.render_camera()
        for name, est in estimators.items():
            start = time.perf_counter()
            out = est.estimate(rgb, u.K)
            if k >= args.warmup:
                times[name].append(1000.0 * (time.perf_counter() - start))
                counts[name].append(len(out))
    env.close()
    rows = [f"| {name} | {np.mean(t):.1f} | {np.median(t):.1f} | {np.percentile(t, 90):.1f} | {np.mean(counts[name]):.1f} |"
            for name, t in times.items()]
    source = f"untrained {args.untrained} preset" if args.untrained else str(args.checkpoint or "shipped checkpoint")
    print(f"{args.frames} frames {args.camera_size[0]}x{args.camera_size[1]}, network: {source}, device {args.device}, "
          f"torch threads {torch.get_num_threads()}, load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    print("| estimator | mean ms/frame | median | p90 | estimates/frame |\n|---|---:|---:|---:|---:|")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
