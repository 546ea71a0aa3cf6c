"""Training targets of YOLOPose from ground-truth poses.

One image's ground truth (object ids, poses in the camera frame in metres, intrinsics ``K``,
image size) becomes the dict the matcher and criterion consume::

    labels       (n,)       int64   obj_id - 1 (0..num_classes-1)
    boxes        (n, 4)     float32 cxcywh, normalised by (W, H)
    keypoints    (n, 32, 2) float32 IBB keypoints projected, normalised (x / W, y / H)
    translation  (n, 3)     float32 (u / W, v / H, z [m]) (yolopose.pose_coding)
    rotation     (n, 3, 3)  float32 model frame -> camera frame

The 2D box is the caller's (e.g. from the visible mask, :func:`boxes_from_masks`), or else
the bounding box of the projected model points clipped to the image.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import torch

from yolopose.box_ops import box_xyxy_to_cxcywh
from yolopose.config import DEFAULT_NUM_CLASSES
from yolopose.geometry.keypoints import ibb_keypoints_3d, project
from yolopose.pose_coding import encode_translation


def boxes_from_masks(masks: np.ndarray) -> np.ndarray:
    """(n, H, W) bool visible masks -> (n, 4) xyxy pixel boxes (pixel edges: x1 = last column + 1)."""
    masks = np.asarray(masks, dtype=bool)
    if masks.ndim != 3:
        raise ValueError(f"masks must be (n, H, W), got shape {masks.shape}")
    boxes = np.zeros((len(masks), 4))
    for i, m in enumerate(masks):
        rows, cols = np.flatnonzero(m.any(1)), np.flatnonzero(m.any(0))
        if len(rows) == 0:
            raise ValueError(f"mask {i} is empty: drop invisible objects before building targets")
        boxes[i] = (cols[0], rows[0], cols[-1] + 1, rows[-1] + 1)
    return boxes


def projected_boxes(points: Sequence[np.ndarray], R: np.ndarray, t: np.ndarray, K: np.ndarray,
                    image_hw: tuple[int, int]) -> np.ndarray:
    """(n, 4) xyxy pixel boxes of projected model points (each (P, 3), model frame, m), clipped to the image."""
    H, W = image_hw
    boxes = np.zeros((len(points), 4))
    for i, pts in enumerate(points):
        uv = project(pts, R[i], t[i], K)  # (P, 2)
        boxes[i] = (*uv.min(0), *uv.max(0))
    return np.clip(boxes, 0, [W, H, W, H])


def _validate(obj_ids: np.ndarray, R: np.ndarray, t: np.ndarray, K: np.ndarray, num_classes: int) -> None:
    n = len(obj_ids)
    if R.shape != (n, 3, 3) or t.shape != (n, 3):
        raise ValueError(f"for {n} objects expected R (n, 3, 3) and t (n, 3), got {R.shape} and {t.shape}")
    if K.shape != (3, 3):
        raise ValueError(f"K must be the (3, 3) intrinsic matrix, got shape {K.shape}")
    if n and (obj_ids.min() < 1 or obj_ids.max() > num_classes):
        raise ValueError(f"obj_ids must be in 1..{num_classes}, got {obj_ids.tolist()}")
    if n and (t[:, 2] <= 0).any():
        raise ValueError(f"objects must lie in front of the camera (t_z > 0 m), got t_z = {t[:, 2].tolist()}")
    if n and not np.allclose(R @ R.transpose(0, 2, 1), np.eye(3), atol=1e-4):
        raise ValueError("R must hold rotation matrices (R R^T = I); check the pose convention")


def build_target(obj_ids: Sequence[int], R: np.ndarray, t: np.ndarray, K: np.ndarray, image_hw: tuple[int, int],
                 extents: Mapping[int, np.ndarray], boxes_xyxy: np.ndarray | None = None,
                 model_points: Mapping[int, np.ndarray] | None = None, num_classes: int = DEFAULT_NUM_CLASSES) -> dict[str, torch.Tensor]:
    """Target dict of one image (keys and shapes in the module docstring).

    Args:
        obj_ids: (n,) object ids 1..num_classes.
        R, t: (n, 3, 3) and (n, 3): model frame (bbox-centred) -> camera frame, metres.
        K: (3, 3) intrinsics of the image whose size is ``image_hw`` = (H, W) pixels.
        extents: obj_id -> (3,) model bounding-box size in metres (for the IBB keypoints).
        boxes_xyxy: (n, 4) pixel boxes (e.g. :func:`boxes_from_masks`); None = projected model points.
        model_points: obj_id -> (P, 3) model points in metres; required when ``boxes_xyxy`` is None.
    """
    obj_ids = np.asarray(obj_ids, dtype=np.int64).reshape(-1)
    R, t, K = (np.asarray(a, dtype=np.float64) for a in (R, t, K))
    _validate(obj_ids, R, t, K, num_classes)
    H, W = image_hw
    if boxes_xyxy is None:
        if model_points is None:
            raise ValueError("give boxes_xyxy (pixels) or model_points so the boxes can be projected")
        boxes_xyxy = projected_boxes([model_points[int(o)] for o in obj_ids], R, t, K, image_hw)
    boxes_xyxy = np.clip(np.asarray(boxes_xyxy, dtype=np.float64).reshape(-1, 4), 0, [W, H, W, H])
    if len(boxes_xyxy) != len(obj_ids):
        raise ValueError(f"got {len(boxes_xyxy)} boxes for {len(obj_ids)} objects")
    empty = (boxes_xyxy[:, 2] <= boxes_xyxy[:, 0]) | (boxes_xyxy[:, 3] <= boxes_xyxy[:, 1])
    if empty.any():
        raise ValueError(f"objects {obj_ids[empty].tolist()} have an empty 2D box inside the image; drop them")
    kps = [project(ibb_keypoints_3d(extents[int(o)]), R[i], t[i], K) for i, o in enumerate(obj_ids)]
    scale = np.array([W, H], dtype=np.float64)
    keypoints = np.stack(kps) / scale if kps else np.zeros((0, 32, 2))  # (n, 32, 2)
    boxes = box_xyxy_to_cxcywh(torch.as_tensor(boxes_xyxy / np.tile(scale, 2)))  # (n, 4)
    translation = encode_translation(torch.as_tensor(t), torch.as_tensor(K), (H, W))  # (n, 3)
    return {
        "labels": torch.as_tensor(obj_ids - 1, dtype=torch.int64),
        "boxes": boxes.float(),
        "keypoints": torch.as_tensor(keypoints, dtype=torch.float32),
        "translation": translation.float(),
        "rotation": torch.as_tensor(R, dtype=torch.float32),
    }
