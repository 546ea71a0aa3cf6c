"""``ycb-grasp tolerance``: the command line of :mod:`ycb_grasp.tools.tolerance` (grasp-tolerance maps) and
:mod:`ycb_grasp.tools.tolerance_predict` (in-loop success predicted from pose errors).

Kept apart from those modules so that ``ycb-grasp --help`` does not import MuJoCo.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ycb_grasp.choices import CAMERA_WH, CONTROL_MODES, RENDER_PRESETS
from ycb_grasp.tools.backends import add_backend_arguments, backend_session
from yolopose.paths import check_output_folder

# the grid's defaults (ycb_grasp.tools.tolerance_grid holds the same numbers; test_tolerance checks they agree)
AXES = ("x", "y", "z", "rx", "ry", "rz")
DEFAULT_MAGNITUDES_MM = (5.0, 10.0, 15.0, 20.0, 40.0)
DEFAULT_MAGNITUDES_DEG = (10.0, 20.0, 40.0)
DEFAULT_EPISODES_PER_CELL = 8
DEFAULT_BASELINE_EPISODES = 16
DEFAULT_SEED = 500_000


def _numbers(values: tuple[float, ...]) -> str:
    return " ".join(f"{v:g}" for v in values)


def add_subcommand(subparsers: argparse._SubParsersAction) -> None:
    """Register ``ycb-grasp tolerance``."""
    p = subparsers.add_parser(
        "tolerance", help="grasp-tolerance maps: grasp success against a known pose error, per object and axis",
        description="Perturbs the target's ground-truth pose (translation along the table's x, y, z; rotation about "
                    "the object's own x, y, z) over a grid of magnitudes, runs seeded episodes per cell and writes "
                    "<out>/tolerance.json, tolerance.md, tolerance.png and curves/<object>.png (the tolerance: the "
                    "largest error at which success stays >= 90 % of the unperturbed rate). With --predict, reads the map in --out "
                    "instead and predicts an estimator's in-loop success from its pose errors.",
    )
    p.add_argument("--objects", nargs="+", metavar="OBJ",
                   help="mapped objects by names, short names (mug), YCB codes (025) or obj_ids (14) (default: all 21)")
    p.add_argument("--axes", nargs="+", choices=AXES, default=list(AXES), metavar="AXIS",
                   help="error axes: x y z (translation, table frame) and rx ry rz (rotation, object frame) "
                        "(default: all six)")
    p.add_argument("--magnitudes-mm", type=float, nargs="+", default=list(DEFAULT_MAGNITUDES_MM), metavar="MM",
                   help=f"translation magnitudes, mm (default: {_numbers(DEFAULT_MAGNITUDES_MM)})")
    p.add_argument("--magnitudes-deg", type=float, nargs="+", default=list(DEFAULT_MAGNITUDES_DEG), metavar="DEG",
                   help=f"rotation magnitudes, degrees (default: {_numbers(DEFAULT_MAGNITUDES_DEG)})")
    p.add_argument("--episodes-per-cell", type=int, default=DEFAULT_EPISODES_PER_CELL, metavar="N",
                   help=f"episodes per object and perturbed cell, signs alternating (default: {DEFAULT_EPISODES_PER_CELL})")
    p.add_argument("--baseline-episodes", type=int, default=DEFAULT_BASELINE_EPISODES, metavar="N",
                   help=f"episodes per object without error (default: {DEFAULT_BASELINE_EPISODES})")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED, metavar="S",
                   help=f"base seed: episode j of obj_id k uses seed S + 21 j + k - 1 (default: {DEFAULT_SEED})")
    p.add_argument("--control-mode", choices=CONTROL_MODES, default="ee_delta",
                   help="ee_delta: closed-loop scripted state machine (default); grasp: one grasp primitive")
    p.add_argument("--scenario", default="pick", metavar="NAME",
                   help="the episodes' scenario, as in `ycb-grasp evaluate --scenario` (default: pick); a map "
                        "predicts the runs of its own scenario")
    p.add_argument("--num-objects", nargs=2, type=int, metavar=("LO", "HI"),
                   help="objects per scene, inclusive range (default: the scenario's; pick: 1..5)")
    p.add_argument("--camera-size", nargs=2, type=int, default=CAMERA_WH, metavar=("W", "H"),
                   help=f"camera image (default: {CAMERA_WH[0]} {CAMERA_WH[1]})")
    p.add_argument("--render-quality", choices=RENDER_PRESETS, default="fast", help="render preset (default: fast)")
    p.add_argument("--workers", type=int, default=1, metavar="W",
                   help="worker processes, or Ray actors with --backend ray (default: 1)")
    add_backend_arguments(p)
    p.add_argument("--out", type=Path, default=Path("tolerance_map"), metavar="DIR",
                   help="the map's folder (default: ./tolerance_map)")
    p.add_argument("--resume", action="store_true", help="continue the map in --out, skipping finished episodes")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    g = p.add_argument_group("prediction (reads the map in --out, runs no episode)")
    g.add_argument("--predict", nargs="+", type=Path, metavar="RECORDS",
                   help="episodes.jsonl of `ycb-grasp evaluate` runs (or their folders): measured success, and the "
                        "predicted one from their records' pose errors err_t_table/err_r_obj (or from --errors-csv)")
    g.add_argument("--errors-csv", type=Path, metavar="CSV",
                   help="predict from held-out errors instead: the BOP results CSV of `yolopose eval` on a dataset "
                        "rendered by `ycb-grasp render-dataset` (needs --dataset)")
    g.add_argument("--dataset", type=Path, metavar="ROOT",
                   help="--errors-csv: the BOP dataset it was evaluated on (its scene_gt.json, scene_camera.json "
                        "with cam_R_w2c, models/models_info.json)")
    g.add_argument("--split", default="test", help="--errors-csv: the dataset split (default: test)")
    g.add_argument("--score-threshold", type=float, default=0.0, metavar="P",
                   help="--errors-csv: ignore estimates scoring below P, as the estimator in the loop does (the "
                        "checkpoint's calibrated threshold, in its metadata) (default: 0.0, every estimate, as yolopose "
                        "eval scores them)")
    g.add_argument("--no-support-plane", dest="support_plane", action="store_false",
                   help="--errors-csv: score the network's poses as they are; by default each estimate is first moved "
                        "onto the table as the loop's estimator does (its fixed-camera gap)")
    g.add_argument("--replay", action="store_true",
                   help="records without err_t_table/err_r_obj: replay their episodes' resets (the run's run.json "
                        "next to them) to measure the errors")
    g.add_argument("--prediction-out", type=Path, metavar="DIR",
                   help="where prediction.json, prediction.md and prediction.png go (default: <out>/prediction)")
    p.set_defaults(handler=_run_cli)


def _run_map(args: argparse.Namespace) -> int:
    from ycb_grasp.tools.tolerance import map_config, run_map
    from ycb_grasp.tools.tolerance_grid import ToleranceGrid
    from ycb_grasp.tools.tolerance_report import MAP_FILE, TABLE_FILE

    grid = ToleranceGrid(objects=tuple(args.objects or ()), axes=tuple(args.axes),
                         magnitudes_mm=tuple(args.magnitudes_mm), magnitudes_deg=tuple(args.magnitudes_deg),
                         episodes_per_cell=args.episodes_per_cell, baseline_episodes=args.baseline_episodes,
                         seed=args.seed)
    config = map_config(args.control_mode, tuple(args.num_objects) if args.num_objects else None,
                        tuple(args.camera_size), args.render_quality, args.scenario)
    with backend_session(args):
        summary = run_map(config, grid, args.out, workers=args.workers, resume=args.resume,
                          progress=not args.no_progress, backend=args.backend, ray_address=args.ray_address)
    n = len(grid.plan())
    print(f"tolerance map of {len(summary['objects'])} object(s), {n} episodes: {args.out / MAP_FILE}, "
          f"{args.out / TABLE_FILE}, {args.out / 'curves'}/")
    return 0


def _run_predict(args: argparse.Namespace) -> int:
    from ycb_grasp.tools.tolerance_predict import predict_runs

    if args.errors_csv is not None and args.dataset is None:
        raise ValueError("--errors-csv needs --dataset (the BOP dataset it was evaluated on)")
    if args.dataset is not None and args.errors_csv is None:
        raise ValueError("--dataset only applies with --errors-csv")
    out = args.prediction_out or args.out / "prediction"
    check_output_folder(out, "--prediction-out")
    from ycb_grasp.estimators.support_plane import DEFAULT_MAX_GAP

    result = predict_runs(args.out, args.predict, out, errors_csv=args.errors_csv, dataset=args.dataset,
                          split=args.split, score_threshold=args.score_threshold, replay=args.replay, workers=args.workers,
                          progress=not args.no_progress, plane_gap=DEFAULT_MAX_GAP if args.support_plane else None)
    for label, run in result["runs"].items():
        t = run["overall"]
        print(f"{label}: predicted {100 * t['predicted']:.1f} %, measured {100 * t['measured']:.1f} % "
              f"({t['episodes']} episodes, errors from {run['errors_from']})")
    print(f"-> {out / 'prediction.md'}, {out / 'prediction.json'}, {out / 'prediction.png'}")
    return 0


def _run_cli(args: argparse.Namespace) -> int:
    check_output_folder(args.out)
    if args.predict:
        return _run_predict(args)
    for flag in ("errors_csv", "dataset", "prediction_out"):
        if getattr(args, flag) is not None:
            raise ValueError(f"--{flag.replace('_', '-')} only applies with --predict")
    if args.replay:
        raise ValueError("--replay only applies with --predict")
    return _run_map(args)
