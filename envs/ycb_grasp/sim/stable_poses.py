"""Resting poses of the YCB objects on a plane, computed once and cached on disk.

An object dropped onto the table comes to rest on a face of its convex hull. trimesh's
quasi-static estimate (:func:`trimesh.poses.compute_stable_poses`, no sampling noise) gives
those faces and, for each, the probability that a uniformly random orientation falls onto it,
for a given centre of mass. Spawning objects in these poses (turned by a random yaw) lets a
reset settle in a few hundred milliseconds of simulated time instead of tumbling for a second.

Frames and units: rotations are table <- model frame (3, 3) with the resting face down;
centre of mass in the model frame, metres.

Cache: ``<collision cache root>/stable_poses/<object>-<key>.npz``, ``key`` a hash of the hull
vertices and the centre of mass, written atomically (see :mod:`ycb_grasp.sim.collision`).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

import numpy as np
import trimesh

from ycb_grasp.sim.collision import cache_dir

FORMAT_VERSION = 1


def compute_stable_poses(hull_vertices: np.ndarray, center_mass: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(V, 3) model-frame hull vertices and (3,) centre of mass -> rotations (n, 3, 3), probabilities (n,).

    Poses that no drop reaches (probability 0) are left out; the rest are renormalised to sum to 1.
    """
    hull = trimesh.convex.convex_hull(np.asarray(hull_vertices, dtype=np.float64))
    transforms, probs = trimesh.poses.compute_stable_poses(hull, center_mass=np.asarray(center_mass, float),
                                                           sigma=0.0, n_samples=1, threshold=0.0)
    keep = np.asarray(probs) > 0
    if not keep.any():
        raise RuntimeError("trimesh found no resting pose for this hull (is it degenerate?)")
    rotations = np.asarray(transforms)[keep, :3, :3]
    return rotations, np.asarray(probs)[keep] / np.asarray(probs)[keep].sum()


def _key(hull_vertices: np.ndarray, center_mass: np.ndarray) -> str:
    h = hashlib.sha256(f"v{FORMAT_VERSION}".encode())
    h.update(np.ascontiguousarray(np.round(hull_vertices, 7), dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(np.round(center_mass, 7), dtype=np.float64).tobytes())
    return h.hexdigest()[:16]


def stable_poses(name: str, hull_vertices: np.ndarray, center_mass: np.ndarray,
                 root: str | os.PathLike | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`compute_stable_poses` of object ``name``, read from the cache or computed and cached now."""
    folder = Path(root) if root is not None else cache_dir().parent / "stable_poses"
    path = folder / f"{name}-{_key(hull_vertices, center_mass)}.npz"
    if path.is_file():
        with np.load(path) as f:
            return f["rotations"], f["probabilities"]
    rotations, probabilities = compute_stable_poses(hull_vertices, center_mass)
    folder.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}-", suffix=".npz", dir=folder)
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, rotations=rotations, probabilities=probabilities)
        os.replace(tmp, path)  # atomic: concurrent writers leave one complete file
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return rotations, probabilities
