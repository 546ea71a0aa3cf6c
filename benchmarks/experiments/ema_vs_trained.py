"""The weight average of a ``yolopose train --ema`` run against its trained weights, on ``dev``.

A run with ``--ema`` checkpoints the average as the model and keeps the trained weights in
``train_state.pt`` (:mod:`yolopose.engine.ema`), so one run gives both at every checkpoint it
kept: this script writes the trained weights of each as a model file beside a temporary copy and
scores both with ``yolopose eval`` on the first ``--images`` images of ``--split``.

    python benchmarks/experiments/ema_vs_trained.py --run RUN --data DATA --split dev --images 100 \\
        --out benchmarks/results/SOMEWHERE/ema_vs_trained.md

Writes a markdown table (iteration, AUC ADD-S / ADD(-S) / 0.1d of each) to ``--out`` and stdout.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from yolopose.checkpoint_format import checkpoints_dir
from yolopose.engine import checkpoint as model_checkpoint
from yolopose.engine.evaluate import evaluate
from yolopose.engine.options import EvalOptions
from yolopose.geometry.metrics import COLUMNS
from yolopose.engine.run_state import PREFIX, load_train_state


def trained_copy(folder: Path, dest: Path) -> Path:
    """Write the trained weights of checkpoint ``folder`` (an ``--ema`` run's) as a model file under ``dest``."""
    state = load_train_state(folder)
    if state.ema is None:
        raise SystemExit(f"{folder} holds no weight average: train the run with --ema DECAY")
    ckpt = model_checkpoint.load(folder)
    ckpt.model.load_state_dict(state.ema["training_weights"])
    model_checkpoint.save(dest / "yolopose", ckpt.model, ckpt.config, ckpt.class_names, ckpt.models_hash,
                          metadata=dict(ckpt.metadata), fp16=False)
    return dest / "yolopose.safetensors"


def score(checkpoint: Path, data: Path, split: str, images: int, out: Path) -> dict:
    """Class-mean AUCs (percent) of ``checkpoint`` on the first ``images`` images of ``split``."""
    return evaluate(EvalOptions(data=data, checkpoint=checkpoint, split=split, out=out, max_images=images,
                                progress=False)).table.mean()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--run", type=Path, required=True, help="a yolopose train --ema run folder")
    parser.add_argument("--data", type=Path, required=True, help="BOP dataset folder holding --split")
    parser.add_argument("--split", default="dev")
    parser.add_argument("--images", type=int, default=100)
    parser.add_argument("--out", type=Path, required=True, help="markdown file written")
    args = parser.parse_args(argv)
    folders = sorted(p for p in checkpoints_dir(args.run).glob(f"{PREFIX}*") if p.is_dir())
    if not folders:
        raise SystemExit(f"{args.run} has no checkpoints")
    rows = ["| iteration | weights | " + " | ".join(title for _, title in COLUMNS) + " |", "|---:|---|---:|---:|---:|"]
    with tempfile.TemporaryDirectory() as tmp:
        for folder in folders:
            iteration = int(folder.name.removeprefix(PREFIX))
            trained = trained_copy(folder, Path(tmp) / folder.name)
            for name, checkpoint in (("average", folder), ("trained", trained)):
                s = score(checkpoint, args.data, args.split, args.images, Path(tmp) / f"eval_{folder.name}_{name}")
                rows.append(f"| {iteration} | {name} | " + " | ".join(f"{s[key]:.1f}" for key, _ in COLUMNS) + " |")
    decay = json.loads((args.run / "run.json").read_text())["ema_decay"]  # the run's options, not a second state load
    text = "\n".join([f"`--ema {decay}` run, first {args.images} `{args.split}` images", "", *rows]) + "\n"
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
