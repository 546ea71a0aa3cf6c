"""Rendering throughput of ``ycb-grasp render-dataset`` (images/s at 640x480 by default).

Runs the real command line in subprocesses:

1. one process rendering ``--images`` images;
2. ``--shards`` processes (``--shard I/N``) rendering the same images into one folder at once.

Both runs use a fresh folder whose ``models/`` and ``dataset_info.json`` were prepared by a
run of a shard that owns no scene (``--shard S/S+1`` with S = number of scenes), so the timed
runs do not include writing the BOP models (a one-off of ~15 s for all 21 objects). Reported:
the render loop rate of each process (from its summary line: env build excluded), the combined
rate ``images / slowest loop`` of the sharded run, and the end-to-end rate ``images / wall time``
including process start and env build. The load average is printed beside the numbers, since
the machine may be shared. Prints a Markdown table and writes it to
``benchmarks/results/render_throughput.md``.

    python benchmarks/speed/bench_render.py                       # 60 images, 2 shards, fast, png
    python benchmarks/speed/bench_render.py --extra=--masks       # with mask/ and mask_visib/
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import re
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from machine import write_report  # benchmarks/speed/machine.py

RESULTS = Path(__file__).resolve().parents[1] / "results" / "render_throughput.md"
SUMMARY = re.compile(r"rendered (\d+) images .* in ([0-9.]+) s: ([0-9.]+) images/s \(setup ([0-9.]+) s\)")


def command(out: Path, args: argparse.Namespace, shard: str) -> list[str]:
    return [sys.executable, "-m", "ycb_grasp.cli", "render-dataset", "--out", str(out), "--images", str(args.images),
            "--seed", str(args.seed), "--camera-size", *map(str, args.camera_size), "--shard", shard,
            "--no-progress", *shlex.split(args.extra)]


def run(commands: list[list[str]]) -> tuple[float, list[tuple[int, float, float, float]]]:
    """Start the commands at once; (wall seconds, per process (images, loop s, images/s, setup s))."""
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    start = time.perf_counter()
    procs = [subprocess.Popen(c, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env) for c in commands]
    outputs = [p.communicate() for p in procs]
    wall = time.perf_counter() - start
    stats = []
    for p, (stdout, stderr) in zip(procs, outputs):
        match = SUMMARY.search(stdout)
        if p.returncode != 0 or match is None:
            raise SystemExit(f"render-dataset failed ({p.returncode}):\n{stdout}\n{stderr}")
        stats.append((int(match.group(1)), float(match.group(2)), float(match.group(3)), float(match.group(4))))
    return wall, stats


def prepared_folder(root: Path, name: str, args: argparse.Namespace) -> Path:
    """A dataset folder with models/ and dataset_info.json written (by a shard without scenes)."""
    out = root / name
    scenes = math.ceil(args.images / args.images_per_scene)
    run([command(out, args, f"{scenes}/{scenes + 1}")])
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--images", type=int, default=60)
    parser.add_argument("--shards", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--camera-size", type=int, nargs=2, default=(640, 480), metavar=("W", "H"))
    parser.add_argument("--images-per-scene", type=int, default=1)
    parser.add_argument("--extra", default="", help="more render-dataset arguments, e.g. '--masks --format jpg'")
    args = parser.parse_args()
    args.extra = f"--images-per-scene {args.images_per_scene} {args.extra}"

    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_render_") as tmp:
        root = Path(tmp)
        single = prepared_folder(root, "single", args)
        load0 = os.getloadavg()
        wall, stats = run([command(single, args, "0/1")])
        load1 = os.getloadavg()
        n, loop_s, rate, setup = stats[0]
        rows.append(("1 process", n, f"{rate:.2f}", f"{n / wall:.2f}", f"{setup:.1f}", load0, load1))

        sharded = prepared_folder(root, "sharded", args)
        load0 = os.getloadavg()
        wall, stats = run([command(sharded, args, f"{i}/{args.shards}") for i in range(args.shards)])
        load1 = os.getloadavg()
        n = sum(s[0] for s in stats)
        per = " + ".join(f"{s[2]:.2f}" for s in stats)
        rows.append((f"{args.shards} processes (--shard)", n, f"{n / max(s[1] for s in stats):.2f} ({per})",
                     f"{n / wall:.2f}", "/".join(f"{s[3]:.1f}" for s in stats), load0, load1))

    w, h = args.camera_size
    lines = [f"Rendering throughput, `ycb-grasp render-dataset` at {w}x{h}, {args.images} images, seed {args.seed}, "
             f"extra args `{args.extra.strip()}`; {os.cpu_count()}-core CPU ({platform.processor() or platform.machine()}), "
             "no GPU, MuJoCo EGL (Mesa llvmpipe).", "",
             "| run | images | render loop images/s | end-to-end images/s | env build s | load avg before -> after (1/5/15 min) |",
             "|---|---|---|---|---|---|"]
    for name, n, rate, e2e, setup, l0, l1 in rows:
        lines.append(f"| {name} | {n} | {rate} | {e2e} | {setup} | "
                     f"{l0[0]:.2f}/{l0[1]:.2f}/{l0[2]:.2f} -> {l1[0]:.2f}/{l1[1]:.2f}/{l1[2]:.2f} |")
    lines += ["", f"Command: `python benchmarks/speed/bench_render.py {' '.join(shlex.quote(a) for a in sys.argv[1:])}`"]
    text = "\n".join(lines) + "\n"
    write_report(RESULTS, text)


if __name__ == "__main__":
    main()
