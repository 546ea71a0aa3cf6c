"""Per-camera pose errors for the second look's ``covariance`` fusion.

A monocular pose estimate errs mostly along the camera's ray (its depth) and little across it, and
one camera may read orientations better than another. The ``covariance`` rule
(:mod:`ycb_grasp.policies.fusion`) weights each view's translation by that anisotropic uncertainty
and takes the rotation of the camera with the smaller rotation error; this module measures both,
per camera, from an estimator's held-out estimates (``ycb-grasp calibrate-fusion``,
:mod:`ycb_grasp.tools.fusion_calibration_cli`). Translation: for each
annotated object's best estimate (:func:`ycb_grasp.tools.heldout_errors.csv_errors`), the error in
the camera frame is split into its component along the unit ray ``r = t_true / |t_true|`` (``depth``,
signed) and the rest (``lateral``, a 2-D vector across the ray). Robust sigmas about zero, so that a
bias counts as error (the fusion assumes none):

* ``depth`` = 1.4826 median |depth error| (the standard deviation of a zero-mean normal);
* ``lateral`` = median |lateral error| / 1.1774 (per axis: the median of a 2-D normal's radius is
  ``sigma sqrt(2 ln 2)``).

Rotation: ``rotation`` = the median angle of the rotation error, reduced to the nearest symmetric
equivalent of the truth for the symmetric objects (as the tolerance maps' predictions reduce it,
:func:`ycb_grasp.tools.tolerance_predict.reduced`), radians.

The loop's estimator moves its estimates onto the table (its support plane, with one gap for the fixed
camera and one for the wrist camera's looks); ``plane_gaps`` applies the same to the held-out estimates, so
that the sigmas describe what the fusion receives (``ycb-grasp calibrate-fusion`` does so by default).

Misses are counted, not used. Calibrate on splits nothing was tuned on and that are not scored:
the protocol's ``val`` (fixed camera) and ``val_wrist`` (wrist camera; :mod:`yolopose.recipe.protocol`).

Output: a JSON file whose ``"uncertainty"`` entry maps each camera to ``{"lateral", "depth"}`` (m) and
``"rotation"`` (rad) (what ``--policy-arg fusion_calibration=FILE`` reads,
:func:`ycb_grasp.policies.fusion.load_uncertainties`), with the details per camera (estimates used,
misses, median errors, depth bias).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

NORMAL_MAD = 1.4826  # sigma / median |x| of a zero-mean normal
RAYLEIGH_MEDIAN = float(np.sqrt(2.0 * np.log(2.0)))  # median radius / sigma of a 2-D normal


def ray_errors(records: Sequence[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
    """(depth (N,), lateral (N,)) metres of the records' estimates (misses left out): the signed error along
    the ray to the true position and the length of the error across it."""
    depth, lateral = [], []
    for rec in records:
        if rec["err_t_cam"] is None:
            continue
        t, e = np.asarray(rec["t_cam"], dtype=np.float64), np.asarray(rec["err_t_cam"], dtype=np.float64)
        ray = t / np.linalg.norm(t)
        d = float(e @ ray)
        depth.append(d)
        lateral.append(float(np.linalg.norm(e - d * ray)))
    return np.array(depth), np.array(lateral)


def rotation_errors(records: Sequence[dict[str, Any]]) -> np.ndarray:
    """(N,) radians: the angle of each estimate's rotation error, symmetries reduced (misses left out)."""
    from ycb_grasp.tools.tolerance_predict import reduced, symmetries

    seen = [r for r in records if r["err_r_obj"] is not None]
    syms = symmetries({r["obj_id"] for r in seen})
    return np.array([float(np.linalg.norm(reduced(r["err_r_obj"], r["obj_id"], syms))) for r in seen])


def view_errors(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The robust sigmas and rotation error of the module docstring and their evidence (metres, radians).

    Raises:
        ValueError: no record has an estimate.
    """
    depth, lateral = ray_errors(records)
    if not len(depth):
        raise ValueError(f"none of the {len(records)} annotated objects has an estimate to calibrate on")
    return {"lateral": float(np.median(lateral)) / RAYLEIGH_MEDIAN, "rotation": float(np.median(rotation_errors(records))),
            "depth": NORMAL_MAD * float(np.median(np.abs(depth))),
            "estimates": int(len(depth)), "missed": int(len(records) - len(depth)),
            "median_abs_depth_error": float(np.median(np.abs(depth))),
            "median_lateral_error": float(np.median(lateral)), "depth_bias": float(np.median(depth))}


def calibrate(cameras: dict[str, tuple[str | os.PathLike, str]], dataset: str | os.PathLike,
              score_threshold: float = 0.0, plane_gaps: dict[str, float | None] | None = None) -> dict[str, Any]:
    """``cameras``: camera name -> (results CSV, split of ``dataset`` it ran on). Returns the output file's dict.

    ``plane_gaps``: camera name -> the support plane's ``max_gap`` (m) the loop's estimator applies to that
    camera's estimates (:func:`ycb_grasp.tools.heldout_errors.csv_errors`), so that the sigmas are those of
    the estimates the fusion receives; a camera not named, or None, is calibrated on the network's poses.
    """
    from ycb_grasp.tools.heldout_errors import csv_errors

    gaps = plane_gaps or {}
    details = {}
    for camera, (csv, split) in cameras.items():
        details[camera] = {"csv": Path(csv).name, "split": split, "plane_gap": gaps.get(camera),
                           **view_errors(csv_errors(csv, dataset, split, score_threshold, gaps.get(camera)))}
    return {"uncertainty": {c: {k: d[k] for k in ("lateral", "depth", "rotation")} for c, d in details.items()},
            "score_threshold": score_threshold, "cameras": details}


def markdown(result: dict[str, Any]) -> str:
    lines = ["| camera | split | support plane gap (m) | estimates | missed | lateral sigma (mm) | depth sigma (mm) | "
             "depth bias (mm) | median rotation error (deg) |", "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for camera, d in result["cameras"].items():
        gap = "off" if d.get("plane_gap") is None else f"{d['plane_gap']:g}"
        lines.append(f"| {camera} | {d['split']} | {gap} | {d['estimates']} | {d['missed']} | {1000 * d['lateral']:.1f} | "
                     f"{1000 * d['depth']:.1f} | {1000 * d['depth_bias']:+.1f} | {np.degrees(d['rotation']):.1f} |")
    return "\n".join(lines) + "\n"
