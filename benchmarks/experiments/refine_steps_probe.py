"""Probe: the render-and-compare refiner's step schedule and window, on dev seeds.

Runs ``yolopose --refine`` episodes in one process with
:data:`ycb_grasp.estimators.render_compare.STEPS` (and optionally ``WINDOW``) replaced, and writes
``<out>/episodes.jsonl`` (the records of ``ycb-grasp evaluate``), to pair with a plain run on the same seeds.
Dev seeds only::

    python benchmarks/experiments/refine_steps_probe.py --steps "6,0.006;3,0.003;1.5,0.0015" \
        --scenario clutter --episodes 126 --seed 10000 --out DIR
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ycb_grasp.estimators import render_compare
from ycb_grasp.tools.episodes import EpisodeConfig, EpisodeRunner, EstimatorSpec


def parse_steps(text: str) -> tuple[tuple[float, float], ...]:
    """``"6,0.006;3,0.003"`` -> ((6.0, 0.006), (3.0, 0.003)): (degrees, metres) per level."""
    try:
        steps = tuple((float(d), float(m)) for d, m in (level.split(",") for level in text.split(";")))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"--steps wants 'deg,m;deg,m;...', got {text!r}") from err
    if not steps or any(d <= 0 or m <= 0 for d, m in steps):
        raise argparse.ArgumentTypeError(f"--steps wants positive steps, got {text!r}")
    return steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=parse_steps, required=True, help="levels 'deg,m;deg,m;...', coarse to fine")
    ap.add_argument("--window", type=int, default=None, help="window side in pixels (default: the module's)")
    ap.add_argument("--scenario", default="clutter")
    ap.add_argument("--episodes", type=int, default=126)
    ap.add_argument("--seed", type=int, default=10000)
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    render_compare.STEPS = args.steps
    if args.window is not None:
        render_compare.WINDOW = args.window
    config = EpisodeConfig(scenario=args.scenario, seed=args.seed)
    runner = EpisodeRunner(config, EstimatorSpec("yolopose", {"refine": True}))
    episodes = [config.episode(i) for i in range(args.episodes)]
    records = runner.run_into(Path(args.out) / "episodes.jsonl", episodes, desc="refine")
    runner.close()
    print(f"success {sum(r['success'] for r in records)}/{len(records)}")


if __name__ == "__main__":
    main()
