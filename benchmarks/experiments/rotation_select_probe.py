"""Probe: can the network's own keypoints tell a wrong RotEst rotation from a right one?

Each detection carries two rotations: RotEst's (the pose the loop uses) and the one EPnP recovers from
its 32 predicted IBB keypoints (the paper's ablation). This probe scores both on a rendered split and
checks rules that pick one per detection by how well its pose reprojects the keypoints (the mean pixel
distance between the predicted keypoints and the box keypoints projected under the pose, both with the
head's translation). It reports, per rule, the share of gross rotation errors (> 30 deg, symmetries
reduced) and the AUC of ADD(-S) over the matched objects.

    python benchmarks/experiments/rotation_select_probe.py --data RUN/data --split dev_clutter --images 100

Dev splits only.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from tqdm import tqdm

RULES = ("rotest", "epnp", "lower_residual", "rotest_unless_2x")


def main() -> None:
    from yolopose.data.bop import BopDataset
    from yolopose.geometry.keypoints import ibb_keypoints_3d, project
    from yolopose.geometry.metrics import add, add_s, vocap_auc
    from yolopose.geometry.pnp import PnPError, solve_ibb_epnp
    from yolopose.models.inference import predict
    from ycb_grasp.estimators.learned import YOLOPoseEstimator
    from ycb_grasp.tools.tolerance_predict import reduced, symmetries
    from PIL import Image
    from scipy.spatial.transform import Rotation

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", required=True)
    ap.add_argument("--images", type=int, default=100)
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--out", default=None, help="write the per-rule summary JSON here")
    args = ap.parse_args()
    est = YOLOPoseEstimator(args.checkpoint, support_plane=False)
    samples = list(BopDataset(args.data, args.split))[: args.images]
    rows = []
    for s in tqdm(samples, desc=args.split):
        rgb = np.asarray(Image.open(s.image_path).convert("RGB"))
        dets = predict(est.model, rgb, s.K, score_threshold=est.score_threshold)
        best = {}
        for d in dets:
            if d.obj_id not in best or d.score > best[d.obj_id].score:
                best[d.obj_id] = d
        for obj in s.objects:
            d = best.get(obj.obj_id)
            if d is None:
                continue
            ext = est.extents(obj.obj_id)
            kp3 = ibb_keypoints_3d(ext)
            try:
                R_e = solve_ibb_epnp(d.keypoints, ext, s.K).R
            except PnPError:
                R_e = d.R
            res = {name: float(np.linalg.norm(project(kp3, R, d.t, s.K) - d.keypoints, axis=1).mean())
                   for name, R in (("rotest", d.R), ("epnp", R_e))}
            rows.append({"obj_id": obj.obj_id, "R_true": obj.R, "t_true": obj.t, "t": d.t, "R": {"rotest": d.R, "epnp": R_e},
                         "residual": res})
    syms = symmetries({r["obj_id"] for r in rows})
    ids = {r["obj_id"] for r in rows}
    points = {i: est.object_model(i).vertices[:: max(1, len(est.object_model(i).vertices) // 1000)] for i in ids}
    symmetric = set(syms)

    def pick(rule: str, r: dict) -> str:
        a, b = r["residual"]["rotest"], r["residual"]["epnp"]
        if rule in ("rotest", "epnp"):
            return rule
        if rule == "lower_residual":
            return "rotest" if a <= b else "epnp"
        return "epnp" if a > 2 * b else "rotest"

    summary = {}
    for rule in RULES:
        gross, errs, angles = 0, [], []
        for r in rows:
            R = r["R"][pick(rule, r)]
            rv = Rotation.from_matrix(r["R_true"].T @ R).as_rotvec()
            angle = np.degrees(np.linalg.norm(reduced(rv, r["obj_id"], syms)))
            gross += angle > 30
            angles.append(angle)
            f = add_s if r["obj_id"] in symmetric else add
            errs.append(f(points[r["obj_id"]], r["R_true"], r["t_true"], R, r["t"]))
        summary[rule] = {"matched": len(rows), "gross_rotation_errors": int(gross), "median_rotation_error_deg":
                         float(np.median(angles)), "auc_add_s_or_add": float(vocap_auc(errs))}
        print(f"{rule:18s} matched {len(rows)}  rotation > 30 deg: {gross:3d}  median {np.median(angles):.1f} deg  "
              f"AUC ADD(-S) {vocap_auc(errs):.1f}")
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"split": args.split, "images": len(samples), "rules": summary}, f, indent=1)


if __name__ == "__main__":
    main()
