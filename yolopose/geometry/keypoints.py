"""Interpolated bounding box (IBB) keypoints, their cross-ratio and projection (numpy; no torch).

The 32 keypoints are the 8 corners of the model's 3D bounding box followed by 2 points on
each of its 12 edges, at 1/3 and 2/3 of the edge. For an edge A-B-C-D (A, D corners) the
cross-ratio |C-A||D-B| / (|C-B||D-A|) = (2/3 * 2/3) / (1/3 * 1) = 4/3, and perspective
projection preserves it, which the cross-ratio loss enforces in 2D
(:func:`yolopose.losses.criterion.cross_ratio_sq`).

Frames: 3D keypoints are in the model frame (bbox-centred, metres). 2D keypoints are pixels,
or normalised image coordinates (x / W, y / H) where noted.
"""

from __future__ import annotations

import numpy as np

CROSS_RATIO = 4.0 / 3.0
CROSS_RATIO_SQ = CROSS_RATIO**2  # 16/9, the target of the squared cross-ratio loss

# Corner i has coordinates sign bits (x, y, z) = ((i >> 2) & 1, (i >> 1) & 1, i & 1).
CORNER_SIGNS = np.array([[(i >> 2) & 1, (i >> 1) & 1, i & 1] for i in range(8)], dtype=np.float64) * 2 - 1
EDGES = np.array([(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1])  # (12, 2)
# Keypoint indices (A, B, C, D) of the four collinear points of each edge: (12, 4).
EDGE_QUADS = np.array([(a, 8 + 2 * e, 9 + 2 * e, b) for e, (a, b) in enumerate(EDGES)])


def ibb_keypoints_3d(extents: np.ndarray) -> np.ndarray:
    """(32, 3) IBB keypoints in the model frame for a bbox-centred box of size ``extents`` (m)."""
    corners = CORNER_SIGNS * (np.asarray(extents, dtype=np.float64) / 2.0)
    a, b = corners[EDGES[:, 0]], corners[EDGES[:, 1]]
    inner = np.stack([a + (b - a) / 3.0, a + 2.0 * (b - a) / 3.0], axis=1).reshape(-1, 3)
    return np.concatenate([corners, inner], axis=0)


def project(points: np.ndarray, R: np.ndarray, t: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Project (P, 3) model points under pose (R, t) (camera frame, metres) with K to (P, 2) pixels."""
    cam = points @ np.asarray(R).T + np.asarray(t).reshape(1, 3)
    uvw = cam @ np.asarray(K).T
    return uvw[:, :2] / uvw[:, 2:3]
