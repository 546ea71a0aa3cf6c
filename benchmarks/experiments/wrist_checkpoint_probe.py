"""Probe: the second look with another checkpoint for the wrist camera's images.

The scripted policy's second look (``fusion=covariance``) on seeded episodes, where the fixed camera's
images go to the shipped checkpoint and the wrist camera's looks to ``--wrist-checkpoint`` (e.g. a
fine-tune trained on more wrist views). Writes ``<out>/episodes.jsonl`` (the records of ``ycb-grasp
evaluate --second-look``), to pair with a one-look run on the same seeds. Dev seeds only.

    python benchmarks/experiments/wrist_checkpoint_probe.py --wrist-checkpoint RUN/train/1_all_terms \
        --fusion-calibration CAL.json --scenario clutter --episodes 126 --seed 10000 --out DIR
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ycb_grasp.estimators.base import PoseEstimator
from ycb_grasp.estimators.learned import YOLOPoseEstimator
from ycb_grasp.tools.episodes import EpisodeConfig, EpisodeRunner, EstimatorSpec, PolicySpec


class PerCameraEstimator(PoseEstimator):
    """``scene`` for the fixed camera's images, ``wrist`` for those estimated under a view (the wrist looks)."""

    name = "per-camera"

    def __init__(self, scene: PoseEstimator, wrist: PoseEstimator) -> None:
        self.scene, self.wrist = scene, wrist

    def bind(self, env) -> None:
        self.scene.bind(env)
        self.wrist.bind(env)

    def estimate(self, rgb, K):
        if self.view_T_world_cam is None:
            return self.scene.estimate(rgb, K)
        with self.wrist.view(self.view_T_world_cam):
            return self.wrist.estimate(rgb, K)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--wrist-checkpoint", required=True)
    ap.add_argument("--fusion-calibration", required=True)
    ap.add_argument("--scenario", default="clutter")
    ap.add_argument("--episodes", type=int, default=126)
    ap.add_argument("--seed", type=int, default=10000)
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    config = EpisodeConfig(scenario=args.scenario, seed=args.seed)
    policy = PolicySpec("scripted", {"second_look": True, "fusion": "covariance",
                                     "fusion_calibration": args.fusion_calibration})
    runner = EpisodeRunner(config, EstimatorSpec("yolopose"), policy)
    perception = runner.env.unwrapped.perception
    perception.estimator = PerCameraEstimator(perception.estimator, YOLOPoseEstimator(args.wrist_checkpoint))
    perception.estimator.bind(runner.env)
    episodes = [config.episode(i) for i in range(args.episodes)]
    recs = runner.run_into(Path(args.out) / "episodes.jsonl", episodes, desc=args.scenario)
    runner.close()
    looks = [look["add"] for r in recs for look in r.get("looks", []) if look.get("add") is not None]
    print(f"{args.scenario}: {sum(r['success'] for r in recs)}/{len(recs)}, wrist looks' mean ADD "
          f"{1000 * np.mean(looks):.1f} mm")


if __name__ == "__main__":
    main()
