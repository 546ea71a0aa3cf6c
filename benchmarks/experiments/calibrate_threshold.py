"""Detection score threshold of a checkpoint: the one with the best F1 on a held-out BOP split.

A detection is a true positive when its class has a ground-truth object in the image whose
visible box it overlaps with IoU >= 0.5 (each object matched once, highest score first);
every other detection above the threshold is a false positive, every unmatched object a miss.
Prints precision, recall and F1 per threshold and writes them to ``--out`` (JSON); pass the
best one to ``yolopose convert --score-threshold``.

    python benchmarks/experiments/calibrate_threshold.py --checkpoint RUN --data HELDOUT --split val --out calib.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from yolopose.box_ops import box_iou
from yolopose.data.bop import BopDataset
from yolopose.engine.checkpoint import load
from yolopose.models.inference import predict


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """IoU of two xyxy pixel boxes (:func:`yolopose.box_ops.box_iou`)."""
    return float(box_iou(torch.as_tensor(a[None], dtype=torch.float64), torch.as_tensor(b[None], dtype=torch.float64))[0][0, 0])


def scored_detections(model, samples) -> tuple[list[tuple[float, bool]], int]:
    """(score, true positive) of every detection, greedy IoU >= 0.5 matching per class, and the object count."""
    scored, objects = [], 0
    for s in tqdm(samples, desc="predict", unit="img"):
        dets = sorted(predict(model, s.load_image(), s.K, score_threshold=0.0), key=lambda d: -d.score)
        gts = [(o.obj_id, np.array([*o.bbox_visib[:2], o.bbox_visib[0] + o.bbox_visib[2], o.bbox_visib[1] + o.bbox_visib[3]]))
               for o in s.objects]
        objects += len(gts)
        used = set()
        for d in dets:
            match = next((i for i, (oid, box) in enumerate(gts)
                          if i not in used and oid == d.obj_id and iou(d.bbox, box) >= 0.5), None)
            if match is not None:
                used.add(match)
            scored.append((d.score, match is not None))
    return scored, objects


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--checkpoint", type=Path, required=True)
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--split", default="val")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    model = load(args.checkpoint).model
    scored, objects = scored_detections(model, list(BopDataset(args.data, args.split)))
    scores, tp = np.array([s for s, _ in scored]), np.array([t for _, t in scored])
    rows = []
    for th in np.round(np.arange(0.05, 0.96, 0.05), 2):
        keep = scores > th
        hits = int((tp & keep).sum())
        precision, recall = hits / max(int(keep.sum()), 1), hits / max(objects, 1)
        f1 = 2 * precision * recall / max(precision + recall, 1e-9)
        rows.append({"threshold": float(th), "precision": precision, "recall": recall, "f1": f1})
        print(f"score > {th:.2f}: precision {precision:.3f}, recall {recall:.3f}, F1 {f1:.3f}")
    best = max(rows, key=lambda r: r["f1"])
    print(f"best F1 {best['f1']:.3f} at score > {best['threshold']:.2f}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"checkpoint": str(args.checkpoint), "data": str(args.data), "split": args.split,
                                    "objects": objects, "best": best, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
