"""Per-axis pose errors in the frames of a tolerance map (:mod:`ycb_grasp.tools.tolerance`).

* ``err_t_table`` (3,): estimate minus truth of the model origin, in the TABLE (world) frame, metres:
  ``R_world_cam @ (t_est - t_true)``;
* ``err_r_obj`` (3,): the rotation vector (radians) of ``R_true^T @ R_est``, in the OBJECT's model frame.

These are the errors the ``offset`` estimator applies (:mod:`ycb_grasp.estimators.offset`) and the
fields of the same names in closed-loop records. For a symmetric object, an estimate that differs
from the truth by a symmetry of the shape grasps as well as the truth, so
:func:`reduce_symmetric_rotation` replaces ``err_r_obj`` by the smallest rotation error over the
truth's symmetric equivalents ``R_true @ S`` (discrete symmetries ``S``, and any angle about a
continuous axis); the symmetries' translations (about a millimetre for the bbox-centred frames) are
left out.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial.transform import Rotation


def pose_errors(R_true: np.ndarray, t_true: np.ndarray, R_est: np.ndarray, t_est: np.ndarray,
                R_world_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(err_t_table, err_r_obj)`` of one estimate: (3,) metres in the table frame, (3,) radians in the
    object frame. Poses are model -> camera ((3, 3), (3,) m); ``R_world_cam`` (3, 3) rotates camera
    vectors into the table frame."""
    R_true, R_est = np.asarray(R_true, dtype=np.float64), np.asarray(R_est, dtype=np.float64)
    d_cam = np.asarray(t_est, dtype=np.float64) - np.asarray(t_true, dtype=np.float64)
    return np.asarray(R_world_cam, dtype=np.float64) @ d_cam, Rotation.from_matrix(R_true.T @ R_est).as_rotvec()


def _twist_removed(E: Rotation, axis: np.ndarray) -> Rotation:
    """``S^T E`` for the rotation ``S`` about ``axis`` that leaves the smallest angle (swing-twist split)."""
    x, y, z, w = E.as_quat()
    along = float(np.dot([x, y, z], axis))
    norm = np.hypot(along, w)
    if norm < 1e-12:  # a half turn about an axis perpendicular to ``axis``: no twist to remove
        return E
    twist = Rotation.from_quat([*(along / norm * np.asarray(axis)), w / norm])
    return twist.inv() * E


def reduce_symmetric_rotation(err_r_obj: np.ndarray, discrete: np.ndarray | Sequence[np.ndarray] = (),
                              continuous_axes: Sequence[np.ndarray] = ()) -> np.ndarray:
    """The rotation vector (3,) rad of the smallest ``S^T E`` over the symmetries, ``E = Rot(err_r_obj)``.

    Args:
        err_r_obj: (3,) rotation vector of ``R_true^T @ R_est``, radians.
        discrete: (K, 3, 3) or (K, 4, 4) model -> model symmetry transforms (rotation part used).
        continuous_axes: unit axes (3,) in the model frame about which any rotation is a symmetry.
    """
    E = Rotation.from_rotvec(np.asarray(err_r_obj, dtype=np.float64))
    best = None
    for S in [np.eye(3)] + [np.asarray(T, dtype=np.float64)[:3, :3] for T in discrete]:
        cand = Rotation.from_matrix(S).inv() * E
        for axis in continuous_axes:
            cand = _twist_removed(cand, np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis))
        if best is None or cand.magnitude() < best.magnitude():
            best = cand
    return best.as_rotvec()
