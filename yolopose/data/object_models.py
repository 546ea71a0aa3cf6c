"""Object models of a BOP dataset for the losses, metrics and overlays.

A BOP ``models/`` folder holds ``obj_0000NN.ply`` meshes in MILLIMETRES, already centred on
their bounding box (the model frame), and ``models_info.json`` (diameter, size in mm). Here
everything is converted to METRES:

* ``points``: 1.5k points per object sampled uniformly on the surface (seeded; PoseCNN's
  PLoss/SLoss and the ADD metrics use them);
* ``extents``: bounding-box size (for the IBB keypoints) and ``diameters`` (the BOP value the
  0.1 d threshold refers to), from ``models_info.json`` via :func:`yolopose.data.bop.load_models_info`;
* ``meshes``: vertices and faces, for the contour overlays;
* ``models_hash``: sha256 over the ply files, stored in checkpoints.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import trimesh

from yolopose.data.bop import load_models_info
from yolopose.visualize import Mesh

MM = 1e-3
CENTRE_TOLERANCE = 1e-3  # metres: how far a mesh's bbox centre may sit from the model origin


@dataclass(frozen=True)
class ObjectModels:
    """Per-object geometry keyed by obj_id; all lengths in metres, model frame (bbox-centred)."""

    points: dict[int, np.ndarray]  # (P, 3)
    extents: dict[int, np.ndarray]  # (3,)
    diameters: dict[int, float]
    meshes: dict[int, Mesh]
    symmetric_ids: frozenset[int]
    models_hash: str

    @property
    def obj_ids(self) -> list[int]:
        return sorted(self.points)

    def stacked_points(self, num_classes: int) -> torch.Tensor:
        """(C, P, 3) points indexed by label = obj_id - 1, for :class:`yolopose.losses.criterion.SetCriterion`.

        Classes without a model get zeros: they never occur in the targets, because the dataset
        refuses annotations of objects without a model.
        """
        extra = [i for i in self.points if not 1 <= i <= num_classes]
        if extra:
            raise ValueError(f"models for obj_ids {extra} lie outside the {num_classes} classes of the config")
        n = len(next(iter(self.points.values())))
        out = torch.zeros(num_classes, n, 3)
        for i, pts in self.points.items():
            out[i - 1] = torch.as_tensor(pts, dtype=torch.float32)
        return out

    def symmetric_mask(self, num_classes: int) -> torch.Tensor:
        """(C,) bool, True for the symmetric classes (label = obj_id - 1)."""
        mask = torch.zeros(num_classes, dtype=torch.bool)
        for i in self.symmetric_ids:
            if 1 <= i <= num_classes:
                mask[i - 1] = True
        return mask


def models_dir_of_split(split_dir: str | os.PathLike) -> Path:
    """``models/`` of the BOP dataset a split folder belongs to (``ycbv/test`` -> ``ycbv/models``)."""
    models_dir = Path(split_dir).parent / "models"
    if not (models_dir / "models_info.json").is_file():
        raise FileNotFoundError(f"{models_dir / 'models_info.json'} does not exist: a BOP dataset keeps its object "
                                f"models (obj_0000NN.ply in mm + models_info.json) in models/ beside the split {split_dir}")
    return models_dir


def load_object_models(models_dir: str | os.PathLike, symmetric_ids: frozenset[int], n_points: int = 1500,
                       seed: int = 0) -> ObjectModels:
    """Read every ``obj_*.ply`` listed in ``models_info.json`` of a BOP ``models/`` folder (mm -> m).

    ``n_points`` surface points are sampled per object with seed ``seed + obj_id``.
    """
    models_dir = Path(models_dir)
    info = load_models_info(models_dir / "models_info.json")
    if not info:
        raise ValueError(f"{models_dir / 'models_info.json'} lists no objects")
    points, meshes, digest = {}, {}, hashlib.sha256()
    for obj_id in sorted(info):
        ply = models_dir / f"obj_{obj_id:06d}.ply"
        if not ply.is_file():
            raise FileNotFoundError(f"{models_dir / 'models_info.json'} lists object {obj_id} but {ply} does not exist")
        mesh = trimesh.load(ply, force="mesh", process=False)
        mesh.apply_scale(MM)
        centre = mesh.bounds.mean(0)
        if np.abs(centre).max() > CENTRE_TOLERANCE:
            raise ValueError(f"{ply} is not centred on its bounding box (centre {centre.tolist()} m); "
                             "BOP models are in the bbox-centred model frame")
        sampled, _ = trimesh.sample.sample_surface(mesh, n_points, seed=seed + obj_id)
        points[obj_id] = np.asarray(sampled, dtype=np.float64)
        meshes[obj_id] = Mesh(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces))
        digest.update(f"{obj_id}:".encode() + hashlib.sha256(ply.read_bytes()).digest())
    return ObjectModels(points, {i: m.size.copy() for i, m in info.items()}, {i: m.diameter for i, m in info.items()},
                        meshes, frozenset(symmetric_ids), digest.hexdigest())
