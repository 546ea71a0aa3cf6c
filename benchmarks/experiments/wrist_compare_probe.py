"""Probe (dev seeds): how good is each candidate pose of the target at a wrist look?

Runs the scripted policy's second look (``fusion=compare``) with ``yolopose --refine
--target-score-threshold 0.15`` on seeded ``clutter`` episodes and, at every wrist look, scores the target's
ADD (against the truth at the look) of: the fixed camera's estimate (``first``, refined in the fixed image),
the same refined again in the wrist image (``first_ref``), the wrist network's own estimate (``wrist_raw``)
and the same refined in the wrist image (``wrist_ref``), with the comparison costs of the two refined poses
(``first_cost``, ``wrist_cost``: the lower one is what ``compare`` keeps). Writes ``<out>/episodes.jsonl``
(the evaluation's records) and ``<out>/looks.jsonl`` (one line per look), and prints the medians.

    python benchmarks/experiments/wrist_compare_probe.py --episodes 42 --seed 10000 --out DIR
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from ycb_grasp import perception
from ycb_grasp.estimators.base import Estimate
from ycb_grasp.observations import pose_errors
from ycb_grasp.sim.camera import invert
from ycb_grasp.tools.episodes import EpisodeConfig, EpisodeRunner, EstimatorSpec, PolicySpec


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=42)
    ap.add_argument("--seed", type=int, default=10000)
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    out = Path(args.out)
    config = EpisodeConfig(scenario="clutter", seed=args.seed)
    runner = EpisodeRunner(config, EstimatorSpec("yolopose", {"refine": True, "target_score_threshold": 0.15}),
                           PolicySpec("scripted", {"second_look": True, "fusion": "compare"}))
    env = runner.env.unwrapped
    est = env.perception.estimator
    looked = perception.Perception.look
    rows = []

    def look(self, camera, rgb, K, T_world_cam, target_obj_id, T_world_target, target_model, vis, hypotheses=None):
        res = looked(self, camera, rgb, K, T_world_cam, target_obj_id, T_world_target, target_model, vis, hypotheses)
        points = self.scoring_points(target_obj_id, target_model)
        T_ct = invert(T_world_cam) @ T_world_target

        def add(e: Estimate | None) -> float | None:
            return None if e is None else float(pose_errors(points, T_ct[:3, :3], T_ct[:3, 3], e)[0])

        est.refine = False  # the wrist network's own estimate
        with est.view(T_world_cam):
            raw = next((e for e in est.estimate(rgb, K) if e.obj_id == target_obj_id), None)
        est.refine = True
        row = {"visib_fract": vis, "wrist_raw": add(raw)}
        plane = est._plane_for(T_world_cam)
        table = None if plane is None else plane[1:]
        first = next((e for e in env.pose_estimates if e.obj_id == target_obj_id), None)
        others = [e for e in res.estimates if e.obj_id != target_obj_id]
        if first is not None:
            T = invert(T_world_cam) @ env.T_world_cam @ np.block([[first.R, first.t[:, None]], [np.zeros((1, 3)), 1.0]])
            start = Estimate(first.obj_id, first.score, T[:3, :3], T[:3, 3])
            r = est._refiner.refine(rgb, K, others + [start], start, est.hull(target_obj_id), T_world_cam, table)
            row.update(first=add(start), first_ref=add(r.estimate), first_cost=r.cost_after)
        if raw is not None:
            r = est._refiner.refine(rgb, K, others + [raw], raw, est.hull(target_obj_id), T_world_cam, table)
            row.update(wrist_ref=add(r.estimate), wrist_cost=r.cost_after)
        rows.append(row)
        return res

    perception.Perception.look = look
    runner.run_into(out / "episodes.jsonl", [config.episode(i) for i in range(args.episodes)], desc="probe")
    (out / "looks.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    for key in ("first", "first_ref", "wrist_raw", "wrist_ref"):
        v = np.array([r[key] for r in rows if r.get(key) is not None])
        print(f"{key}: {len(v)} looks, median ADD {1000 * np.median(v):.1f} mm, under 10 mm {(v < 0.01).sum()}")
    both = [min((r["first_cost"], r["first_ref"]), (r["wrist_cost"], r["wrist_ref"]))[1] for r in rows
            if r.get("first_ref") is not None and r.get("wrist_ref") is not None]
    print(f"the lower-cost of first_ref and wrist_ref: {len(both)} looks, median ADD {1000 * np.median(both):.1f} mm")


if __name__ == "__main__":
    main()
