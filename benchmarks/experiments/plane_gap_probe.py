"""Probe: how far from the table may an estimate be and still be put back onto it, per camera?

The loop's estimator moves an estimate along its viewing ray onto the table plane when its lowest
point lies within ``max_gap`` of it (:mod:`ycb_grasp.estimators.support_plane`, default 0.04 m). The
fusion calibration and the held-out tables score the network alone. This probe replays a ``yolopose
eval`` CSV with the plane applied at several gaps and reports, per gap, the translation errors the
loop would see: the share of estimates moved, the robust depth and lateral sigmas of
:mod:`ycb_grasp.tools.fusion_calibration` and the median and 90th percentile translation error
(mm). Objects of these renders rest on the table (clutter piles may lean), so the plane is the truth
for most of them; a gap that is too wide moves leaning or stacked ones wrongly.

    python benchmarks/experiments/plane_gap_probe.py --dataset DATA --split dev_wrist --csv CSV \
        --gaps 0 0.04 0.06 0.08 0.1 0.15 --out DIR

Run it on ``dev`` splits only: the gap chosen here is then calibrated and tested elsewhere.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from ycb_grasp.estimators.support_plane import refine_on_plane
from ycb_grasp.tools.fusion_calibration import NORMAL_MAD, RAYLEIGH_MEDIAN


def records(csv: str, dataset: str, split: str, score_threshold: float) -> list[dict]:
    """Per annotated object: truth and best estimate in the camera frame, the camera pose and the object id."""
    from yolopose.data.bop import BopDataset
    from yolopose.data.bop_results import read_bop_csv

    best = {}
    for e in read_bop_csv(csv):
        key = (e.scene_id, e.im_id, e.obj_id)
        if e.score >= score_threshold and (key not in best or e.score > best[key].score):
            best[key] = e
    out, cams = [], {}
    for s in BopDataset(dataset, split):
        if s.scene_id not in cams:
            cams[s.scene_id] = json.loads((Path(dataset) / split / f"{s.scene_id:06d}" / "scene_camera.json").read_text())
        cam = cams[s.scene_id][str(s.im_id)]
        R_wc = np.asarray(cam["cam_R_w2c"], dtype=np.float64).reshape(3, 3)
        t_wc = np.asarray(cam["cam_t_w2c"], dtype=np.float64) / 1000.0
        T_world_cam = np.eye(4)
        T_world_cam[:3, :3], T_world_cam[:3, 3] = R_wc.T, -R_wc.T @ t_wc
        for obj in s.objects:
            est = best.get((s.scene_id, s.im_id, obj.obj_id))
            if est is not None:
                out.append({"obj_id": obj.obj_id, "t_true": np.asarray(obj.t, dtype=np.float64),
                            "R": np.asarray(est.R, dtype=np.float64), "t": np.asarray(est.t, dtype=np.float64),
                            "T_world_cam": T_world_cam})
    return out


def summary(recs: list[dict], hulls: dict[int, np.ndarray], gap: float) -> dict:
    depth, lateral, norm, moved = [], [], [], 0
    for r in recs:
        t = refine_on_plane(r["R"], r["t"], hulls[r["obj_id"]], r["T_world_cam"], 0.0, max_gap=gap) if gap > 0 else r["t"]
        moved += int(not np.array_equal(t, r["t"]))
        e, ray = t - r["t_true"], r["t_true"] / np.linalg.norm(r["t_true"])
        d = float(e @ ray)
        depth.append(d)
        lateral.append(float(np.linalg.norm(e - d * ray)))
        norm.append(float(np.linalg.norm(e)))
    depth, norm = np.array(depth), np.array(norm)
    return {"gap_m": gap, "estimates": len(recs), "moved": moved,
            "depth_sigma_mm": 1000 * NORMAL_MAD * float(np.median(np.abs(depth))),
            "depth_bias_mm": 1000 * float(np.median(depth)),
            "lateral_sigma_mm": 1000 * float(np.median(lateral)) / RAYLEIGH_MEDIAN,
            "median_error_mm": 1000 * float(np.median(norm)), "p90_error_mm": 1000 * float(np.percentile(norm, 90))}


def main() -> None:
    from ycb_grasp.bop.models import load_model

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--split", required=True)
    ap.add_argument("--csv", required=True)
    ap.add_argument("--gaps", type=float, nargs="+", default=[0.0, 0.04, 0.06, 0.08, 0.10, 0.15])
    ap.add_argument("--score-threshold", type=float, default=0.3)
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    recs = records(args.csv, args.dataset, args.split, args.score_threshold)
    hulls = {i: np.asarray(load_model(i).trimesh().convex_hull.vertices) for i in {r["obj_id"] for r in recs}}
    rows = [summary(recs, hulls, g) for g in args.gaps]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{args.split}.json").write_text(json.dumps({"split": args.split, "csv": Path(args.csv).name, "rows": rows},
                                                       indent=1))
    lines = [f"{args.split} ({rows[0]['estimates']} estimates, score >= {args.score_threshold})", "",
             "| max gap (m) | moved | depth sigma | depth bias | lateral sigma | median error | p90 error |",
             "|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['gap_m']:.2f} | {r['moved']} | {r['depth_sigma_mm']:.1f} | {r['depth_bias_mm']:+.1f} | "
                     f"{r['lateral_sigma_mm']:.1f} | {r['median_error_mm']:.1f} | {r['p90_error_mm']:.1f} |")
    (out / f"{args.split}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
