"""Learning curve: held-out AUC ADD-S and AUC ADD(-S) of a run's checkpoints against images seen.

For every checkpoint of each run folder (or every ``--every``-th), ``yolopose eval`` scores it on
each held-out split; images seen = iteration x batch x world size (from ``run.json``). Extra
points (``--point LABEL=CHECKPOINT@IMAGES``, e.g. an earlier recipe's shipped checkpoint) join
the plot. Results accumulate in ``<out>/curve.json`` (a rerun evaluates only what is missing)
and are drawn into ``<out>/learning_curve.png``.

    python benchmarks/experiments/learning_curve.py --run cpu=RUNS/cpu_v1 \\
        --data DATA/ycbsim_test --splits test test_randomized \\
        --point "small recipe=RUNS/small_pt/checkpoints/iter_0003750@30000" --out benchmarks/results/learning_curve
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from yolopose.checkpoint_format import checkpoints_dir  # noqa: E402
from yolopose.engine.evaluate import evaluate  # noqa: E402
from yolopose.engine.options import EvalOptions  # noqa: E402


def folder_name(label: str, images: int, split: str) -> str:
    """A plain folder name for one evaluation: lower case, runs of other characters as one ``_``."""
    return re.sub(r"[^a-z0-9.-]+", "_", f"{label}_{images}_{split}".lower()).strip("_")


def run_points(label: str, run: Path, every: int) -> list[tuple[str, Path, int]]:
    """(label, checkpoint folder, images seen) for the checkpoints of a run folder."""
    info = json.loads((run / "run.json").read_text())
    per_iteration = info["batch"] * info.get("world_size", 1)
    folders = sorted(p for p in checkpoints_dir(run).glob("iter_*") if p.is_dir())
    if not folders:
        raise FileNotFoundError(f"{run} has no checkpoints (checkpoints/iter_*)")
    return [(label, f, int(f.name.split("_")[1]) * per_iteration) for i, f in enumerate(folders)
            if (i + 1) % every == 0 or i == len(folders) - 1]


def parse_point(text: str) -> tuple[str, Path, int]:
    label, sep, rest = text.partition("=")
    path, sep2, images = rest.rpartition("@")
    if not sep or not sep2:
        raise argparse.ArgumentTypeError(f"--point wants LABEL=CHECKPOINT@IMAGES, got {text!r}")
    return label, Path(path).expanduser(), int(images)


def plot(curve: list[dict], out: Path, splits: list[str]) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, metric, title in zip(axes, ("auc_add_s", "auc_add_or_s"), ("AUC ADD-S", "AUC ADD(-S)")):
        for label in dict.fromkeys(e["label"] for e in curve):
            for split, style in zip(splits, ("-o", "--s", ":^")):
                pts = sorted((e["images"], e[split][metric]) for e in curve if e["label"] == label and split in e)
                if pts:
                    ax.plot(*zip(*pts), style, label=f"{label} / {split}", markersize=4)
        ax.axhline(80 if metric == "auc_add_s" else 70, color="grey", lw=0.8, ls="--", label="target")
        ax.set(xlabel="training images seen", ylabel=f"{title} (%)", title=title, ylim=(0, 100))
        ax.set_xscale("log")
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--run", nargs="+", default=[], metavar="LABEL=RUN", help="run folders to follow")
    parser.add_argument("--point", nargs="*", type=parse_point, default=[], metavar="LABEL=CHECKPOINT@IMAGES")
    parser.add_argument("--data", type=Path, required=True, help="BOP dataset root of the held-out splits")
    parser.add_argument("--splits", nargs="+", default=["test"])
    parser.add_argument("--every", type=int, default=1, help="evaluate every k-th checkpoint (and the last)")
    parser.add_argument("--max-images", type=int, default=None, help="first N images of each split")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    points = list(args.point)
    for item in args.run:
        label, _, path = item.partition("=")
        points += run_points(label, Path(path).expanduser(), args.every)
    args.out.mkdir(parents=True, exist_ok=True)
    store = args.out / "curve.json"
    curve = json.loads(store.read_text()) if store.is_file() else []
    for label, checkpoint, images in points:
        entry = next((e for e in curve if e["label"] == label and e["images"] == images), None)
        if entry is None:
            entry = {"label": label, "images": images, "checkpoint": str(checkpoint)}
            curve.append(entry)
        for split in args.splits:
            if split in entry:
                continue
            report = evaluate(EvalOptions(data=args.data, checkpoint=checkpoint, split=split, progress=False,
                                          out=args.out / "evals" / folder_name(label, images, split),
                                          max_images=args.max_images))
            entry[split] = report.table.to_dict()["mean"]
            print(f"{label} @ {images} images, {split}: AUC ADD-S {entry[split]['auc_add_s']:.1f}, "
                  f"AUC ADD(-S) {entry[split]['auc_add_or_s']:.1f}", flush=True)
            store.write_text(json.dumps(curve, indent=1))
    plot(curve, args.out / "learning_curve.png", args.splits)
    print(f"wrote {store} and {args.out / 'learning_curve.png'}")


if __name__ == "__main__":
    main()
