"""The ``ycb-grasp`` command line (the console script's entry point).

Each subcommand lives in its own module of :mod:`ycb_grasp.tools` as ``add_subcommand(subparsers)``, which calls
``subparsers.add_parser(...)`` once and sets ``handler=<function(args) -> exit code>``; add
the function to :data:`SUBCOMMANDS` to register it. Keep heavy imports (MuJoCo, torch)
inside the handlers so ``ycb-grasp --help`` stays fast.

User errors (``ValueError``, ``OSError`` and their subclasses such as a missing-models or
download error) print one line ``ycb-grasp: error: ...`` and exit with code 2; anything else
is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from ycb_grasp import __version__
from ycb_grasp.tools import (bench_cli, demo_cli, download, evaluate_cli, fusion_calibration_cli, leaderboard_cli,
                             render_dataset_cli, tolerance_cli)

SUBCOMMANDS: tuple[Callable[[argparse._SubParsersAction], None], ...] = (
    download.add_subcommand,
    render_dataset_cli.add_subcommand,
    bench_cli.add_subcommand,
    demo_cli.add_subcommand,
    evaluate_cli.add_subcommand,
    leaderboard_cli.add_subcommand,
    tolerance_cli.add_subcommand,
    fusion_calibration_cli.add_subcommand,
)
USER_ERROR_EXIT = 2


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ycb-grasp", description="YCB-Video MuJoCo grasping tools.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for register in SUBCOMMANDS:
        register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``ycb-grasp``; returns the exit code (argparse usage errors exit 2 themselves)."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.handler(args))
    except (ValueError, OSError) as err:
        print(f"ycb-grasp: error: {err}", file=sys.stderr)
        return USER_ERROR_EXIT
    except KeyboardInterrupt:
        print("ycb-grasp: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
