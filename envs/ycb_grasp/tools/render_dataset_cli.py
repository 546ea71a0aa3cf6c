"""``ycb-grasp render-dataset``: the command line of :mod:`ycb_grasp.tools.render_dataset`.

Kept apart from that module so that ``ycb-grasp --help`` does not import MuJoCo.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ycb_grasp.tools.backends import add_backend_arguments, backend_session
from yolopose.paths import check_output_folder
from ycb_grasp.choices import CAMERA_WH, CAMERAS, RENDER_PRESETS

RANDOMIZE_HELP = ("comma list of lighting, table, camera, place_zone (the clear task's mark in half of the scenes) "
                  "(default: none)")


def add_subcommand(subparsers: argparse._SubParsersAction) -> None:
    """Register ``ycb-grasp render-dataset``."""
    p = subparsers.add_parser(
        "render-dataset", help="render a BOP-format pose dataset from YCBGrasp scenes",
        description="Render settled YCBGrasp scenes into a BOP dataset (rgb, scene_camera/scene_gt/scene_gt_info "
                    "JSON, optional masks and depth, models/ with models_info.json). Shards (--shard I/N) run as "
                    "separate processes into the same --out and together equal the unsharded dataset; rerunning "
                    "a command resumes it.",
    )
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="dataset root to create or resume")
    p.add_argument("--images", type=int, required=True, metavar="N", help="number of images in the dataset")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="base seed (default: 0)")
    p.add_argument("--split", default="train_synt", help="split folder name (default: train_synt)")
    p.add_argument("--shard", default="0/1", metavar="I/N",
                   help="render only the scenes with scene_id %% N == I (default: 0/1 = all)")
    p.add_argument("--objects", nargs="+", metavar="OBJ",
                   help="objects by names, short names (mug), YCB codes (025) or obj_ids (14) the scenes draw from (default: all 21)")
    p.add_argument("--num-objects", nargs=2, type=int, metavar=("LO", "HI"),
                   help="objects per scene, inclusive range within 1..5 (default: 1..min(5, #objects))")
    p.add_argument("--randomize", default="", metavar="PARTS", help=RANDOMIZE_HELP)
    p.add_argument("--scenario", default="pick", metavar="NAME",
                   help="render the scenes of a scenario (pick, clutter, shift or a plugin's; default: pick); "
                        "--num-objects overrides its object count")
    p.add_argument("--camera", choices=CAMERAS, default="scene",
                   help="scene: the fixed camera (views after the first orbit it); wrist: the wrist camera, the hand "
                        "at seeded pre-grasp poses above a random object of each scene (default: scene)")
    p.add_argument("--camera-size", nargs=2, type=int, default=CAMERA_WH, metavar=("W", "H"),
                   help="image size in pixels (default: %(default)s, the YCB-V camera)")
    p.add_argument("--format", choices=("png", "jpg"), default="png", help="rgb image format (default: png)")
    p.add_argument("--masks", action="store_true", help="also write mask/ and mask_visib/")
    p.add_argument("--depth", action="store_true", help="also write depth/ (uint16 PNG, 0.1 mm units)")
    p.add_argument("--images-per-scene", type=int, default=1, metavar="M",
                   help="views per settled layout; views after the first orbit the camera (default: 1)")
    p.add_argument("--render-quality", choices=RENDER_PRESETS, default="fast",
                   help="fast: no shadows or anti-aliasing; realistic: shadows and 4x MSAA (default: fast)")
    p.add_argument("--models-root", type=Path, default=None,
                   help="folder of the YCB models (default: $YCB_GRASP_MODELS or the download cache)")
    p.add_argument("--workers", type=int, default=1, metavar="W",
                   help="--backend ray: Ray actors rendering scenes (default: 1)")
    add_backend_arguments(p)
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")
    p.set_defaults(handler=_run_cli)


def _run_cli(args: argparse.Namespace) -> int:
    check_output_folder(args.out)
    from ycb_grasp.tools.render_dataset import RenderConfig, parse_shard, render_dataset

    objects = list(args.objects) if args.objects else None
    config = RenderConfig(
        images=args.images, seed=args.seed, split=args.split, objects=objects,
        num_objects=tuple(args.num_objects) if args.num_objects else None, randomize=args.randomize,
        camera_size=tuple(args.camera_size), image_format=args.format, masks=args.masks, depth=args.depth,
        images_per_scene=args.images_per_scene, render_quality=args.render_quality, scenario=args.scenario,
        camera=args.camera,
    )
    with backend_session(args):
        report = render_dataset(args.out, config, shard=parse_shard(args.shard), models_root=args.models_root,
                                progressbar=not args.no_progress, backend=args.backend, workers=args.workers,
                                ray_address=args.ray_address)
    print(report.summary())
    return 0
