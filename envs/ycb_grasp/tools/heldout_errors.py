"""Held-out pose errors: a BOP results CSV (``yolopose eval``) against the ground truth of the dataset it ran on.

The CSV (``scene_id,im_id,obj_id,score,R,t,time``) holds estimates only; they are joined with the
dataset's ``scene_gt.json`` (objects visible >= 10 %, as ``yolopose eval`` scores them) and its camera
poses (``cam_R_w2c`` of ``scene_camera.json``, which ``ycb-grasp render-dataset`` writes; a dataset
without them, such as the real YCB-Video, has no table frame and is refused). The best-scoring
estimate of each annotated object's class is used (among those scoring >= ``score_threshold``), none
is a miss; images absent from the CSV (no estimate at all) are not counted.

Each record: ``object`` (name), ``obj_id``, ``t_cam`` (3,) the true model origin in the camera frame
(m), and the errors of :mod:`ycb_grasp.tools.pose_errors` (``err_t_table``, ``err_r_obj``) plus
``err_t_cam`` (3,) estimate minus truth in the camera frame (m); the errors are null for a miss.
Used by the tolerance maps' predictions (:mod:`ycb_grasp.tools.tolerance_predict`) and the second
look's fusion calibration (:mod:`ycb_grasp.tools.fusion_calibration`).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from ycbv import CLASS_NAMES
from ycb_grasp.estimators.support_plane import refine_on_plane
from ycb_grasp.sim.objects import load_model
from ycb_grasp.tools.pose_errors import pose_errors


def csv_errors(csv_path: str | os.PathLike, dataset: str | os.PathLike, split: str = "test",
               score_threshold: float = 0.0, plane_gap: float | None = None) -> list[dict[str, Any]]:
    """Per annotated object of the images in a ``yolopose eval`` CSV: ``object``, ``obj_id``, ``t_cam`` and the
    error fields of its class's best-scoring estimate above ``score_threshold`` (null: missed); see the module
    docstring.

    ``plane_gap``: first move each estimate onto the table (``z_world = 0``, the renders' table top) as the
    loop's estimator does with its support plane and this ``max_gap`` (m;
    :func:`ycb_grasp.estimators.support_plane.refine_on_plane`); None: the network's poses as they are.
    """
    from yolopose.data.bop import BopDataset
    from yolopose.data.bop_results import read_bop_csv

    best: dict[tuple[int, int, int], Any] = {}
    rows = read_bop_csv(csv_path)
    for e in rows:
        if e.score < score_threshold:
            continue
        key = (e.scene_id, e.im_id, e.obj_id)
        if key not in best or e.score > best[key].score:
            best[key] = e
    images = {(e.scene_id, e.im_id) for e in rows}
    cams: dict[int, dict[str, Any]] = {}
    models: dict[int, Any] = {}  # obj_id -> ObjectModel, for the support plane's candidate lowest points

    out = []
    for sample in BopDataset(dataset, split):
        if (sample.scene_id, sample.im_id) not in images:
            continue
        if sample.scene_id not in cams:
            cams[sample.scene_id] = json.loads((Path(dataset) / split / f"{sample.scene_id:06d}" / "scene_camera.json")
                                               .read_text())
        cam = cams[sample.scene_id].get(str(sample.im_id), {})
        if "cam_R_w2c" not in cam:
            raise ValueError(f"{dataset}/{split}/{sample.scene_id:06d}/scene_camera.json: image {sample.im_id} has no "
                             "cam_R_w2c, so the table frame is unknown; predictions from held-out errors need a "
                             "dataset rendered by `ycb-grasp render-dataset`")
        R_world_cam = np.asarray(cam["cam_R_w2c"], dtype=np.float64).reshape(3, 3).T
        T_world_cam = np.eye(4)
        T_world_cam[:3, :3] = R_world_cam
        T_world_cam[:3, 3] = -R_world_cam @ np.asarray(cam["cam_t_w2c"], dtype=np.float64) / 1000.0
        for obj in sample.objects:
            est = best.get((sample.scene_id, sample.im_id, obj.obj_id))
            rec = {"object": CLASS_NAMES[obj.obj_id - 1], "obj_id": obj.obj_id, "t_cam": np.asarray(obj.t).tolist(),
                   "err_t_table": None, "err_r_obj": None, "err_t_cam": None}
            if est is not None:
                t_est = np.asarray(est.t, dtype=np.float64)
                if plane_gap is not None:
                    if obj.obj_id not in models:
                        models[obj.obj_id] = load_model(obj.obj_id)
                    t_est = refine_on_plane(est.R, t_est, models[obj.obj_id].hull_vertices, T_world_cam, 0.0,
                                            max_gap=plane_gap)
                dt, dr = pose_errors(obj.R, obj.t, est.R, t_est, R_world_cam)
                rec.update(err_t_table=dt.tolist(), err_r_obj=dr.tolist(), err_t_cam=(t_est - obj.t).tolist())
            out.append(rec)
    if not out:
        raise ValueError(f"no annotated object of {dataset}/{split} is in an image of {csv_path}")
    return out
