"""BOP ``scene_gt_info.json`` records from rendered masks (the BOP toolkit's definitions).

For one object instance in one image:

* ``px_count_all``: pixels of the object's whole silhouette (as if nothing occluded it),
  including the part that falls outside the image (truncation);
* ``px_count_valid``: silhouette pixels inside the image with a valid depth value; rendered
  depth is defined at every such pixel, so this is the in-image silhouette count;
* ``px_count_visib``: pixels where the object is seen in the image;
* ``visib_fract`` = px_count_visib / px_count_all (0 when the silhouette is empty);
* ``bbox_obj``: ``[x, y, w, h]`` of the whole silhouette (x, y may be negative and x + w may
  exceed the width when the object is truncated), ``bbox_visib``: of the visible pixels; as the
  toolkit's ``misc.calc_2d_bbox``, ``w = max x - min x`` and ``h = max y - min y`` (a one-pixel
  set has w = h = 0), and both are ``[-1, -1, -1, -1]`` when no pixel of the object is visible
  (the toolkit's ``calc_gt_info.py``). Pixels: (column, row), row 0 at the top.

The in-image silhouette comes from a rendered mask (exact, same rasteriser as the image).
The truncated part is rasterised here from the mesh (:func:`off_image_silhouette`), with
OpenCV's polygon filling, since the camera renders only the image window.
"""

from __future__ import annotations

import cv2
import numpy as np

SUBPIXEL_BITS = 4  # fixed-point bits of cv2.fillConvexPoly vertex coordinates
MIN_DEPTH = 0.05  # metres; meshes closer to the camera are refused (projection blows up)


def bbox_xywh(ys: np.ndarray, xs: np.ndarray) -> list[int]:
    """``[x, y, max x - x, max y - y]`` of pixel rows ``ys`` and columns ``xs`` (the BOP toolkit's
    ``calc_2d_bbox``); ``[-1, -1, -1, -1]`` if empty."""
    if len(xs) == 0:
        return [-1, -1, -1, -1]
    x0, y0 = int(xs.min()), int(ys.min())
    return [x0, y0, int(xs.max()) - x0, int(ys.max()) - y0]


def project_vertices(vertices_cam: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(V, 2) pixel coordinates (u, v) of (V, 3) OpenCV camera-frame vertices (metres).

    Raises:
        ValueError: if a vertex is closer than :data:`MIN_DEPTH` to the camera plane.
    """
    z = vertices_cam[:, 2]
    if z.min() < MIN_DEPTH:
        raise ValueError(f"a mesh vertex is {z.min():.3f} m in front of the camera (< {MIN_DEPTH} m); "
                         "cannot project its silhouette")
    return vertices_cam[:, :2] / z[:, None] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]


def off_image_silhouette(uv: np.ndarray, faces: np.ndarray, image_wh: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Pixels of a mesh's projection that lie outside the image window.

    Args:
        uv: (V, 2) projected vertices (:func:`project_vertices`), pixels.
        faces: (F, 3) vertex indices of the triangles.
        image_wh: (W, H) of the image, pixels.

    Returns:
        (ys, xs): int arrays of the covered pixels outside ``0 <= x < W, 0 <= y < H``
        (image coordinates, so negative or >= W/H), empty when the projection fits the image.
    """
    w, h = image_wh
    lo, hi = np.floor(uv.min(axis=0)).astype(int), np.ceil(uv.max(axis=0)).astype(int)
    empty = np.zeros(0, dtype=np.int64)
    if lo[0] >= 0 and lo[1] >= 0 and hi[0] <= w - 1 and hi[1] <= h - 1:
        return empty, empty
    outside = (uv[:, 0] < 0) | (uv[:, 0] > w - 1) | (uv[:, 1] < 0) | (uv[:, 1] > h - 1)  # (V,)
    tris = faces[outside[faces].any(axis=1)]  # only triangles with a vertex outside reach outside
    origin = np.minimum(lo, 0)  # image pixel (0, 0) is canvas pixel -origin
    shape = (max(hi[1], h - 1) - origin[1] + 1, max(hi[0], w - 1) - origin[0] + 1)
    canvas = np.zeros(shape, np.uint8)
    pts = np.round((uv - origin) * (1 << SUBPIXEL_BITS)).astype(np.int32)  # (V, 2) fixed point
    for tri in pts[tris]:
        cv2.fillConvexPoly(canvas, tri, 1, lineType=cv2.LINE_8, shift=SUBPIXEL_BITS)
    canvas[-origin[1]:-origin[1] + h, -origin[0]:-origin[0] + w] = 0  # keep only the off-image part
    ys, xs = np.nonzero(canvas)
    return ys + origin[1], xs + origin[0]


def gt_info_entry(full: np.ndarray, visible: np.ndarray, off_image: tuple[np.ndarray, np.ndarray]) -> dict:
    """One ``scene_gt_info.json`` record (keys sorted).

    Args:
        full: (H, W) bool rendered un-occluded silhouette inside the image.
        visible: (H, W) bool pixels where the object is seen.
        off_image: (ys, xs) silhouette pixels outside the image (:func:`off_image_silhouette`).
    """
    ys, xs = np.nonzero(full)
    vys, vxs = np.nonzero(visible)
    off_ys, off_xs = off_image
    px_all = len(xs) + len(off_xs)
    return {
        "bbox_obj": (bbox_xywh(np.concatenate([ys, off_ys]), np.concatenate([xs, off_xs])) if len(vxs)
                     else [-1, -1, -1, -1]),
        "bbox_visib": bbox_xywh(vys, vxs),
        "px_count_all": int(px_all),
        "px_count_valid": int(len(xs)),
        "px_count_visib": int(len(vxs)),
        "visib_fract": float(len(vxs) / px_all) if px_all else 0.0,
    }
