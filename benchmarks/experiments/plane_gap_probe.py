"""Probe: how far from the table may an estimate be and still be put back onto it, per camera?

The loop's estimator moves an estimate along its viewing ray onto the table plane when its lowest
point lies within ``max_gap`` of it (:mod:`ycb_grasp.estimators.support_plane`). The held-out tables
score the network alone. This probe replays a ``yolopose eval`` CSV with the plane applied at several
gaps (:func:`ycb_grasp.tools.heldout_errors.csv_errors`) and reports, per gap, the translation errors the
loop would see: the share of estimates moved, the robust depth and lateral sigmas of
:mod:`ycb_grasp.tools.fusion_calibration` and the median and 90th percentile translation error
(mm). Objects of these renders rest on the table (clutter piles may lean), so the plane is the truth
for most of them; a gap that is too wide moves leaning or stacked ones wrongly.

    python benchmarks/experiments/plane_gap_probe.py --dataset DATA --split dev_wrist --csv CSV \
        --gaps 0 0.04 0.06 0.08 0.1 0.15 --out DIR

Run it on ``dev`` splits only: the gap chosen here is then calibrated and tested elsewhere.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from ycb_grasp.tools.fusion_calibration import view_errors
from ycb_grasp.tools.heldout_errors import csv_errors


def summary(records: list[dict], unmoved: list[dict], gap: float) -> dict:
    """The fusion calibration's sigmas of ``records`` and their error norms (mm); ``unmoved``: the same
    objects without the plane, to count the estimates the plane moved."""
    seen = [(r, u) for r, u in zip(records, unmoved) if r["err_t_cam"] is not None]
    norm = np.array([np.linalg.norm(r["err_t_cam"]) for r, _ in seen])
    e = view_errors(records)
    return {"gap_m": gap, "estimates": len(seen), "moved": sum(r["err_t_cam"] != u["err_t_cam"] for r, u in seen),
            "depth_sigma_mm": 1000 * e["depth"], "depth_bias_mm": 1000 * e["depth_bias"],
            "lateral_sigma_mm": 1000 * e["lateral"], "median_error_mm": 1000 * float(np.median(norm)),
            "p90_error_mm": 1000 * float(np.percentile(norm, 90))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--split", required=True)
    ap.add_argument("--csv", required=True)
    ap.add_argument("--gaps", type=float, nargs="+", default=[0.0, 0.04, 0.06, 0.08, 0.10, 0.15])
    ap.add_argument("--score-threshold", type=float, default=0.3)
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    unmoved = csv_errors(args.csv, args.dataset, args.split, args.score_threshold)
    rows = [summary(csv_errors(args.csv, args.dataset, args.split, args.score_threshold, g if g > 0 else None),
                    unmoved, g) for g in args.gaps]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{args.split}.json").write_text(json.dumps({"split": args.split, "csv": Path(args.csv).name, "rows": rows},
                                                       indent=1))
    lines = [f"{args.split} ({rows[0]['estimates']} estimates, score >= {args.score_threshold})", "",
             "| max gap (m) | moved | depth sigma | depth bias | lateral sigma | median error | p90 error |",
             "|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['gap_m']:.2f} | {r['moved']} | {r['depth_sigma_mm']:.1f} | {r['depth_bias_mm']:+.1f} | "
                     f"{r['lateral_sigma_mm']:.1f} | {r['median_error_mm']:.1f} | {r['p90_error_mm']:.1f} |")
    (out / f"{args.split}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
