"""Training throughput of YOLOPose (images/s) on this machine, with the real training step.

Runs :class:`yolopose.train.Trainer` (the loop of ``yolopose train``: DataLoader with workers and
photometric augmentation, forward, Hungarian loss, backward, clipping, AdamW) for ``--warmup``
untimed and ``--iters`` timed iterations and reports images per second (from the mean and from
the fastest iteration, the better estimate on a machine shared with other jobs), and how much
of an iteration went to waiting for data and to the optimisation step. The CPU seconds per image of
the training process (``time.process_time``, all its threads, DataLoader workers excluded)
depend much less on other jobs than wall time does. Writes a Markdown table
to ``benchmarks/results/train_throughput.md`` with the load average before and after.

    python benchmarks/bench_train.py --data data/ycbv_synth/train_synt --config small --batch 8
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import torch

from yolopose.cli import load_config
from yolopose.distributed import init_world
from yolopose.train import Trainer, TrainOptions

RESULTS = Path(__file__).resolve().parent / "results" / "train_throughput.md"


def cpu_name() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines() if Path("/proc/cpuinfo").is_file() else []:
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown CPU"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", type=Path, nargs="+", required=True, help="BOP split folders")
    parser.add_argument("--config", default="small")
    parser.add_argument("--set", dest="overrides", nargs="*", default=[])
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--iters", type=int, default=10, help="timed iterations")
    parser.add_argument("--warmup", type=int, default=2, help="untimed iterations first")
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    config = load_config(args.config, args.overrides)
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        options = TrainOptions(data=args.data, out=Path(tmp), config=config, iters=args.warmup + args.iters,
                               batch=args.batch, workers=args.workers, device=args.device, progress=False)
        trainer = Trainer(options, init_world(args.device))
        trainer.model.train()
        batches = iter(trainer.loader())
        data_s, step_s = [], []
        for iteration in range(args.warmup + args.iters):
            if iteration == args.warmup:
                cpu_start = time.process_time()
            tic = time.perf_counter()
            images, targets, _ = next(batches)
            toc = time.perf_counter()
            trainer.step(iteration, images, targets)
            if args.device == "cuda":
                torch.cuda.synchronize()
            data_s.append(toc - tic)
            step_s.append(time.perf_counter() - toc)
        cpu_s = time.process_time() - cpu_start  # CPU seconds of this process's threads (not the workers)
    data_s, step_s = data_s[args.warmup:], step_s[args.warmup:]
    per_iter = [d + s for d, s in zip(data_s, step_s)]
    H, W = config.image_size
    lines = [
        "| Preset | Input (H x W) | Batch | Workers | Images/s (mean) | Images/s (fastest it.) | s/iteration "
        "| data wait s/it | step s/it | training CPU s/image |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
        f"| {args.config} | {H} x {W} | {args.batch} | {args.workers} | {args.batch / statistics.mean(per_iter):.2f} "
        f"| {args.batch / min(per_iter):.2f} | {statistics.mean(per_iter):.2f} | {statistics.mean(data_s):.2f} "
        f"| {statistics.mean(step_s):.2f} | {cpu_s / (args.batch * args.iters):.2f} |",
        "",
        f"Machine: {cpu_name()}, {args.threads} torch threads, device {args.device}, torch {torch.__version__}; "
        f"{args.iters} timed iterations after {args.warmup} warm-up. 1-min load average before / after: "
        f"{load_before:.1f} / {os.getloadavg()[0]:.1f} (other jobs on the machine slow every number).",
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(text)


if __name__ == "__main__":
    main()
