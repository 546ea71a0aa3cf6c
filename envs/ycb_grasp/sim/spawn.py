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
class SpawnArea:
    """Where a layout drops object centres (table frame, metres) and how it packs them.

    Attributes:
        x, y: ranges of the drop positions of the object centres, metres.
        margin: free gap kept between footprints on the table, metres (smaller packs tighter).
        pile: clutter (:func:`sample_pile`): objects that find no free spot on the table land on
            objects placed before, except over the first object (the target), which rests on the
            table with ``clearance`` metres around its footprint kept free of other footprints.
        clearance: see ``pile``.
    """

    x: tuple[float, float]
    y: tuple[float, float]
    margin: float = MARGIN
    pile: bool = False
    clearance: float = 0.0

    def __post_init__(self) -> None:
        if not (self.x[0] < self.x[1] and self.y[0] < self.y[1] and self.margin >= 0 and self.clearance >= 0):
            raise ValueError("a spawn area needs x = (lo, hi), y = (lo, hi) with lo < hi, margin >= 0 and "
                             f"clearance >= 0; got {self}")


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
    margin: float = MARGIN,
) -> list[Placement] | None:
    """Sample non-overlapping drop poses for objects given their (V, 3) model-frame hull vertices.

    ``orientations``: per object, its resting rotations (n, 3, 3) (table <- model) and their
    probabilities (n,); None = uniformly random orientations. ``margin``: free gap between
    footprints, metres.
    Returns None if some object found no free spot in ``tries_per_object`` tries (the caller
    resamples the whole layout).
    """
    grid = _Grid(spawn_x, spawn_y)
    occupied = grid.zeros(np.uint8)
    margin_px = grid.pixels(margin)
    out: list[Placement] = []
    for k, hull in enumerate(hulls):
        for _ in range(tries_per_object):
            rot = Rotation.random(rng=rng) if orientations is None else _resting_rotation(rng, *orientations[k])
            pts = rot.apply(hull)  # (V, 3) rotated, relative to the body origin
            xy = np.array([rng.uniform(*spawn_x), rng.uniform(*spawn_y)])
            window, mask = _footprint_mask(grid.polygon(pts, xy), margin_px, occupied.shape)
            if np.any(mask & occupied[window]):
                continue
            occupied[window] |= mask
            out.append(_placement(rot, pts, xy, table_height))
            break
        else:
            return None
    return out


def sample_pile(
    rng: np.random.Generator,
    hulls: list[np.ndarray],
    area: SpawnArea,
    table_height: float,
    tries_per_object: int = 200,
    orientations: list[tuple[np.ndarray, np.ndarray]] | None = None,
) -> list[Placement] | None:
    """Clutter: drop poses for a pile of objects given their (V, 3) model-frame hull vertices.

    ``hulls[0]`` (the target) is placed first, on the table, and nothing is placed within
    ``area.clearance`` of its footprint, so it stays uncovered and graspable, though objects
    around it may hide it from the camera. Each other object tries, for the first half of its
    tries, a free spot on the table (footprints ``area.margin`` apart); after that it may land on
    objects placed before: it is dropped from just above the highest point under its footprint
    (a height map of the tops placed so far) and the physics settles the pile. ``orientations``
    as in :func:`sample_layout`. Returns None if some object found no spot (the caller resamples).
    """
    grid = _Grid(area.x, area.y)
    occupied, keep_clear = grid.zeros(np.uint8), grid.zeros(np.uint8)
    height = grid.zeros(np.float64) + table_height  # top of what lies on each cell, metres
    margin_px, clearance_px = grid.pixels(area.margin), grid.pixels(area.clearance)
    out: list[Placement] = []
    for k, hull in enumerate(hulls):
        for attempt in range(tries_per_object):
            rot = Rotation.random(rng=rng) if orientations is None else _resting_rotation(rng, *orientations[k])
            pts = rot.apply(hull)
            xy = np.array([rng.uniform(*area.x), rng.uniform(*area.y)])
            poly = grid.polygon(pts, xy)
            window, grown = _footprint_mask(poly, margin_px, occupied.shape)
            _, exact = _footprint_mask(poly, 1, occupied.shape, window)
            if np.any(exact & keep_clear[window]):
                continue
            on_table = not np.any(grown & occupied[window])
            if not on_table and attempt < tries_per_object // 2:
                continue
            base = table_height if on_table else float(height[window][exact > 0].max(initial=table_height))
            placement = _placement(rot, pts, xy, base)
            occupied[window] |= grown
            top = placement.pos[2] + pts[:, 2].max()
            height[window] = np.where(exact > 0, np.maximum(height[window], top), height[window])
            if k == 0:
                clear_window, clear = _footprint_mask(poly, clearance_px, occupied.shape)
                keep_clear[clear_window] |= clear
            out.append(placement)
            break
        else:
            return None
    return out


class _Grid:
    """The occupancy grid of a spawn box: :data:`CELL` cells, padded so footprints near its edge fit."""

    PAD = 0.25  # m

    def __init__(self, x: tuple[float, float], y: tuple[float, float]) -> None:
        self.origin = np.array([x[0] - self.PAD, y[0] - self.PAD])
        self.shape = (int(np.ceil((y[1] - y[0] + 2 * self.PAD) / CELL)),
                      int(np.ceil((x[1] - x[0] + 2 * self.PAD) / CELL)))  # rows = y, cols = x

    def zeros(self, dtype: type) -> np.ndarray:
        return np.zeros(self.shape, dtype)

    @staticmethod
    def pixels(metres: float) -> int:
        return max(1, int(round(metres / CELL)))

    def polygon(self, pts: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """Grid polygon (convex hull, pixels) of rotated points ``pts`` (V, 3) placed at ``xy``."""
        return cv2.convexHull(np.round((pts[:, :2] + xy - self.origin) / CELL).astype(np.int32))


def _placement(rot: Rotation, pts: np.ndarray, xy: np.ndarray, base: float) -> Placement:
    """The drop pose with the lowest point of ``pts`` :data:`DROP_CLEARANCE` above ``base`` (m)."""
    z = base - pts[:, 2].min() + DROP_CLEARANCE
    q = rot.as_quat()  # scipy: x, y, z, w
    return Placement(np.array([xy[0], xy[1], z]), np.array([q[3], q[0], q[1], q[2]]))


def _resting_rotation(rng: np.random.Generator, rotations: np.ndarray, probabilities: np.ndarray) -> Rotation:
    """One resting pose (drawn by probability) turned by a uniform yaw about the table normal."""
    k = int(rng.choice(len(probabilities), p=probabilities))
    return Rotation.from_euler("z", rng.uniform(-np.pi, np.pi)) * Rotation.from_matrix(rotations[k])


def _footprint_mask(poly: np.ndarray, margin_px: int, shape: tuple[int, int],
                    window: tuple[slice, slice] | None = None) -> tuple[tuple[slice, slice], np.ndarray]:
    """The grid window around a footprint polygon (pixels) and its mask there, grown by the margin
    (``window``: rasterise into this one instead, e.g. to compare masks grown by different margins).

    Rasterising into the window alone marks exactly the grid cells a full-grid raster would.
    """
    if window is None:
        lo = np.maximum(poly.reshape(-1, 2).min(0) - margin_px - 2, 0)
        hi = np.maximum(np.minimum(poly.reshape(-1, 2).max(0) + margin_px + 3, [shape[1], shape[0]]), lo)
        window = (slice(int(lo[1]), int(hi[1])), slice(int(lo[0]), int(hi[0])))
    lo = np.array([window[1].start, window[0].start])
    hi = np.array([window[1].stop, window[0].stop])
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
