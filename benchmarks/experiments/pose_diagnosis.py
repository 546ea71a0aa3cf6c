"""Which part of a checkpoint's pose fails: the class, the keypoints, RotEst or the translation.

The Table-1 AUCs score the best-scoring query of each class; this splits what stands behind them.
On images of a BOP split, every annotated object is Hungarian-matched to a query (the training
matcher), and for the matched queries it reports:

* ``top_is_matched``: the fraction whose class's best-scoring query is the matched one (else the
  evaluation scores another query for that object: a classification or duplicate failure);
* ``keypoint_px``: the median mean-absolute keypoint error, pixels of the network input;
* ``rotest_deg`` / ``epnp_deg``: the median rotation error of RotEst, and of RANSAC EPnP on the same
  predicted keypoints (objects without a symmetry only);
* ``t_code``: the median absolute error of each translation code component (u/W, v/H, z code);
* with ``--rotest FILE`` (``yolopose pretrain-rotest``), ``file_rotest_deg``: that RotEst on the
  same predicted keypoints.

    python benchmarks/experiments/pose_diagnosis.py --checkpoint RUN --data DATA/dev [--rotest F] --out DIR
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from yolopose import YOLOPose
from yolopose.data.dataset import open_datasets
from yolopose.engine.rotest_pretrain import build_rotest, geodesic_degrees, load_rotest_weights
from yolopose.engine.matched import matched_batches
from yolopose.geometry.pnp import PnPError, solve_ibb_epnp
from yolopose.models.heads import class_probabilities


def diagnose(checkpoint: Path, split: Path, images: int, rotest_file: Path | None = None) -> dict:
    model = YOLOPose.from_pretrained(checkpoint).eval()
    data = open_datasets([split], model.config)
    H, W = model.config.image_size
    symmetric = data.objects.symmetric_mask(model.config.num_classes)
    rows = {"top_is_matched": [], "keypoint_px": [], "t_code": []}
    kp, R_true, R_rotest, R_epnp = [], [], [], []
    for matched in matched_batches(model, data, images):
        out = matched.outputs
        scores = class_probabilities(out["pred_logits"].float(), model.config.loss.class_loss)  # (B, N, C)
        for b, q, j in matched.pairs():
            t, meta = matched.targets[b], matched.metas[b]
            label = int(t["labels"][j])
            rows["top_is_matched"].append(int(scores[b, :, label].argmax()) == q)
            rows["keypoint_px"].append(float((out["pred_keypoints"][b, q] - t["keypoints"][j]).abs().mean() * W))
            rows["t_code"].append((out["pred_translation"][b, q] - t["translation"][j]).abs().numpy())
            if symmetric[label]:
                continue
            K = meta["K"].copy()
            K[:2] *= np.array([[W / meta["image_hw"][1]], [H / meta["image_hw"][0]]])  # at the network's size
            kp.append(out["pred_keypoints"][b, q])
            R_true.append(t["rotation"][j])
            R_rotest.append(out["pred_rotation"][b, q])
            try:
                R_epnp.append(torch.as_tensor(solve_ibb_epnp((kp[-1] * kp[-1].new_tensor([W, H])).numpy(),
                                                             data.objects.extents[label + 1], K).R, dtype=torch.float32))
            except PnPError:
                R_epnp.append(None)
    R_true_t = torch.stack(R_true)
    epnp = [float(geodesic_degrees(r, g)) for r, g in zip(R_epnp, R_true) if r is not None]
    result = {"checkpoint": str(checkpoint), "split": split.name, "images": min(images, len(data)), "objects": len(rows["keypoint_px"]),
              "asymmetric_objects": len(R_true), "top_is_matched": float(np.mean(rows["top_is_matched"])),
              "keypoint_px": float(np.median(rows["keypoint_px"])),
              "t_code": np.median(np.stack(rows["t_code"]), 0).round(4).tolist(),
              "rotest_deg": float(geodesic_degrees(torch.stack(R_rotest), R_true_t).median()),
              "epnp_deg": float(np.median(epnp)) if epnp else None, "epnp_failed": sum(r is None for r in R_epnp)}
    if rotest_file is not None:
        rotest = build_rotest(model.config).eval()
        load_rotest_weights(rotest, rotest_file)
        with torch.no_grad():
            result["file_rotest_deg"] = float(geodesic_degrees(rotest(torch.stack(kp)), R_true_t).median())
        result["rotest_file"] = str(rotest_file)
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--checkpoint", type=Path, nargs="+", required=True, help="checkpoints or run folders")
    parser.add_argument("--data", type=Path, required=True, help="a BOP split folder, e.g. DATA/dev")
    parser.add_argument("--images", type=int, default=48, help="images, spread evenly over the split")
    parser.add_argument("--rotest", type=Path, default=None, help="a yolopose pretrain-rotest file to score too")
    parser.add_argument("--out", type=Path, required=True, help="folder of pose_diagnosis.{json,md}")
    args = parser.parse_args(argv)
    torch.manual_seed(0)
    results = [diagnose(c, args.data, args.images, args.rotest) for c in args.checkpoint]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "pose_diagnosis.json").write_text(json.dumps(results, indent=1) + "\n")
    lines = [f"Matched queries on {results[0]['images']} `{args.data.name}` images (Hungarian against the annotations).", "",
             "| checkpoint | best query of the class is the matched one | keypoint error px | RotEst deg | EPnP deg |"
             + (" file RotEst deg |" if args.rotest else "") + " t code (u/W, v/H, z) |",
             "|---|---:|---:|---:|---:|" + ("---:|" if args.rotest else "") + "---|"]
    for r in results:
        lines.append(f"| `{Path(r['checkpoint']).name}` | {100 * r['top_is_matched']:.0f} % | {r['keypoint_px']:.1f} | "
                     f"{r['rotest_deg']:.1f} | {r['epnp_deg']:.1f} |" + (f" {r['file_rotest_deg']:.1f} |" if args.rotest else "")
                     + f" {' / '.join(f'{v:.3f}' for v in r['t_code'])} |")
    (args.out / "pose_diagnosis.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
