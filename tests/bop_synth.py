"""A tiny BOP-format dataset for the training and evaluation tests.

Objects are drawn by projection: every YCB mesh (from ``../shared/ycb`` through
``ycb_grasp.objects``) is posed in front of the camera and its triangles are filled with a
per-class colour, back to front by object depth, over a random background. The visible masks
and ``scene_gt_info.json`` come from the drawn pixels, so annotations and images agree exactly.
The ``models/`` folder is written by the environment's :func:`ycb_grasp.bop_models.write_bop_models`.

Layout written (BOP, millimetres)::

    root/models/obj_0000NN.ply, models_info.json
    root/<split>/000000/{scene_camera.json, scene_gt.json, scene_gt_info.json, rgb/, mask_visib/}
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from ycb_grasp.bop_models import write_bop_models
from ycb_grasp.objects import load_model

def _bbox(mask: np.ndarray) -> list[int]:
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return [-1, -1, 0, 0]
    return [int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1), int(ys.max() - ys.min() + 1)]


def _silhouette(model, R: np.ndarray, t: np.ndarray, K: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    cam = model.vertices @ R.T + t  # (V, 3) metres, camera frame
    uv = cam @ K.T
    uv = uv[:, :2] / uv[:, 2:3]
    mask = np.zeros(hw, np.uint8)
    cv2.fillPoly(mask, list(np.round(uv[model.faces] * 16).astype(np.int32)), 1, shift=4)
    return mask.astype(bool)


def write_split(root: Path, split: str, models: dict[int, object], n_scenes: int, images_per_scene: int,
                hw: tuple[int, int], seed: int, objects_per_image: int = 2) -> None:
    """Render ``n_scenes`` scenes of ``images_per_scene`` images with random poses into ``root/split``."""
    rng = np.random.default_rng(seed)
    H, W = hw
    f = 1.1 * W
    K = np.array([[f, 0, W / 2 - 0.5], [0, f, H / 2 - 0.5], [0, 0, 1]])
    colours = {i: rng.integers(40, 255, 3) for i in models}
    ids = sorted(models)
    for scene_id in range(n_scenes):
        folder = root / split / f"{scene_id:06d}"
        (folder / "rgb").mkdir(parents=True, exist_ok=True)
        (folder / "mask_visib").mkdir(parents=True, exist_ok=True)
        cams, gts, infos = {}, {}, {}
        for im_id in range(images_per_scene):
            chosen = rng.choice(ids, size=min(objects_per_image, len(ids)), replace=False)
            poses = []
            for k, obj_id in enumerate(chosen):
                z = rng.uniform(0.6, 1.0)
                x = (k - (len(chosen) - 1) / 2) * 0.22 * z + rng.uniform(-0.03, 0.03)
                poses.append((int(obj_id), Rotation.random(random_state=rng).as_matrix(),
                              np.array([x, rng.uniform(-0.05, 0.05), z])))
            image = cv2.GaussianBlur(rng.integers(0, 255, (H // 8, W // 8, 3)).astype(np.uint8), (3, 3), 0)
            image = cv2.resize(image, (W, H), interpolation=cv2.INTER_LINEAR)
            full = [_silhouette(models[o], R, t, K, hw) for o, R, t in poses]
            order = np.argsort([-t[2] for _, _, t in poses])  # far to near
            owner = np.full(hw, -1)
            for i in order:
                owner[full[i]] = i
                image[full[i]] = colours[poses[i][0]]
            cams[str(im_id)] = {"cam_K": K.reshape(-1).tolist(), "depth_scale": 1.0}
            gts[str(im_id)], infos[str(im_id)] = [], []
            for i, (obj_id, R, t) in enumerate(poses):
                visib = owner == i
                gts[str(im_id)].append({"cam_R_m2c": R.reshape(-1).tolist(), "cam_t_m2c": (t * 1000).tolist(),
                                        "obj_id": obj_id})
                infos[str(im_id)].append({"bbox_obj": _bbox(full[i]), "bbox_visib": _bbox(visib),
                                          "px_count_all": int(full[i].sum()), "px_count_valid": int(full[i].sum()),
                                          "px_count_visib": int(visib.sum()),
                                          "visib_fract": float(visib.sum() / max(full[i].sum(), 1))})
                cv2.imwrite(str(folder / "mask_visib" / f"{im_id:06d}_{i:06d}.png"), visib.astype(np.uint8) * 255)
            cv2.imwrite(str(folder / "rgb" / f"{im_id:06d}.png"), image[..., ::-1])
        for name, data in (("scene_camera", cams), ("scene_gt", gts), ("scene_gt_info", infos)):
            (folder / f"{name}.json").write_text(json.dumps(data))


def write_tiny_bop(root: Path, obj_ids: list[int], hw: tuple[int, int] = (96, 128), seed: int = 0,
                   train_images: tuple[int, int] = (2, 4), test_images: tuple[int, int] = (1, 3)) -> Path:
    """Write models, ``train`` and ``test`` splits ((scenes, images per scene) each); return ``root``."""
    write_bop_models(root, obj_ids, symmetries=False, progressbar=False)
    models = {i: load_model(i) for i in obj_ids}
    write_split(root, "train", models, *train_images, hw, seed)
    write_split(root, "test", models, *test_images, hw, seed + 1)
    return root
