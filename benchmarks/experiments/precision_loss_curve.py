"""Does bfloat16 training track float32? The same seeded `small`-preset run in both precisions.

Trains ``--iters`` iterations of the ``small`` preset from the same seed on the same data
order, once with ``--precision fp32`` and once with ``--precision bf16`` (each in its own run
folder under ``--out``), then plots both loss curves into one PNG (``yolopose plot-losses``)
and writes the per-iteration ratio of the two total losses to a Markdown table.

    python benchmarks/experiments/precision_loss_curve.py --data DATA/train_synt --iters 150 \\
        --out ~/.cache/yolopose/runs/precision_curve

Results: ``benchmarks/results/precision_loss_curve/`` (the table and the PNG are copied there).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import numpy as np

from yolopose.cli import main as yolopose

RESULTS = Path(__file__).resolve().parents[1] / "results" / "precision_loss_curve"


def run(data: Path, out: Path, precision: str, iters: int, batch: int) -> list[float]:
    """Train one run (or resume it) and return its total loss per iteration."""
    args = ["train", "--data", str(data), "--config", "small", "--out", str(out), "--iters", str(iters),
            "--batch", str(batch), "--precision", precision, "--seed", "0", "--log-every", "1",
            "--ckpt-every", str(iters), "--workers", "1"]
    if (out / "checkpoints").is_dir():
        args.append("--resume")
    if yolopose(args) != 0:
        raise SystemExit(f"training in {precision} failed")
    return [json.loads(line)["loss"] for line in (out / "log.jsonl").read_text().splitlines()]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", type=Path, required=True, help="BOP split folder (e.g. a render-dataset train_synt)")
    p.add_argument("--out", type=Path, required=True, help="folder for the two run folders")
    p.add_argument("--iters", type=int, default=150)
    p.add_argument("--batch", type=int, default=8)
    args = p.parse_args()
    curves = {prec: np.array(run(args.data, args.out / prec, prec, args.iters, args.batch)) for prec in ("fp32", "bf16")}
    RESULTS.mkdir(parents=True, exist_ok=True)
    yolopose(["plot-losses", f"fp32={args.out / 'fp32'}", f"bf16={args.out / 'bf16'}", "--out", str(RESULTS / "loss_curves.png")])
    ratio = curves["bf16"] / curves["fp32"]
    window = max(1, args.iters // 10)
    lines = ["| iterations | mean fp32 loss | mean bf16 loss | bf16 / fp32 |", "|---|---:|---:|---:|"]
    for start in range(0, args.iters, window):
        a, b = curves["fp32"][start:start + window].mean(), curves["bf16"][start:start + window].mean()
        lines.append(f"| {start + 1}-{min(start + window, args.iters)} | {a:.3f} | {b:.3f} | {b / a:.3f} |")
    lines += ["", f"Per iteration: bf16 / fp32 total loss median {np.median(ratio):.3f}, "
              f"5-95 % range {np.percentile(ratio, 5):.3f}-{np.percentile(ratio, 95):.3f}.",
              f"`small` preset, batch {args.batch}, seed 0, the same data order; "
              f"command: `python benchmarks/experiments/precision_loss_curve.py {' '.join(sys.argv[1:])}`"]
    (RESULTS / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    for prec in ("fp32", "bf16"):
        shutil.copy(args.out / prec / "log.jsonl", RESULTS / f"log_{prec}.jsonl")


if __name__ == "__main__":
    main()
