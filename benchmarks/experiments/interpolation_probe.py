"""A fine-tune's weight interpolation with the checkpoint it started from, scored on dev splits.

Writes the blends ``(1 - w) * init + w * trained`` (:mod:`yolopose.recipe.interpolate`, what the
``finetune`` recipe's ``interpolate`` step releases) for each ``--weights`` value and scores them, the
init (w = 0) and the fine-tune (w = 1) with ``yolopose eval`` on the first ``--images`` images of each
``--split DATA:SPLIT``:

    python benchmarks/experiments/interpolation_probe.py --init assets/checkpoints/yolopose_cpu \\
        --trained RUN/release/yolopose --split RUN/data:dev --split DEV/data:dev_clutter \\
        --weights 0.25 0.5 0.75 --out OUT

Writes ``OUT/interpolation.md`` (AUC ADD-S / ADD(-S) of each w on each split) and prints it; the blends
and their reports stay under ``OUT``, and a rerun scores only what is missing.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from yolopose.engine.evaluate import evaluate
from yolopose.engine.options import EvalOptions
from yolopose.recipe.interpolate import write_blend


def score(checkpoint: str | Path, splits: list[tuple[str, str]], out: Path, images: int, runtime: str) -> list[dict]:
    """The class-mean metrics of ``checkpoint`` on the first ``images`` of each (DATA, SPLIT), bf16; reports
    under ``out/SPLIT`` (an existing report is read, not redone)."""
    means = []
    for data, name in splits:
        report = out / name
        if not (report / "results.json").is_file():
            evaluate(EvalOptions(data=Path(data), checkpoint=Path(checkpoint), split=name, out=report,
                                 max_images=images, runtime=runtime, precision="bf16", progress=False))
        means.append(json.loads((report / "results.json").read_text())["table1"]["mean"])
    return means


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--init", required=True, help="the checkpoint the fine-tune started from (w = 0)")
    parser.add_argument("--trained", required=True, help="the fine-tuned checkpoint (w = 1)")
    parser.add_argument("--split", action="append", required=True, help="DATA:SPLIT, a BOP folder and its split")
    parser.add_argument("--weights", type=float, nargs="+", default=[0.25, 0.5, 0.75])
    parser.add_argument("--images", type=int, default=100)
    parser.add_argument("--runtime", default="torch", choices=("torch", "openvino"))
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    splits = [tuple(s.rsplit(":", 1)) for s in args.split]
    candidates = {0.0: args.init, **{w: args.out / f"w{w:g}" / "yolopose" for w in args.weights}, 1.0: args.trained}
    rows = []
    for w, path in sorted(candidates.items()):
        if 0 < w < 1 and not Path(f"{path}.json").is_file():
            write_blend(args.init, args.trained, w, path)
        means = score(path, splits, args.out / "eval" / f"w{w:g}", args.images, args.runtime)
        rows.append(f"| {w:g} | " + " | ".join(f"{m['auc_add_s']:.1f} / {m['auc_add_or_s']:.1f}" for m in means) + " |")
    table = "\n".join([f"First {args.images} images of each split, AUC ADD-S / ADD(-S) (class means), "
                       f"{args.runtime} bf16; w = trained share.", "",
                       "| w | " + " | ".join(f"`{name}`" for _, name in splits) + " |",
                       "|---|" + "---:|" * len(splits), *rows]) + "\n"
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "interpolation.md").write_text(table)
    print(table)


if __name__ == "__main__":
    main()
