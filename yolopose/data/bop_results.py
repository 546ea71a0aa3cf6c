"""BOP challenge results file: ``scene_id,im_id,obj_id,score,R,t,time`` (bop_toolkit ``load_bop_results``).

One row per pose estimate. ``R`` is the model-to-camera rotation as 9 space-separated numbers
in row-major order, ``t`` the translation in MILLIMETRES as 3 space-separated numbers, and
``time`` the wall-clock seconds spent on the whole image (the same value on every row of an
image, as the BOP toolkit requires).
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

HEADER = ("scene_id", "im_id", "obj_id", "score", "R", "t", "time")


@dataclass(frozen=True)
class PoseEstimate:
    """One row: ``R`` (3, 3) model -> camera, ``t`` (3,) in METRES (converted to mm on writing)."""

    scene_id: int
    im_id: int
    obj_id: int
    score: float
    R: np.ndarray
    t: np.ndarray
    time: float


def _numbers(values: np.ndarray) -> str:
    return " ".join(f"{v:.6f}" for v in np.asarray(values, dtype=np.float64).reshape(-1))


def write_bop_csv(path: str | os.PathLike, estimates: list[PoseEstimate]) -> Path:
    """Write the estimates (t in metres in, millimetres out) as a BOP results CSV; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(HEADER)
        for e in estimates:
            if np.asarray(e.R).shape != (3, 3) or np.asarray(e.t).shape != (3,):
                raise ValueError(f"estimate of obj {e.obj_id} in scene {e.scene_id} image {e.im_id} needs R (3, 3) and t (3,)")
            writer.writerow([e.scene_id, e.im_id, e.obj_id, f"{e.score:.6f}", _numbers(e.R),
                             _numbers(np.asarray(e.t) * 1000.0), f"{e.time:.6f}"])
    return path


def read_bop_csv(path: str | os.PathLike) -> list[PoseEstimate]:
    """Read a BOP results CSV back (t converted from mm to metres)."""
    path = Path(path)
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    if not rows or tuple(rows[0]) != HEADER:
        raise ValueError(f"{path}: first line must be the header {','.join(HEADER)}")
    out = []
    for line, row in enumerate(rows[1:], start=2):
        if len(row) != len(HEADER):
            raise ValueError(f"{path}:{line}: expected {len(HEADER)} fields, got {len(row)}")
        R = np.array(row[4].split(), dtype=np.float64)
        t = np.array(row[5].split(), dtype=np.float64)
        if R.size != 9 or t.size != 3:
            raise ValueError(f"{path}:{line}: R needs 9 numbers and t 3, got {R.size} and {t.size}")
        out.append(PoseEstimate(int(row[0]), int(row[1]), int(row[2]), float(row[3]), R.reshape(3, 3), t / 1000.0,
                                float(row[6])))
    return out
