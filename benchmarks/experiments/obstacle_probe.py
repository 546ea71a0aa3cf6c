"""Probe: in piles, is it the target's estimate or its neighbours' that fails the grasp?

The scripted policy plans on the target's estimate and avoids the other estimates as obstacles.
With an image-based estimator both are wrong, and neighbours it missed are not avoided at all. This
probe replays seeded episodes with yolopose's estimates and swaps one part for the ground truth:

* ``obstacles=truth``: yolopose's target estimate, every other spawned object at its true pose;
* ``target=truth``: the true target pose, yolopose's estimates (and misses) of the others.

It writes ``<out>/<variant>/episodes.jsonl`` (the records of ``ycb-grasp evaluate``), so the runs pair
with a plain ``ycb-grasp evaluate --estimator yolopose`` on the same seeds. Dev seeds only.

    python benchmarks/experiments/obstacle_probe.py --scenario clutter --episodes 126 --seed 10000 \
        --variants obstacles=truth target=truth --out DIR
"""

from __future__ import annotations

import argparse
from pathlib import Path


from ycb_grasp.estimators.base import Estimate
from ycb_grasp.estimators.oracle import OracleEstimator
from ycb_grasp.policies.api import ScriptedPolicy
from ycb_grasp.tools.episodes import EpisodeConfig, EpisodeRunner, EstimatorSpec

VARIANTS = ("obstacles=truth", "target=truth")


class SwappingPolicy(ScriptedPolicy):
    """The scripted policy on estimates with one part replaced by the ground truth (see the module docstring)."""

    def __init__(self, variant: str) -> None:
        super().__init__()
        self.variant = variant
        self.oracle = OracleEstimator()

    def reset(self, env, obs) -> None:
        u = env.unwrapped
        p = u.perception
        self.oracle.bind(env)
        truth = {e.obj_id: e for e in self.oracle.ground_truth()}
        target_id = u.target_obj_id
        if self.variant == "obstacles=truth":
            p.estimates = [p.target_estimate] + [e for i, e in truth.items() if i != target_id]
        else:
            t = truth[target_id]
            true_target = Estimate(t.obj_id, p.target_estimate.score, t.R, t.t)
            p.estimates = [true_target] + [e for e in p.estimates if e.obj_id != target_id]
            p.target_estimate = true_target
        super().reset(env, obs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="clutter")
    ap.add_argument("--episodes", type=int, default=126)
    ap.add_argument("--seed", type=int, default=10000)
    ap.add_argument("--variants", nargs="+", choices=VARIANTS, default=list(VARIANTS))
    ap.add_argument("--refine", action="store_true", help="yolopose with render-and-compare refinement (--refine)")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    kwargs = {"refine": True} if args.refine else {}
    config = EpisodeConfig(scenario=args.scenario, seed=args.seed)
    for variant in args.variants:
        runner = EpisodeRunner(config, EstimatorSpec("yolopose", kwargs))
        runner.policy = SwappingPolicy(variant)
        episodes = [config.episode(i) for i in range(args.episodes)]
        recs = runner.run_into(Path(args.out) / variant / "episodes.jsonl", episodes, desc=variant,
                               label=f"{runner.spec.label}[{variant}]")
        runner.close()
        print(f"{variant}: {sum(r['success'] for r in recs)}/{len(recs)}")


if __name__ == "__main__":
    main()
