"""``ycb-grasp bench``: the command line of :mod:`ycb_grasp.tools.bench`.

Kept apart from that module so that ``ycb-grasp --help`` does not import MuJoCo.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from ycb_grasp.choices import CAMERA_WH


def add_subcommand(subparsers: argparse._SubParsersAction) -> None:
    """Register ``ycb-grasp bench``."""
    p = subparsers.add_parser(
        "bench", help="measure env speed against bare MuJoCo on the same model",
        description="Physics steps/s, env steps/s (state and rgb obs), reset time and render ms/frame of both "
                    "render presets, each beside a bare mujoco.mj_step / mujoco.Renderer loop on the same model "
                    "in the same run, with the ratio env time / bare time. Prints a Markdown table.",
    )
    p.add_argument("--episodes", type=int, default=10, metavar="N",
                   help="seeded episodes (resets) per env (default: 10)")
    p.add_argument("--steps", type=int, default=20, metavar="N", help="ee_delta steps per episode (default: 20)")
    p.add_argument("--frames", type=int, default=30, metavar="N", help="frames per render preset (default: 30)")
    p.add_argument("--objects", nargs="+", metavar="OBJ",
                   help="objects by names, short names (mug), YCB codes (025) or obj_ids (14) the env is built with (default: cracker box, "
                        "mustard bottle, mug, power drill, foam brick)")
    p.add_argument("--num-objects", type=int, default=None, metavar="K",
                   help="objects spawned per episode, 1..5 (default: min(5, number of --objects))")
    p.add_argument("--camera-size", nargs=2, type=int, default=CAMERA_WH, metavar=("W", "H"),
                   help="image size in pixels (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the first episode (default: 0)")
    p.add_argument("--out", type=Path, default=None, metavar="FILE", help="also write the Markdown table to FILE")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(handler=_run_cli)


def _run_cli(args: argparse.Namespace) -> int:
    from ycb_grasp.tools.bench import BenchConfig, parse_objects, run_benchmark

    objects = parse_objects(args.objects)
    config = BenchConfig(objects=objects, num_objects=args.num_objects or min(5, len(objects)),
                         camera_size=tuple(args.camera_size), episodes=args.episodes, steps=args.steps,
                         frames=args.frames, seed=args.seed)
    report = run_benchmark(config, progressbar=not args.no_progress,
                           log=lambda s: print(f"bench: {s}", file=sys.stderr))
    text = report.markdown()
    print(text)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
        print(f"wrote {args.out}", file=sys.stderr)
    return 0
