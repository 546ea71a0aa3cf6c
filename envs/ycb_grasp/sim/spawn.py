"""Random object layouts: non-overlapping drops onto the table, then settling to rest.

Placement works in the table frame (metres). Each object gets an orientation: one of its
resting poses on a plane (:mod:`ycb_grasp.sim.stable_poses`, drawn with the probability that a
random drop ends in it) turned by a uniform yaw, or, with ``orientations=None``, a uniformly
random orientation from which it tumbles to rest (slower to settle). Its footprint (the convex
hull of its rotated collision vertices projected on the table) is rasterised on a 2 mm
occupancy grid, and a position is accepted only if the footprint, grown by a margin, misses
every footprint placed before. The object is then dropped from just above the table (lowest
point 3 mm up) and the physics settles the scene.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

CELL = 0.002  # occupancy grid resolution, metres
MARGIN = 0.008  # free space kept between footprints, metres
DROP_CLEARANCE = 0.003  # lowest point above the table at release, metres


@dataclass(frozen=True)
class Placement:
    """Initial pose of one object: body (= model frame) position and quaternion (w, x, y, z)."""

    pos: np.ndarray  # (3,) table frame, metres
    quat: np.ndarray  # (4,)


def sample_layout(
    rng: np.random.Generator,
    hulls: list[np.ndarray],
    spawn_x: tuple[float, float],
    spawn_y: tuple[float, float],
    table_height: float,
    tries_per_object: int = 200,
    orientations: list[tuple[np.ndarray, np.ndarray]] | None = None,
) -> list[Placement] | None:
    """Sample non-overlapping drop poses for objects given their (V, 3) model-frame hull vertices.

    ``orientations``: per object, its resting rotations (n, 3, 3) (table <- model) and their
    probabilities (n,); None = uniformly random orientations.
    Returns None if some object found no free spot in ``tries_per_object`` tries (the caller
    resamples the whole layout).
    """
    pad = 0.25  # grid extends beyond the spawn box so footprints near its edge fit
    x0, y0 = spawn_x[0] - pad, spawn_y[0] - pad
    shape = (int(np.ceil((spawn_y[1] - spawn_y[0] + 2 * pad) / CELL)),
             int(np.ceil((spawn_x[1] - spawn_x[0] + 2 * pad) / CELL)))  # rows = y, cols = x
    occupied = np.zeros(shape, np.uint8)
    margin_px = max(1, int(round(MARGIN / CELL)))
    out: list[Placement] = []
    for k, hull in enumerate(hulls):
        for _ in range(tries_per_object):
            rot = Rotation.random(rng=rng) if orientations is None else _resting_rotation(rng, *orientations[k])
            pts = rot.apply(hull)  # (V, 3) rotated, relative to the body origin
            xy = np.array([rng.uniform(*spawn_x), rng.uniform(*spawn_y)])
            pix = np.round((pts[:, :2] + xy - [x0, y0]) / CELL).astype(np.int32)
            poly = cv2.convexHull(pix)
            window, mask = _footprint_mask(poly, margin_px, occupied.shape)
            if np.any(mask & occupied[window]):
                continue
            occupied[window] |= mask
            z = table_height - pts[:, 2].min() + DROP_CLEARANCE
            q = rot.as_quat()  # scipy: x, y, z, w
            out.append(Placement(np.array([xy[0], xy[1], z]), np.array([q[3], q[0], q[1], q[2]])))
            break
        else:
            return None
    return out


def _resting_rotation(rng: np.random.Generator, rotations: np.ndarray, probabilities: np.ndarray) -> Rotation:
    """One resting pose (drawn by probability) turned by a uniform yaw about the table normal."""
    k = int(rng.choice(len(probabilities), p=probabilities))
    return Rotation.from_euler("z", rng.uniform(-np.pi, np.pi)) * Rotation.from_matrix(rotations[k])


def _footprint_mask(poly: np.ndarray, margin_px: int, shape: tuple[int, int]) -> tuple[tuple[slice, slice], np.ndarray]:
    """The grid window around a footprint polygon (pixels) and its mask there, grown by the margin.

    Rasterising into the window alone marks exactly the grid cells a full-grid raster would.
    """
    lo = np.maximum(poly.reshape(-1, 2).min(0) - margin_px - 2, 0)
    hi = np.maximum(np.minimum(poly.reshape(-1, 2).max(0) + margin_px + 3, [shape[1], shape[0]]), lo)
    window = (slice(int(lo[1]), int(hi[1])), slice(int(lo[0]), int(hi[0])))
    mask = np.zeros((int(hi[1] - lo[1]), int(hi[0] - lo[0])), np.uint8)
    if mask.size == 0:  # the footprint lies off the grid
        return window, mask
    local = (poly - lo.astype(np.int32)).astype(np.int32)
    cv2.fillConvexPoly(mask, local, 1)
    cv2.polylines(mask, [local], True, 1, thickness=2 * margin_px)
    return window, mask


def max_speeds(data: mujoco.MjData, qvel_adr: np.ndarray) -> tuple[float, float]:
    """Largest linear (m/s) and angular (rad/s) speed over the free joints at ``qvel_adr``."""
    if len(qvel_adr) == 0:
        return 0.0, 0.0
    v = data.qvel[qvel_adr[:, None] + np.arange(6)]  # (N, 6): linear (world), angular (local)
    return float(np.linalg.norm(v[:, :3], axis=1).max()), float(np.linalg.norm(v[:, 3:], axis=1).max())


def deepest_penetration(data: mujoco.MjData, geom_object: np.ndarray, active: np.ndarray) -> float:
    """Largest penetration depth (metres, >= 0) between two different active objects."""
    n = data.ncon
    if n == 0:
        return 0.0
    geom = data.contact.geom[:n]
    obj = geom_object[geom]  # (n, 2)
    pair = (obj[:, 0] >= 0) & (obj[:, 1] >= 0) & (obj[:, 0] != obj[:, 1])
    pair &= np.isin(obj[:, 0], active) & np.isin(obj[:, 1], active)
    if not pair.any():
        return 0.0
    return float(max(0.0, -data.contact.dist[:n][pair].min()))
