"""``ycb-grasp leaderboard``: the command line of :mod:`ycb_grasp.tools.leaderboard`.

Kept apart from that module so that ``ycb-grasp --help`` does not import matplotlib.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_subcommand(subparsers: argparse._SubParsersAction) -> None:
    """Register ``ycb-grasp leaderboard``."""
    p = subparsers.add_parser(
        "leaderboard", help="one table per scenario over the evaluation runs in a folder (Markdown, PNG, HTML)",
        description="Reads every run (run.json + episodes.jsonl, one or two folders deep) in DIR and writes into "
                    "DIR: leaderboard.md and leaderboard.json (per scenario: success with its 95 % Wilson "
                    "interval, relative to the oracle, detection rate, median ADD / ADD-S, latency, failure "
                    "causes, success by target visibility), leaderboard_<scenario>.png, and leaderboard.html, "
                    "a static page with the tables, plots, tolerance map and replay videos. Prints the Markdown.",
    )
    p.add_argument("dir", type=Path, metavar="DIR", help="the --out folder of ycb-grasp evaluate")
    p.add_argument("--tolerance", type=Path, default=None, metavar="TDIR",
                   help="folder with tolerance.json / tolerance.png / tolerance.md to include "
                        "(default: DIR/tolerance when it exists)")
    p.set_defaults(handler=_run_cli)


def _run_cli(args: argparse.Namespace) -> int:
    from ycb_grasp.tools.leaderboard import write_leaderboard

    board = write_leaderboard(args.dir, tolerance_dir=args.tolerance)
    print((args.dir / "leaderboard.md").read_text(), end="")
    print(f"wrote {', '.join(board['files'])} in {args.dir}", file=sys.stderr)
    return 0
