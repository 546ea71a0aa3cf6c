"""``ycb-grasp calibrate-fusion``: the command line of :mod:`ycb_grasp.tools.fusion_calibration`.

Kept apart from that module so that ``ycb-grasp --help`` does not import torch.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ycb_grasp.choices import CAMERAS


def add_subcommand(subparsers: argparse._SubParsersAction) -> None:
    """Register ``ycb-grasp calibrate-fusion``."""
    p = subparsers.add_parser(
        "calibrate-fusion", help="per-camera pose errors for the second look's covariance fusion",
        description="Measures an estimator's translation error along and across the camera ray and its rotation "
                    "error on held-out renders, per camera, from `yolopose eval` results CSVs; writes the JSON that "
                    "`evaluate --second-look --policy-arg fusion=covariance --policy-arg fusion_calibration=FILE` "
                    "reads (and a markdown table beside it).")
    p.add_argument("--data", type=Path, required=True, metavar="DIR", help="the BOP dataset folder the CSVs ran on")
    p.add_argument("--camera", nargs=3, action="append", required=True, metavar=("NAME", "SPLIT", "CSV"),
                   help=f"a camera ({', '.join(CAMERAS)}), the split of --data its images are in and the results "
                        "CSV of the estimator on it; once per camera")
    p.add_argument("--score-threshold", type=float, default=0.0, metavar="P",
                   help="use estimates scoring at least P, the threshold the estimator runs with in the loop "
                        "(default: 0)")
    p.add_argument("--no-support-plane", dest="support_plane", action="store_false",
                   help="calibrate on the network's poses as they are; by default each estimate is first moved onto "
                        "the table as the loop's estimator does, with its default gaps for the scene and the wrist "
                        "camera (ycb_grasp.estimators.support_plane)")
    p.add_argument("--out", type=Path, required=True, metavar="FILE.json", help="the calibration file to write")
    p.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:
    names = [c[0] for c in args.camera]
    unknown = sorted(set(names) - set(CAMERAS))
    if unknown or len(set(names)) != len(names):
        raise ValueError(f"--camera names each of {list(CAMERAS)} at most once; got {names}")
    from ycb_grasp.estimators.support_plane import DEFAULT_MAX_GAP, DEFAULT_VIEW_MAX_GAP
    from ycb_grasp.tools.fusion_calibration import calibrate, markdown

    gaps = {"scene": DEFAULT_MAX_GAP, "wrist": DEFAULT_VIEW_MAX_GAP} if args.support_plane else None
    result = calibrate({name: (csv, split) for name, split, csv in args.camera}, args.data, args.score_threshold, gaps)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    table = markdown(result)
    args.out.with_suffix(".md").write_text(table)
    print(table, end="")
    print(f"wrote {args.out}")
    return 0
