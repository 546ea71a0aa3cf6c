"""Training throughput of YOLOPose (images/s) on this machine, with the real training step.

Runs :class:`yolopose.train.Trainer` (the loop of ``yolopose train``: DataLoader with workers and
photometric augmentation, forward, Hungarian loss, backward, clipping, AdamW) for ``--warmup``
untimed and ``--iters`` timed iterations and reports images per second, and how much of an
iteration went to waiting for data and to the optimisation step. Writes a Markdown table to
``benchmarks/results/train_throughput.md``.

    python benchmarks/bench_train.py --data data/ycbv_synth/train_pbr --config small --batch 8
"""

from __future__ import annotations

import argparse
import platform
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
    with tempfile.TemporaryDirectory() as tmp:
        options = TrainOptions(data=args.data, out=Path(tmp), config=config, iters=args.warmup + args.iters,
                               batch=args.batch, workers=args.workers, device=args.device, progress=False)
        trainer = Trainer(options, init_world(args.device))
        trainer.model.train()
        batches = iter(trainer.loader())
        split = {"data": 0.0, "step": 0.0}
        for iteration in range(args.warmup + args.iters):
            if iteration == args.warmup:
                start = time.perf_counter()
                split = {"data": 0.0, "step": 0.0}
            tic = time.perf_counter()
            images, targets, _ = next(batches)
            toc = time.perf_counter()
            trainer.step(iteration, images, targets)
            if args.device == "cuda":
                torch.cuda.synchronize()
            split["data"] += toc - tic
            split["step"] += time.perf_counter() - toc
        elapsed = time.perf_counter() - start
    rate = args.batch * args.iters / elapsed
    H, W = config.image_size
    lines = [
        "| Preset | Input (H x W) | Batch | Workers | Images/s | s/iteration | data wait s/it | step s/it |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
        f"| {args.config} | {H} x {W} | {args.batch} | {args.workers} | {rate:.2f} | {elapsed / args.iters:.2f} | "
        f"{split['data'] / args.iters:.2f} | {split['step'] / args.iters:.2f} |",
        "",
        f"Machine: {cpu_name()}, {args.threads} torch threads, device {args.device}; "
        f"{args.iters} timed iterations after {args.warmup} warm-up.",
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(text)


if __name__ == "__main__":
    main()
