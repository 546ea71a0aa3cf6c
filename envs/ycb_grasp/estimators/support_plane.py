"""Support-plane refinement: put an estimated object back onto the table it stands on.

A monocular estimator is weakest in depth along the camera ray. The robot knows where its
camera is (``T_world_cam``, camera -> world) and where the table is (the plane
``z_world = table_height``), so an estimate that says "this object stands on the table" can be
moved along its viewing ray until the object's lowest point touches the plane. The rotation is
kept; the translation is scaled, ``t' = s t``, which keeps the projected centre in place.

With ``up`` the world z axis in the camera frame (row 2 of ``R_world_cam``) and ``h(x) =
up . x + t_world_cam_z`` the world height of a camera-frame point, the lowest model point
``min_p up . (R p)`` does not depend on ``s``, so ``h`` of the lowest point is linear in ``s``
and the touching scale is closed-form. Estimates whose lowest point is more than
``max_gap`` (m) above or below the table are left alone: they are stacked, leaning or wrong,
and the plane says nothing about them.
"""

from __future__ import annotations

import numpy as np

DEFAULT_MAX_GAP = 0.04  # m: estimates farther from the table than this are not moved
#: m: the same for the looks of another camera, the wrist camera at pre-grasp poses: looking down from
#: 0.2-0.4 m, its depth errs by several centimetres (focal-normalised depth codes of a wide lens), so
#: resting objects are put back from farther (chosen on the protocol's ``dev_wrist`` split).
DEFAULT_VIEW_MAX_GAP = 0.10


def lowest_point_height(R: np.ndarray, t: np.ndarray, points: np.ndarray, T_world_cam: np.ndarray) -> float:
    """World height (m) of the lowest of ``points`` ((P, 3), model frame) at pose (R, t) in the camera frame."""
    up = T_world_cam[2, :3]  # world z of a camera-frame direction
    return float((points @ R.T @ up).min() + up @ t + T_world_cam[2, 3])


def refine_on_plane(R: np.ndarray, t: np.ndarray, points: np.ndarray, T_world_cam: np.ndarray,
                    table_height: float, max_gap: float = DEFAULT_MAX_GAP) -> np.ndarray:
    """The translation (3,) that makes the lowest model point touch ``z_world = table_height``.

    Args:
        R, t: estimated pose, model frame -> camera frame (t in metres).
        points: (P, 3) model points (e.g. mesh vertices), model frame, metres.
        T_world_cam: (4, 4) camera -> world.
        table_height: world z of the support plane, metres.
        max_gap: estimates whose lowest point is farther than this from the plane keep ``t``.

    Returns:
        ``s * t`` for the touching scale ``s``, or ``t`` unchanged (too far from the plane, or a
        viewing ray parallel to it).
    """
    t = np.asarray(t, dtype=np.float64)
    gap = lowest_point_height(R, t, points, T_world_cam) - table_height
    up = T_world_cam[2, :3]
    along = float(up @ t)  # d(height)/ds
    if abs(gap) > max_gap or abs(along) < 1e-9:
        return t
    return t * (1.0 - gap / along)
