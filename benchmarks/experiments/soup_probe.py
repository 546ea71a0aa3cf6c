"""Weight-space soups of several fine-tunes of one checkpoint, scored on dev splits.

Each soup ``sum_i w_i * member_i`` (:func:`yolopose.recipe.interpolate.soup`; Wortsman et al., "Model soups",
ICML 2022) is written and scored with ``yolopose eval`` on the first ``--images`` images of each
``--split DATA:SPLIT``, beside each member alone:

    python benchmarks/experiments/soup_probe.py --member 6c=PHASE_6C --member ft1=FT1 --member ft2=FT2 \\
        --soup 0.34,0.33,0.33 --soup 0.5,0.25,0.25 --split RUN/data:dev --split RUN/data:dev_clutter --out OUT

``--soup`` lists one weight per ``--member``, in order. Writes ``OUT/soups.md`` and prints it; a rerun
scores only what is missing.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from interpolation_probe import score
from yolopose.recipe.interpolate import mean_score, soup_label, write_soup


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--member", action="append", required=True, help="NAME=CHECKPOINT, a fine-tune or the start")
    parser.add_argument("--soup", action="append", default=[], help="comma-separated weights, one per --member")
    parser.add_argument("--split", action="append", required=True, help="DATA:SPLIT, a BOP folder and its split")
    parser.add_argument("--images", type=int, default=100)
    parser.add_argument("--runtime", default="torch", choices=("torch", "openvino"))
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    members = [tuple(m.split("=", 1)) for m in args.member]
    splits = [tuple(s.rsplit(":", 1)) for s in args.split]
    candidates = [(name, path, name) for name, path in members]  # (label, checkpoint, eval folder)
    for text in args.soup:
        weights = [float(w) for w in text.split(",")]
        if len(weights) != len(members):
            parser.error(f"--soup {text}: {len(weights)} weights for {len(members)} members")
        weights = [w / sum(weights) for w in weights]
        label = " + ".join(f"{w:.2f} {name}" for (name, _), w in zip(members, weights) if w > 0)
        prefix = args.out / soup_label([round(w, 3) for w in weights]) / "yolopose"
        if not prefix.with_suffix(".json").is_file():
            write_soup([path for _, path in members], weights, prefix)
        candidates.append((label, prefix, prefix.parent.name))
    rows = []
    for label, path, folder in candidates:
        means = score(path, splits, args.out / "eval" / folder, args.images, args.runtime)
        mean = mean_score({name: m for (_, name), m in zip(splits, means)})
        rows.append(f"| {label} | " + " | ".join(f"{m['auc_add_s']:.1f} / {m['auc_add_or_s']:.1f}" for m in means)
                    + f" | {mean:.2f} |")
    table = "\n".join([f"First {args.images} images of each split, AUC ADD-S / ADD(-S) (class means), "
                       f"{args.runtime} bf16; mean = the mean of both AUCs over the splits.", "",
                       "| checkpoint | " + " | ".join(f"`{name}`" for _, name in splits) + " | mean |",
                       "|---|" + "---:|" * (len(splits) + 1), *rows]) + "\n"
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "soups.md").write_text(table)
    print(table)


if __name__ == "__main__":
    main()
