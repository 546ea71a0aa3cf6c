"""The detection score threshold of a checkpoint: the one with the best F1 on a held-out BOP split.

A detection is a true positive when its class has a ground-truth object in the image whose
visible box it overlaps with IoU >= 0.5 (each object matched once, highest score first); every
other detection above the threshold is a false positive, every unmatched object a miss. The
protocol calibrates on the ``val`` split (:mod:`yolopose.recipe.protocol`); ``yolopose convert
--score-threshold`` stores the result in the release file.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from yolopose.box_ops import box_iou
from yolopose.data.bop import BopDataset
from yolopose.engine.checkpoint import load
from yolopose.models.inference import predict

THRESHOLDS = tuple(float(t) for t in np.round(np.arange(0.05, 0.96, 0.05), 2))


@dataclass
class Calibration:
    """Precision, recall and F1 per threshold, and the best-F1 row; ``objects`` = annotated instances."""

    rows: list[dict]
    best: dict
    objects: int

    def to_dict(self) -> dict:
        return {"objects": self.objects, "best": self.best, "rows": self.rows}


def _visible_box(obj) -> np.ndarray:
    x, y, w, h = obj.bbox_visib
    return np.array([x, y, x + w, y + h], dtype=np.float64)


def scored_detections(model, samples, progress: bool = True) -> tuple[list[tuple[float, bool]], int]:
    """(score, true positive) of every detection, greedy IoU >= 0.5 matching per class, and the object count."""
    scored, objects = [], 0
    for s in tqdm(samples, desc="calibrate", unit="img", disable=not progress):
        dets = sorted(predict(model, s.load_image(), s.K, score_threshold=0.0), key=lambda d: -d.score)
        objects += len(s.objects)
        if not dets:
            continue
        ious = np.zeros((len(dets), len(s.objects)))
        if s.objects:  # (detections, objects) IoU with the visible boxes, in one call
            ious = box_iou(torch.as_tensor(np.array([d.bbox for d in dets], np.float64)),
                           torch.as_tensor(np.array([_visible_box(o) for o in s.objects])))[0].numpy()
        used: set[int] = set()
        for d, row in zip(dets, ious):
            match = next((i for i, o in enumerate(s.objects)
                          if i not in used and o.obj_id == d.obj_id and row[i] >= 0.5), None)
            if match is not None:
                used.add(match)
            scored.append((d.score, match is not None))
    return scored, objects


def threshold_table(scored: list[tuple[float, bool]], objects: int) -> Calibration:
    """Precision, recall, F1 at each of :data:`THRESHOLDS` (a detection counts when its score is above it)."""
    scores = np.array([s for s, _ in scored], dtype=np.float64)
    tp = np.array([t for _, t in scored], dtype=bool)
    rows = []
    for th in THRESHOLDS:
        keep = scores > th
        hits = int((tp & keep).sum())
        precision, recall = hits / max(int(keep.sum()), 1), hits / max(objects, 1)
        f1 = 2 * precision * recall / max(precision + recall, 1e-9)
        rows.append({"threshold": th, "precision": precision, "recall": recall, "f1": f1})
    return Calibration(rows, max(rows, key=lambda r: r["f1"]), objects)


def calibrate(checkpoint: Path, data: Path, split: str = "val", max_images: int | None = None,
              progress: bool = True) -> Calibration:
    """The best-F1 threshold of ``checkpoint`` on ``data/split`` (its first ``max_images`` images)."""
    samples = list(BopDataset(data, split))[:max_images]
    if not samples:
        raise ValueError(f"{Path(data) / split} holds no images to calibrate on")
    model = load(checkpoint).model
    return threshold_table(*scored_detections(model, samples, progress))
