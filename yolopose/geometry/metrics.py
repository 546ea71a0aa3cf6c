"""6D pose metrics of YCB-Video: ADD, ADD-S, ADD(-S), their AUC and the 0.1 d recall.

All distances are metres; model points are in the model frame (bbox-centred), poses map the
model frame to the camera frame.

* ADD: mean over model points x of ||(R x + t) - (R^ x + t^)||.
* ADD-S: mean over x1 of min over x2 of ||(R x1 + t) - (R^ x2 + t^)|| (nearest neighbour by
  :class:`scipy.spatial.cKDTree`).
* ADD(-S): ADD-S for symmetric classes, ADD otherwise.
* Recall ADD(-S) 0.1d: percentage of instances with ADD(-S) < 0.1 x model diameter.
* AUC: area under the accuracy-threshold curve for thresholds in [0, 0.1] m, computed as in
  the YCB_Video_toolbox of PoseCNN (also used by DenseFusion), ``VOCap``:

  1. errors above 0.1 m become infinite; errors are sorted ascending, d_1 <= ... <= d_n;
  2. the accuracy at d_k is k / n (n counts every instance, the infinite ones too);
  3. finite points only, padded: rec = [0, d_1..d_m, 0.1], prec = [0, 1/n..m/n, m/n];
  4. prec is made non-decreasing (running maximum);
  5. AUC = sum over i where rec changes of (rec_i - rec_{i-1}) * prec_i, divided by 0.1;
     reported x 100, so a perfect estimator scores 100.

  The sum uses the accuracy at the right end of each interval, as the toolbox does.

A ground-truth object the estimator did not detect counts as an infinite error (PoseCNN's
evaluation): it lowers every AUC and recall of its class. The per-class table follows the
paper's Table 1 (rows = classes in obj_id order, ``*`` marks symmetric ones) with a MEAN
row that averages the classes.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

AUC_MAX_THRESHOLD = 0.1  # metres, the YCB-Video curve's upper end
DIAMETER_FRACTION = 0.1  # ADD(-S) < 0.1 d counts as correct


def _transform(points: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(P, 3) model points -> (P, 3) camera-frame points."""
    return points @ np.asarray(R, dtype=np.float64).T + np.asarray(t, dtype=np.float64).reshape(1, 3)


def add(points: np.ndarray, R_gt: np.ndarray, t_gt: np.ndarray, R_pred: np.ndarray, t_pred: np.ndarray) -> float:
    """ADD in metres (points (P, 3) in metres, model frame)."""
    return float(np.linalg.norm(_transform(points, R_gt, t_gt) - _transform(points, R_pred, t_pred), axis=1).mean())


def add_s(points: np.ndarray, R_gt: np.ndarray, t_gt: np.ndarray, R_pred: np.ndarray, t_pred: np.ndarray) -> float:
    """ADD-S in metres: for each ground-truth-posed point the distance to the closest predicted-posed point."""
    dist, _ = cKDTree(_transform(points, R_pred, t_pred)).query(_transform(points, R_gt, t_gt), k=1)
    return float(dist.mean())


def vocap_auc(errors: Iterable[float], max_threshold: float = AUC_MAX_THRESHOLD) -> float:
    """AUC (0..100) of the accuracy-threshold curve over [0, max_threshold] (YCB_Video_toolbox ``VOCap``).

    ``errors`` are per-instance distances in metres; ``inf`` marks a missed detection.
    """
    d = np.sort(np.asarray(list(errors), dtype=np.float64))
    if d.size == 0:
        raise ValueError("no errors given: the AUC of an empty class is undefined")
    if np.isnan(d).any():
        raise ValueError("errors contain NaN; use inf for missed detections")
    accuracy = np.arange(1, d.size + 1) / d.size
    finite = d <= max_threshold
    if not finite.any():
        return 0.0
    rec = np.concatenate([[0.0], d[finite], [max_threshold]])
    prec = np.maximum.accumulate(np.concatenate([[0.0], accuracy[finite], [accuracy[finite][-1]]]))
    i = np.flatnonzero(rec[1:] != rec[:-1]) + 1
    return float(np.sum((rec[i] - rec[i - 1]) * prec[i]) / max_threshold * 100.0)


def recall_below(errors: Iterable[float], threshold: float) -> float:
    """Percentage of errors strictly below ``threshold`` (inf = miss counts as wrong)."""
    e = np.asarray(list(errors), dtype=np.float64)
    if e.size == 0:
        raise ValueError("no errors given: the recall of an empty class is undefined")
    return float((e < threshold).mean() * 100.0)


def short_name(name: str) -> str:
    """``"002_master_chef_can"`` -> ``"master_chef_can"`` (YCB number prefix dropped)."""
    return re.sub(r"^\d+_", "", name)


@dataclass(frozen=True)
class ClassResult:
    """One row of the results table; percentages, None where the class had no instance."""

    obj_id: int
    name: str
    symmetric: bool
    count: int
    auc_add_s: float | None
    auc_add_or_s: float | None
    add_or_s_01d: float | None

    @property
    def label(self) -> str:
        return self.name + ("*" if self.symmetric else "")


COLUMNS = (("auc_add_s", "AUC ADD-S"), ("auc_add_or_s", "AUC ADD(-S)"), ("add_or_s_01d", "ADD(-S) 0.1d"))


@dataclass(frozen=True)
class ResultsTable:
    """Per-class results in the layout of the paper's Table 1, with a MEAN row over classes."""

    rows: tuple[ClassResult, ...]

    def mean(self) -> dict[str, float | None]:
        """Mean over the classes that had instances (the paper's MEAN row)."""
        out = {}
        for key, _ in COLUMNS:
            vals = [getattr(r, key) for r in self.rows if getattr(r, key) is not None]
            out[key] = float(np.mean(vals)) if vals else None
        return out

    def to_dict(self) -> dict:
        """JSON-able dict: ``{"classes": [...], "mean": {...}}``; percentages."""
        classes = [{"obj_id": r.obj_id, "name": r.label, "count": r.count, **{k: getattr(r, k) for k, _ in COLUMNS}}
                   for r in self.rows]
        return {"classes": classes, "mean": self.mean()}

    def to_markdown(self) -> str:
        """Markdown table; '-' marks classes without instances."""
        def fmt(v: float | None) -> str:
            return "-" if v is None else f"{v:.1f}"

        lines = ["| Object | " + " | ".join(h for _, h in COLUMNS) + " | N |",
                 "|---|" + "---:|" * (len(COLUMNS) + 1)]
        for r in self.rows:
            lines.append(f"| {r.label} | " + " | ".join(fmt(getattr(r, k)) for k, _ in COLUMNS) + f" | {r.count} |")
        mean = self.mean()
        total = sum(r.count for r in self.rows)
        lines.append("| MEAN | " + " | ".join(fmt(mean[k]) for k, _ in COLUMNS) + f" | {total} |")
        return "\n".join(lines)


class PoseEvaluator:
    """Accumulates per-instance ADD / ADD-S errors and renders the per-class table.

    Args:
        models: obj_id -> (P, 3) model points, model frame, metres.
        diameters: obj_id -> model diameter in metres (for the 0.1 d recall).
        symmetric_ids: obj_ids evaluated with ADD-S in ADD(-S).
        names: obj_id -> display name (YCB prefixes like ``"002_"`` are dropped); default ``obj_<id>``.
    """

    def __init__(self, models: Mapping[int, np.ndarray], diameters: Mapping[int, float],
                 symmetric_ids: Iterable[int], names: Mapping[int, str] | None = None) -> None:
        missing = sorted(set(models) - set(diameters))
        if missing:
            raise ValueError(f"diameters missing for obj_ids {missing}")
        self.models = {int(k): np.asarray(v, dtype=np.float64) for k, v in models.items()}
        for k, pts in self.models.items():
            if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
                raise ValueError(f"model points of obj_id {k} must be (P, 3) metres, got shape {pts.shape}")
        self.diameters = {int(k): float(diameters[k]) for k in self.models}
        self.symmetric = {int(k) for k in symmetric_ids}
        self.names = {k: short_name(names[k]) if names and k in names else f"obj_{k}" for k in self.models}
        self.errors: dict[int, list[tuple[float, float]]] = {k: [] for k in self.models}  # (ADD, ADD-S) in m

    @classmethod
    def from_object_models(cls, objects: Mapping[int, object], n_points: int = 1500, seed: int = 0) -> "PoseEvaluator":
        """Build from ``ycb_grasp.sim.objects.ObjectModel``-like objects (``sample_points``, ``diameter``,
        ``symmetric``, ``name``), sampling ``n_points`` surface points per model."""
        return cls({k: o.sample_points(n_points, seed=seed) for k, o in objects.items()},
                   {k: o.diameter for k, o in objects.items()},
                   [k for k, o in objects.items() if o.symmetric],
                   {k: o.name for k, o in objects.items()})

    def add(self, obj_id: int, R_gt: np.ndarray, t_gt: np.ndarray, R_pred: np.ndarray | None,
            t_pred: np.ndarray | None) -> tuple[float, float]:
        """Score one ground-truth instance; ``R_pred``/``t_pred`` None = missed (infinite error).

        Returns:
            (ADD, ADD-S) in metres.
        """
        if obj_id not in self.models:
            raise KeyError(f"obj_id {obj_id} has no model points; known: {sorted(self.models)}")
        if (R_pred is None) != (t_pred is None):
            raise ValueError("give both R_pred and t_pred, or neither for a missed detection")
        if R_pred is None:
            err = (math.inf, math.inf)
        else:
            pts = self.models[obj_id]
            err = (add(pts, R_gt, t_gt, R_pred, t_pred), add_s(pts, R_gt, t_gt, R_pred, t_pred))
        self.errors[obj_id].append(err)
        return err

    def add_or_s(self, obj_id: int) -> np.ndarray:
        """ADD(-S) errors (m) of one class: ADD-S if symmetric, else ADD."""
        col = 1 if obj_id in self.symmetric else 0
        return np.array([e[col] for e in self.errors[obj_id]], dtype=np.float64)

    def _row(self, obj_id: int) -> ClassResult:
        errs = self.errors[obj_id]
        if not errs:
            return ClassResult(obj_id, self.names[obj_id], obj_id in self.symmetric, 0, None, None, None)
        adds = [e[1] for e in errs]
        mixed = self.add_or_s(obj_id)
        return ClassResult(obj_id, self.names[obj_id], obj_id in self.symmetric, len(errs), vocap_auc(adds),
                           vocap_auc(mixed), recall_below(mixed, DIAMETER_FRACTION * self.diameters[obj_id]))

    def table(self) -> ResultsTable:
        """Per-class table (obj_id order) of the instances added so far."""
        return ResultsTable(tuple(self._row(k) for k in sorted(self.models)))
