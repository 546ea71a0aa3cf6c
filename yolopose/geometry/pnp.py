"""EPnP baselines of the paper's ablation (Table 3) on the 32 predicted IBB keypoints.

Three ways to turn one detection into a pose (model frame -> camera frame, metres):

* ``"ibb_epnp"``: R and t from OpenCV's RANSAC EPnP (``cv2.solvePnPRansac``,
  ``flags=cv2.SOLVEPNP_EPNP``) between the 2D keypoints (pixels) and the 3D IBB keypoints
  of the model (:func:`yolopose.geometry.keypoints.ibb_keypoints_3d`);
* ``"ibb_epnp_r_head_t"``: R from EPnP, t from the network's translation head;
* ``"ibb_rotest_r_head_t"``: R from RotEst, t from the head (the network's own pose).

Failure: :func:`solve_ibb_epnp` raises :class:`PnPError` (a ``RuntimeError``) whose message
gives the reason (non-finite keypoints, or OpenCV found no pose whose RANSAC consensus set
reaches its minimal sample of 5 points within the reprojection threshold). Evaluation loops
catch it and count the instance as missed.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from yolopose.geometry.keypoints import ibb_keypoints_3d

VARIANTS = ("ibb_epnp", "ibb_epnp_r_head_t", "ibb_rotest_r_head_t")


class PnPError(RuntimeError):
    """EPnP could not recover a pose; the message says why."""


@dataclass(frozen=True)
class RansacParams:
    """``cv2.solvePnPRansac`` settings (OpenCV's defaults); one set for every representation, as in the paper."""

    iterations: int = 100
    reprojection_error: float = 8.0  # pixels
    confidence: float = 0.99


@dataclass(frozen=True)
class PnPResult:
    """Pose from EPnP: R (3, 3), t (3,) metres (model -> camera) and the (k,) RANSAC inlier indices."""

    R: np.ndarray
    t: np.ndarray
    inliers: np.ndarray


def keypoints_to_pixels(keypoints: np.ndarray, image_hw: tuple[int, int]) -> np.ndarray:
    """(..., 2) normalised (x / W, y / H) keypoints -> pixels of the H x W image."""
    H, W = image_hw
    return np.asarray(keypoints, dtype=np.float64) * np.array([W, H], dtype=np.float64)


def solve_ibb_epnp(keypoints_px: np.ndarray, extents: np.ndarray, K: np.ndarray,
                   params: RansacParams = RansacParams()) -> PnPResult:
    """RANSAC EPnP between (32, 2) pixel keypoints and the IBB keypoints of a box of ``extents`` (m).

    Raises:
        PnPError: when no pose is found (message gives the reason).
        ValueError: on malformed inputs.
    """
    image_pts = np.asarray(keypoints_px, dtype=np.float64)
    object_pts = ibb_keypoints_3d(extents)  # (32, 3)
    if image_pts.shape != object_pts[:, :2].shape:
        raise ValueError(f"keypoints_px must be {object_pts[:, :2].shape} pixels, got {image_pts.shape}")
    if np.asarray(K).shape != (3, 3):
        raise ValueError(f"K must be (3, 3), got {np.asarray(K).shape}")
    if not np.isfinite(image_pts).all():
        raise PnPError("keypoints contain NaN or inf")
    ok, rvec, tvec, inliers = cv2.solvePnPRansac(
        object_pts, image_pts, np.asarray(K, dtype=np.float64), None, flags=cv2.SOLVEPNP_EPNP,
        iterationsCount=params.iterations, reprojectionError=params.reprojection_error, confidence=params.confidence)
    if not ok:
        raise PnPError(f"cv2.solvePnPRansac (EPnP) found no pose that fits >= 5 keypoints within "
                       f"{params.reprojection_error} px")
    return PnPResult(cv2.Rodrigues(rvec)[0], tvec.reshape(3), inliers.reshape(-1).astype(np.int64))


def pose_for_variant(variant: str, keypoints_px: np.ndarray, extents: np.ndarray, K: np.ndarray,
                     R_rotest: np.ndarray, t_head: np.ndarray,
                     params: RansacParams = RansacParams()) -> tuple[np.ndarray, np.ndarray]:
    """(R (3, 3), t (3,) m) of one detection for an ablation ``variant`` (one of :data:`VARIANTS`).

    Args:
        keypoints_px: (32, 2) predicted IBB keypoints in pixels.
        extents: (3,) model bounding-box size, metres.
        K: (3, 3) intrinsics of the image the keypoints are in.
        R_rotest: (3, 3) RotEst rotation; t_head: (3,) decoded head translation, metres.

    Raises:
        PnPError: for the EPnP variants when EPnP fails.
    """
    if variant == "ibb_rotest_r_head_t":
        return np.asarray(R_rotest, dtype=np.float64), np.asarray(t_head, dtype=np.float64).reshape(3)
    if variant not in VARIANTS:
        raise ValueError(f"unknown PnP variant {variant!r}; choose one of {VARIANTS}")
    res = solve_ibb_epnp(keypoints_px, extents, K, params)
    if variant == "ibb_epnp":
        return res.R, res.t
    return res.R, np.asarray(t_head, dtype=np.float64).reshape(3)
