"""``ycb-grasp demo``: the command line of :mod:`ycb_grasp.tools.demo`.

Kept apart from that module so that ``ycb-grasp --help`` does not import MuJoCo.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from yolopose.paths import check_output_folder
from ycb_grasp.choices import CAMERA_WH, CONTROL_MODES, RENDER_PRESETS


def add_subcommand(subparsers: argparse._SubParsersAction) -> None:
    """Register ``ycb-grasp demo``."""
    p = subparsers.add_parser(
        "demo", help="grasp a few objects from ground-truth poses and save the camera frames",
        description="Runs seeded episodes of the scripted grasp policy (ycb_grasp.policies.scripted) on the targets' "
                    "ground-truth poses: step by step with ee_delta control (default), or as one grasp-mode "
                    "step. Saves the first and last camera frame of each episode (PNG) and demo.gif, and "
                    "prints the success of each episode.",
    )
    p.add_argument("--episodes", type=int, default=3, metavar="N", help="number of episodes (default: 3)")
    p.add_argument("--out", type=Path, default=Path("ycb_grasp_demo"), metavar="DIR",
                   help="folder for the PNGs and demo.gif (default: ./ycb_grasp_demo)")
    p.add_argument("--objects", nargs="+", metavar="OBJ",
                   help="objects by names, short names (mug), YCB codes (025) or obj_ids (14) the scenes draw from (default: all 21)")
    p.add_argument("--num-objects", nargs=2, type=int, metavar=("LO", "HI"),
                   help="objects per scene, inclusive range within 1..5 (default: 1..min(5, #objects))")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the first episode (default: 0)")
    p.add_argument("--camera-size", nargs=2, type=int, default=CAMERA_WH, metavar=("W", "H"),
                   help="image size in pixels (default: %(default)s)")
    p.add_argument("--control", choices=CONTROL_MODES, default="ee_delta",
                   help="ee_delta: the policy drives every step; grasp: one grasp-mode step (default: ee_delta)")
    p.add_argument("--frame-every", type=int, default=2, metavar="K",
                   help="keep every K-th ee_delta frame in demo.gif (default: 2)")
    p.add_argument("--render-quality", choices=RENDER_PRESETS, default="realistic",
                   help="render preset of the saved frames (default: realistic)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(handler=_run_cli)


def _run_cli(args: argparse.Namespace) -> int:
    check_output_folder(args.out)
    from ycb_grasp.tools.demo import run_demo

    objects = list(args.objects) if args.objects else None
    results = run_demo(args.out, episodes=args.episodes, objects=objects,
                       num_objects=tuple(args.num_objects) if args.num_objects else None, seed=args.seed,
                       camera_size=tuple(args.camera_size), render_settings=args.render_quality,
                       control_mode=args.control, frame_every=args.frame_every, progressbar=not args.no_progress)
    for k, r in enumerate(results):
        outcome = "success" if r.success else "failure"
        detail = f" ({r.note})" if r.note else f", lifted {r.lift * 100:.1f} cm in {r.steps} steps"
        print(f"episode {k} (seed {r.seed}): target {r.target} among {len(r.objects)} objects: {outcome}{detail}")
    n_ok = sum(r.success for r in results)
    print(f"success {n_ok}/{len(results)}; frames in {args.out} (demo.gif, episode_*_before/after.png)")
    return 0
