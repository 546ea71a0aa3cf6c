"""Qualitative overlays in the style of the paper's Fig. 4.

Left panel: the predicted IBB keypoints (8 corners, 24 edge points, the 12 box edges) on the
input image. Right panel: the contour of every object's model projected with the ground-truth
pose (green) and with the predicted pose (blue).

Images are uint8 RGB (H, W, 3); poses map the model frame to the camera frame (metres); K is
in pixels of the image.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from yolopose.geometry.keypoints import EDGES

GT_COLOUR = (0, 255, 0)  # RGB green
PRED_COLOUR = (0, 0, 255)  # RGB blue
CORNER_COLOUR = (255, 0, 0)
EDGE_POINT_COLOUR = (255, 255, 0)
MIN_DEPTH = 1e-3  # metres; triangles with a vertex closer than this are not drawn


@dataclass(frozen=True)
class Mesh:
    """Triangle mesh in the model frame: vertices (V, 3) metres, faces (F, 3) indices."""

    vertices: np.ndarray
    faces: np.ndarray


@dataclass(frozen=True)
class PosedObject:
    """An object to draw: id, pose (R (3, 3), t (3,) m) and, for predictions, (32, 2) keypoints in pixels."""

    obj_id: int
    R: np.ndarray
    t: np.ndarray
    keypoints: np.ndarray | None = None


def silhouette(mesh: Mesh, R: np.ndarray, t: np.ndarray, K: np.ndarray, image_hw: tuple[int, int]) -> np.ndarray:
    """(H, W) bool mask of the mesh projected with pose (R, t) and intrinsics K."""
    cam = mesh.vertices @ np.asarray(R).T + np.asarray(t).reshape(1, 3)  # (V, 3)
    faces = mesh.faces[(cam[mesh.faces, 2] > MIN_DEPTH).all(1)]
    mask = np.zeros(image_hw, np.uint8)
    if len(faces):
        uvw = cam @ np.asarray(K, dtype=np.float64).T
        uv = uvw[:, :2] / uvw[:, 2:3]  # (V, 2) pixels
        uv = np.clip(uv, -4 * max(image_hw), 4 * max(image_hw))
        cv2.fillPoly(mask, list(np.round(uv[faces] * 16).astype(np.int32)), 1, shift=4)
    return mask.astype(bool)


def draw_contour(image: np.ndarray, mask: np.ndarray, colour: tuple[int, int, int], thickness: int = 1) -> None:
    """Draw the outer contour of ``mask`` on ``image`` in place."""
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(image, contours, -1, colour, thickness)


def draw_keypoints(image: np.ndarray, keypoints: np.ndarray, radius: int | None = None) -> None:
    """Draw (32, 2) pixel IBB keypoints and the 12 box edges on ``image`` in place.

    ``radius`` of the dots in pixels; None scales it with the image (3 px at 640 x 480).
    """
    radius = radius if radius is not None else max(1, round(min(image.shape[:2]) / 160))
    kp = np.asarray(keypoints, dtype=np.float64)
    if not np.isfinite(kp).all():
        return
    bound = 4 * max(image.shape[:2])
    pts = np.round(np.clip(kp, -bound, bound)).astype(np.int32)
    for a, b in EDGES:
        cv2.line(image, tuple(pts[a]), tuple(pts[b]), CORNER_COLOUR, 1, cv2.LINE_AA)
    for i, p in enumerate(pts):
        cv2.circle(image, tuple(p), radius, CORNER_COLOUR if i < 8 else EDGE_POINT_COLOUR, -1, cv2.LINE_AA)


def pose_overlay(image: np.ndarray, K: np.ndarray, predictions: Sequence[PosedObject],
                 ground_truth: Sequence[PosedObject], meshes: Mapping[int, Mesh]) -> np.ndarray:
    """(H, 2W, 3) uint8 RGB: keypoints panel | contours panel (GT green, prediction blue)."""
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"image must be uint8 (H, W, 3) RGB, got {image.dtype} {image.shape}")
    hw = image.shape[:2]
    thickness = max(1, round(min(hw) / 240))  # 2 px at 640 x 480
    left, right = image.copy(), image.copy()
    for p in predictions:
        if p.keypoints is not None:
            draw_keypoints(left, p.keypoints)
    for objects, colour in ((ground_truth, GT_COLOUR), (predictions, PRED_COLOUR)):
        for o in objects:
            if o.obj_id not in meshes:
                raise KeyError(f"no mesh for obj_id {o.obj_id}; known: {sorted(meshes)}")
            draw_contour(right, silhouette(meshes[o.obj_id], o.R, o.t, K, hw), colour, thickness)
    return np.concatenate([left, right], axis=1)


def save_overlay(path: str | os.PathLike, overlay: np.ndarray) -> Path:
    """Write an RGB overlay as PNG."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), cv2.cvtColor(overlay, cv2.COLOR_RGB2BGR)):
        raise OSError(f"could not write {path}")
    return path
