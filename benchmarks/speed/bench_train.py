"""Training throughput of YOLOPose (images/s) on this machine, with the real training step, side by side.

Runs :class:`yolopose.engine.train.Trainer` (the loop of ``yolopose train``: DataLoader, forward,
Hungarian loss, backward, clipping, AdamW) for ``--warmup`` untimed and ``--iters`` timed
iterations per setting and reports, for each preset x precision (x feature cache where the
preset's backbone is frozen):

* images/s (mean over the timed iterations) and training CPU s/image (``time.process_time``
  of this process, all threads; DataLoader workers excluded);
* the share of an iteration spent waiting for data, and the shares of the step's phases
  (forward, criterion, backward, optimiser) from ``Trainer.phase_s``.

``--baseline-commit C`` also runs commit C's own ``bench_train.py`` (before the first and after each
of ``--rounds`` rounds of this tree's settings; a round's ratio uses the mean of the baseline runs
around it, and the table gives the median and range over rounds) (in ``benchmarks/speed/``, or in
``benchmarks/`` before that folder was split; from a temporary ``git worktree``) on the same data in
the same run, so speed-ups are ratios measured together.
Writes a Markdown table to ``benchmarks/results/train_throughput.md``.

    python benchmarks/speed/bench_train.py --data DATA/train_synt --presets small cpu --precisions fp32 bf16 --batches 8 32 \\
        --baseline-commit 5e85d17 --backbone-weights ~/.cache/yolopose/backbones/efficientnet_lite0_imagenet.safetensors
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

from yolopose.cli import load_config
from yolopose.engine.distributed import init_world
from yolopose.engine.train import Trainer, TrainOptions

from machine import cpu_name, write_report  # benchmarks/speed/machine.py

REPO = Path(__file__).resolve().parents[2]
RESULTS = REPO / "benchmarks" / "results" / "train_throughput.md"
PHASES = ("forward", "criterion", "backward", "optimizer")


def measure(args: argparse.Namespace, preset: str, precision: str, cache: bool, batch: int) -> dict:
    """Time one setting; returns images/s, CPU s/image, data-wait share and phase shares."""
    config = load_config(preset, args.overrides)
    with tempfile.TemporaryDirectory() as tmp:
        options = TrainOptions(data=args.data, out=Path(tmp), config=config, iters=args.warmup + args.iters,
                               batch=batch, workers=0 if cache else args.workers, device=args.device,
                               progress=False, precision=precision, cache_features=cache, augment=not cache,
                               backbone_weights=args.backbone_weights if config.backbone.startswith("efficientnet") else None)
        trainer = Trainer(options, init_world(args.device))
        trainer.model.train()
        batches = iter(trainer.loader())
        data_s, step_s, phases = [], [], {p: [] for p in PHASES}
        for iteration in range(args.warmup + args.iters):
            if iteration == args.warmup:
                cpu_start = time.process_time()
            tic = time.perf_counter()
            images, targets, _ = next(batches)
            toc = time.perf_counter()
            trainer.step(iteration, images, targets)
            if iteration >= args.warmup:
                data_s.append(toc - tic)
                step_s.append(time.perf_counter() - toc)
                for p in PHASES:
                    phases[p].append(trainer.phase_s[p])
        cpu_s = time.process_time() - cpu_start
    per_iter = statistics.mean(d + s for d, s in zip(data_s, step_s))
    return {"preset": preset, "precision": precision, "cache": cache, "batch": batch, "images_per_s": batch / per_iter,
            "cpu_s_per_image": cpu_s / (batch * args.iters), "data_share": statistics.mean(data_s) / per_iter,
            **{f"{p}_share": statistics.mean(phases[p]) / per_iter for p in PHASES}}


def baseline(args: argparse.Namespace, preset: str) -> float:
    """Images/s of ``preset`` measured by commit ``--baseline-commit``'s own benchmark script."""
    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / "baseline"
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", str(tree), args.baseline_commit],
                       check=True, capture_output=True)
        try:
            env = {**os.environ, "PYTHONPATH": f"{tree}{os.pathsep}{tree / 'envs'}"}
            script = next(p for p in (tree / "benchmarks" / "speed" / "bench_train.py", tree / "benchmarks" / "bench_train.py")
                          if p.is_file())  # commits before benchmarks/ was split keep it at the top
            cmd = [sys.executable, str(script), "--data", *map(str, args.data),
                   "--config", preset, "--batch", str(args.baseline_batch), "--workers", str(args.workers),
                   "--iters", str(args.iters), "--warmup", str(args.warmup), "--threads", str(args.threads)]
            if args.overrides:
                cmd += ["--set", *args.overrides]
            out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True, cwd=tmp).stdout
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(tree)], capture_output=True)
    row = next(line for line in out.splitlines() if line.startswith(f"| {preset} |"))
    return float(re.split(r"\s*\|\s*", row.strip("| "))[4])  # "Images/s (mean)" column


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", type=Path, nargs="+", required=True, help="BOP split folders")
    parser.add_argument("--presets", nargs="+", default=["small", "cpu"])
    parser.add_argument("--precisions", nargs="+", default=["fp32", "bf16"])
    parser.add_argument("--set", dest="overrides", nargs="*", default=[])
    parser.add_argument("--batches", type=int, nargs="+", default=[32], help="batch sizes to time (32: the default)")
    parser.add_argument("--baseline-batch", type=int, default=8, help="the baseline commit's batch (8: its default)")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--iters", type=int, default=8, help="timed iterations")
    parser.add_argument("--warmup", type=int, default=2, help="untimed iterations first")
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    parser.add_argument("--backbone-weights", type=Path, default=None, help="EfficientNet-Lite weights (cpu preset)")
    parser.add_argument("--baseline-commit", default=None, help="also time this commit's bench_train.py (same data)")
    parser.add_argument("--rounds", type=int, default=1, help="repeat the settings, with a baseline run between rounds")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    load_before = os.getloadavg()[0]
    baseline_presets = [p for p in args.presets if p in ("small", "paper")] if args.baseline_commit else []
    settings = [(preset, precision, cache, batch) for preset in args.presets
                for precision in args.precisions
                for cache in ((False, True) if load_config(preset, args.overrides).freeze_backbone else (False,))
                for batch in args.batches]
    # baseline, rows, baseline, rows, ..., baseline: each round's rows are compared with the mean of the
    # baseline runs just before and after them, so a VM that speeds up or slows down over minutes shows
    # as spread across rounds instead of as a bias
    bases = [{p: baseline(args, p) for p in baseline_presets}]
    rounds = []
    for _ in range(args.rounds):
        rounds.append([measure(args, *setting) for setting in settings])
        print(rounds[-1], flush=True)
        bases.append({p: baseline(args, p) for p in baseline_presets})
    lines = ["| Preset | Precision | Feature cache | Batch | Images/s (median of rounds) | x baseline (median; range) "
             "| CPU s/image | data wait | forward | criterion | backward | optimiser |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for p in baseline_presets:
        runs = [b[p] for b in bases]
        lines.append(f"| {p} | commit {args.baseline_commit} | - | {args.baseline_batch} | {statistics.median(runs):.2f} "
                     f"(runs: {', '.join(f'{v:.2f}' for v in runs)}) | 1.00 | - | - | - | - | - | - |")
    for k, (preset, precision, cache, batch) in enumerate(settings):
        rs = [rnd[k] for rnd in rounds]
        speed = statistics.median(r["images_per_s"] for r in rs)
        ratio = "-"
        if preset in baseline_presets:
            ratios = [r["images_per_s"] / ((bases[i][preset] + bases[i + 1][preset]) / 2) for i, r in enumerate(rs)]
            ratio = f"{statistics.median(ratios):.2f}" + (f" ({min(ratios):.2f}-{max(ratios):.2f})" if len(ratios) > 1 else "")
        med = {key: statistics.median(r[key] for r in rs) for key in ("cpu_s_per_image", "data_share",
                                                                        *(f"{ph}_share" for ph in PHASES))}
        lines.append(f"| {preset} | {precision} | {'yes' if cache else 'no'} | {batch} | {speed:.2f} | {ratio} "
                     f"| {med['cpu_s_per_image']:.3f} | {med['data_share']:.0%} | "
                     + " | ".join(f"{med[f'{ph}_share']:.0%}" for ph in PHASES) + " |")
    lines += ["", f"{args.rounds} round(s) of {args.iters} timed iterations after {args.warmup} warm-up, {args.threads} torch "
              f"threads, device {args.device}, OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY', 'unset')}; "
              f"{cpu_name()}, torch {torch.__version__}. Shares are of a whole iteration (data wait + step). "
              f"1-min load average before / after: {load_before:.1f} / {os.getloadavg()[0]:.1f}.",
              f"Command: `python benchmarks/speed/bench_train.py {' '.join(sys.argv[1:])}`"]
    text = "\n".join(lines) + "\n"
    write_report(RESULTS, text)


if __name__ == "__main__":
    main()
