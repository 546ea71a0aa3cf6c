"""``ycb-grasp evaluate``: the command line of :mod:`ycb_grasp.tools.evaluate` and :mod:`ycb_grasp.tools.report`.

Kept apart from those modules so that ``ycb-grasp --help`` does not import MuJoCo or torch
(:mod:`ycb_grasp.estimators` imports neither until a YOLOPose estimator is built).
"""

from __future__ import annotations

import argparse
import inspect
from pathlib import Path

from ycb_grasp.choices import CAMERA_WH, CONTROL_MODES, RENDER_PRESETS, SCENARIOS
from ycb_grasp.estimators import estimator_names
from ycb_grasp.estimators.registry import REGISTRY as ESTIMATOR_REGISTRY
from ycb_grasp.tools.backends import add_backend_arguments, backend_session
from yolopose.paths import check_output_folder

DEFAULT_SWEEP_LEVELS = (0.0, 0.005, 0.01, 0.02, 0.04)


def _sweepable() -> list[str]:
    return [n for n in ESTIMATOR_REGISTRY.names() if ESTIMATOR_REGISTRY.sweep_argument(n)]


def add_subcommand(subparsers: argparse._SubParsersAction) -> None:
    """Register ``ycb-grasp evaluate``."""
    p = subparsers.add_parser(
        "evaluate", help="closed-loop grasp success of the scripted policy on estimated poses",
        description="Runs seeded episodes (episode i: seed S+i, target objects[i mod n]) in which the scripted "
                    "grasp policy sees only the estimator's pose of the target, and records per episode the "
                    "pose error and the outcome (<out>/<label>/episodes.jsonl, appended as episodes finish). "
                    "Writes a per-object table per run and, over every run in --out, summary.md/json and the "
                    "plots success_by_estimator.png, success_vs_add.png and noise_sweep.png.",
    )
    p.add_argument("--estimator", choices=estimator_names(), default="yolopose", metavar="NAME",
                   help="pose source, any registered estimator (installed: %(choices)s; default: yolopose, the "
                        "shipped checkpoint); plugins register in the entry-point group ycb_grasp.estimators")
    p.add_argument("--estimator-arg", dest="estimator_args", action="append", default=[], metavar="KEY=VALUE",
                   help="keyword argument of the estimator (VALUE parsed as JSON, else kept as a string); repeatable")
    for option, owners in ESTIMATOR_REGISTRY.all_options().values():
        default = ESTIMATOR_REGISTRY.parameters(owners[0])[option.kwarg].default
        option.add_to(p, owners, None if option.const is not None or default is inspect.Parameter.empty else default)
    p.add_argument("--sweep", action="store_true",
                   help="one run per level of --sweep-levels of the estimator's swept argument (same episodes; "
                        "estimators that declare one: " + ", ".join(_sweepable()) + ")")
    p.add_argument("--sweep-levels", type=float, nargs="+", default=list(DEFAULT_SWEEP_LEVELS), metavar="V",
                   help=f"--sweep: the levels (default: {' '.join(map(str, DEFAULT_SWEEP_LEVELS))})")
    p.add_argument("--episodes", type=int, default=42, metavar="N", help="episodes per run (default: 42)")
    p.add_argument("--objects", nargs="+", metavar="OBJ",
                   help="objects by names, short names (mug), YCB codes (025) or obj_ids (14); scenes draw from them and episodes cycle through "
                        "them as targets (default: all 21)")
    p.add_argument("--scenario", default="pick", metavar="NAME",
                   help="task preset (built in: " + ", ".join(SCENARIOS) + "; plugins register in the entry-point group "
                        "ycb_grasp.scenarios; default: pick), or clear: the clear-the-table task (YCBClear-v0, one "
                        "record per scene); runs of a scenario other than pick go to --out/NAME/")
    p.add_argument("--ordering", nargs="+", choices=("nearest_first", "random"), default=["nearest_first"],
                   help="--scenario clear: which object each attempt targets, one run per scene and ordering "
                        "(default: nearest_first)")
    p.add_argument("--scenes", type=int, default=20, metavar="N", help="--scenario clear: the first N of the 20 scenes")
    p.add_argument("--scene-seed", type=int, metavar="S",
                   help="--scenario clear: a fresh set of 20 scenes drawn by the same procedure from seed S "
                        "(default: the stored set)")
    p.add_argument("--retries", type=int, default=0, metavar="K",
                   help="--scenario clear: extra attempts per object after a failed one (default: 0)")
    p.add_argument("--num-objects", nargs=2, type=int, metavar=("LO", "HI"),
                   help="objects per scene, inclusive range within 1..10 (default: the scenario's; pick: "
                        "1..min(5, #objects))")
    p.add_argument("--target-visibility-below", type=float, metavar="V",
                   help="run only episodes whose target is less than V visible in the fixed camera's image (0..1]: "
                        "the scenario's episodes are screened in order (a reset each) and the first --episodes "
                        "that qualify run; runs go to --out/<scenario>-visib<V>/ (e.g. clutter 0.9: about one "
                        "episode in ten)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of episode 0 (default: 0)")
    p.add_argument("--control-mode", choices=CONTROL_MODES, default="ee_delta",
                   help="ee_delta: closed-loop scripted state machine (default); grasp: one grasp primitive")
    p.add_argument("--policy", default="scripted", metavar="NAME",
                   help="what acts on the estimates, any registered policy (built in: scripted, the default; sb3, a "
                        "stable-baselines3 model file, grasp mode); plugins register in the entry-point group "
                        "ycb_grasp.policies")
    p.add_argument("--policy-arg", dest="policy_args", action="append", default=[], metavar="KEY=VALUE",
                   help="keyword argument of the policy, e.g. path=runs/ppo/oracle/model.zip (JSON, else a string); "
                        "repeatable")
    p.add_argument("--second-look", action="store_true",
                   help="the scripted policy looks again with a wrist camera at the pre-grasp pose, fuses that "
                        "estimate with the first one and re-plans (its settings: --policy-arg fusion=weighted|best|"
                        "last|covariance, fusion_calibration=FILE (from calibrate-fusion; covariance needs it), "
                        "min_score=P, max_looks=N, defer=false, rescue=true: also look when the fixed camera "
                        "missed the target or no grasp fits its estimate; the run is labelled "
                        "<estimator>+second_look...)")
    p.add_argument("--camera-size", nargs=2, type=int, default=CAMERA_WH, metavar=("W", "H"),
                   help=f"camera image the estimator sees (default: {CAMERA_WH[0]} {CAMERA_WH[1]})")
    p.add_argument("--render-quality", choices=RENDER_PRESETS, default="fast",
                   help="render preset of that image (default: fast)")
    p.add_argument("--video", type=int, default=0, metavar="N",
                   help="write MP4 replays of the first N episodes (estimate and truth drawn over the camera image) to "
                        "<run>/videos/ (default: 0)")
    p.add_argument("--workers", type=int, default=1, metavar="W",
                   help="worker processes, or Ray actors with --backend ray (default: 1)")
    add_backend_arguments(p)
    p.add_argument("--out", type=Path, default=Path("eval_results"), metavar="DIR",
                   help="results folder, one sub-folder per estimator run (default: ./eval_results)")
    p.add_argument("--resume", action="store_true", help="continue the runs in --out, skipping finished episodes")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(handler=_run_cli)


def parse_estimator_args(items: list[str], flag: str = "--estimator-arg") -> dict:
    """``--estimator-arg KEY=VALUE`` items (or another ``flag``'s) -> kwargs (JSON values, else strings);
    ``ValueError`` naming the flag."""
    import json

    kwargs = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key.isidentifier():
            raise ValueError(f"{flag} expects KEY=VALUE with a Python identifier as KEY, got {item!r}")
        try:
            kwargs[key] = json.loads(raw)
        except json.JSONDecodeError:
            kwargs[key] = raw
    return kwargs


def estimator_specs(args: argparse.Namespace) -> list:
    """The runs the arguments ask for (one, or one per sweep level); raises ValueError on inconsistent flags.

    The estimator's declared options (``cli_options``) and ``--estimator-arg`` items become its keyword
    arguments; a declared flag of another estimator is refused.
    """
    from ycb_grasp.tools.episodes import EstimatorSpec

    name = args.estimator
    own = {o.flag for o in ESTIMATOR_REGISTRY.options(name)}
    kwargs, stray = {}, []
    for flag, (option, owners) in ESTIMATOR_REGISTRY.all_options().items():
        value = getattr(args, option.dest)
        if value is None:
            continue
        if flag in own:
            kwargs[option.kwarg] = value
        else:
            stray.append(f"{flag} (of {', '.join(owners)})")
    if stray:
        raise ValueError(f"{'; '.join(stray)} {'does' if len(stray) == 1 else 'do'} not apply to --estimator {name}")
    kwargs.update(parse_estimator_args(args.estimator_args))
    if not args.sweep:
        return [EstimatorSpec(name, kwargs)]
    swept = ESTIMATOR_REGISTRY.sweep_argument(name)
    if swept is None:
        raise ValueError(f"--sweep needs an estimator that declares a swept argument ({', '.join(_sweepable())}); "
                         f"{name} declares none")
    if len(set(args.sweep_levels)) != len(args.sweep_levels):
        raise ValueError(f"--sweep-levels repeats a level: {args.sweep_levels}")
    return [EstimatorSpec(name, {**kwargs, swept: level}) for level in sorted(args.sweep_levels)]


def _run_cli(args: argparse.Namespace) -> int:
    check_output_folder(args.out)
    if args.video < 0:
        raise ValueError(f"--video must be >= 0 (episodes to replay), got {args.video}")
    from ycb_grasp.tools.episodes import EpisodeConfig, run_name
    from ycb_grasp.tools.evaluate import evaluate
    from ycb_grasp.tools.leaderboard import write_leaderboard
    from ycb_grasp.tools.report import object_table, write_report

    if args.scenario == "clear":
        return _run_clear(args)
    objects = tuple(args.objects) if args.objects else ()
    config = EpisodeConfig(objects=objects, num_objects=tuple(args.num_objects) if args.num_objects else None,
                           seed=args.seed, control_mode=args.control_mode, camera_size=tuple(args.camera_size),
                           render_settings=args.render_quality, scenario=args.scenario,
                           target_visibility_below=args.target_visibility_below)
    specs = estimator_specs(args)
    policy = policy_spec(args)
    with backend_session(args):  # one Ray instance for every run of a sweep
        for spec in specs:
            records = evaluate(config, spec, args.episodes, args.out, workers=args.workers, resume=args.resume,
                               progress=not args.no_progress, backend=args.backend, ray_address=args.ray_address,
                               policy=policy, videos=args.video)
            t = object_table(records)["total"]
            print(f"{run_name(spec, policy)}: success {t['successes']}/{t['episodes']} = {t['success_rate']:.1f} % "
                  f"(95 % CI {t['ci95'][0]:.1f}-{t['ci95'][1]:.1f}), detected {t['detection_rate']:.1f} %, "
                  f"estimator {t['mean_latency_ms']:.1f} ms/frame -> {config.run_folder(args.out, run_name(spec, policy))}"
                  "/table.md")
    folder = config.run_folder(args.out, "x").parent  # the scenario's folder of runs
    summary = write_report(folder)
    print(f"summary of {len(summary['runs'])} run(s) on {summary['common_episodes']} common episodes: "
          f"{folder / 'summary.md'}; plots: " + ", ".join(f for f in summary["files"] if f.endswith(".png")))
    board = write_leaderboard(args.out)
    print(f"leaderboard of {len(board['scenarios'])} scenario(s): {args.out / 'leaderboard.md'}, "
          f"{args.out / 'leaderboard.html'}")
    return 0


def policy_spec(args: argparse.Namespace):
    """The policy of ``--policy`` / ``--policy-arg`` / ``--second-look``; ValueError when they do not fit together."""
    from ycb_grasp.tools.episodes import PolicySpec

    kwargs = parse_estimator_args(args.policy_args, "--policy-arg")
    if args.second_look:
        if args.policy != "scripted":
            raise ValueError(f"--second-look is an option of the scripted policy, not of --policy {args.policy}")
        kwargs["second_look"] = True
        from ycb_grasp.policies.api import make_policy

        make_policy("scripted", **kwargs)  # its settings fail here, before any env is built
    return PolicySpec(args.policy, kwargs)


def _run_clear(args: argparse.Namespace) -> int:
    """``--scenario clear``: the clear-the-table evaluation (:mod:`ycb_grasp.tools.clear_eval`)."""
    from ycb_grasp.tools.clear_eval import ClearConfig
    from ycb_grasp.tools.episodes import run_name
    from ycb_grasp.tools.evaluate import evaluate_clear

    pick_only = [flag for flag, given in (("--objects", args.objects), ("--num-objects", args.num_objects),
                                          ("--control-mode grasp", args.control_mode != "ee_delta"),
                                          ("--video", args.video), ("--sweep", args.sweep),
                                          ("--target-visibility-below", args.target_visibility_below is not None))
                 if given]
    if pick_only:
        raise ValueError(f"{', '.join(pick_only)} {'does' if len(pick_only) == 1 else 'do'} not apply to --scenario "
                         "clear (its scenes are fixed and it runs the grasp primitive)")
    config = ClearConfig(scenes=args.scenes, orderings=tuple(args.ordering), scene_seed=args.scene_seed,
                         retries=args.retries, seed=args.seed, camera_size=tuple(args.camera_size),
                         render_settings=args.render_quality)
    policy = policy_spec(args)
    with backend_session(args):
        for spec in estimator_specs(args):
            records = evaluate_clear(config, spec, args.out, workers=args.workers, resume=args.resume,
                                     progress=not args.no_progress, backend=args.backend,
                                     ray_address=args.ray_address, policy=policy)
            placed = sum(r["placed"] for r in records)
            grasped = sum(r["grasped"] for r in records)
            objects = sum(r["num_objects"] for r in records)
            label = run_name(spec, policy)
            print(f"{label}: pick-and-place {placed}/{objects}, grasp {grasped}/{objects} over {len(records)} "
                  f"scene runs -> {args.out / 'clear' / label}/clear_table.md")
    return 0
