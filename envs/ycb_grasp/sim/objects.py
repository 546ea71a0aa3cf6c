"""The 21 YCB-Video objects: catalogue, model locations and mesh loading.

Frames and units
----------------
Every mesh is used in its *model frame*: the source mesh's axes, re-centred on the
centre of its axis-aligned bounding box (the BOP YCB-V convention). All lengths here are
metres; :func:`ycb_grasp.bop.models.models_info_entry` converts to the BOP millimetres.

Where models are found (first hit wins)
---------------------------------------
1. an explicit ``root`` argument,
2. the environment variable ``YCB_GRASP_MODELS``,
3. the per-user cache ``platformdirs.user_cache_dir("ycb-grasp")/models``, which
   ``ycb-grasp download-assets`` fills.

Two layouts are read: the official YCB one (``<root>/<name>/google_16k/textured.obj`` with
``texture_map.png``) and the BOP one (``<root>/models/obj_0000NN.ply`` or
``<root>/obj_0000NN.ply``, millimetres, already bbox-centred, with ``models_info.json``).
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import platformdirs
import trimesh

import ycbv

ENV_VAR = "YCB_GRASP_MODELS"
DOWNLOAD_HINT = "run `ycb-grasp download-assets` (or set YCB_GRASP_MODELS to a folder holding the models)"


@dataclass(frozen=True)
class ObjectSpec:
    """Static facts of one YCB-Video object.

    Attributes:
        obj_id: BOP YCB-V object id, 1..21.
        name: YCB name, e.g. ``"025_mug"``.
        mass: mass in kg, from the YCB object set's published weights.
        symmetric: True for the five objects the YOLOPose paper evaluates with ADD-S.
        friction: sliding friction coefficient used in simulation.
    """

    obj_id: int
    name: str
    mass: float
    symmetric: bool = False
    friction: float = 0.9


# Masses: Calli et al., "The YCB Object and Model Set" (2015), Table 1, in kg. Names, obj_ids
# (the order) and the paper's symmetric set come from :mod:`ycbv`, the one catalogue of YCB-V.
MASS_KG: dict[str, float] = {
    "002_master_chef_can": 0.414, "003_cracker_box": 0.411, "004_sugar_box": 0.514, "005_tomato_soup_can": 0.349,
    "006_mustard_bottle": 0.603, "007_tuna_fish_can": 0.171, "008_pudding_box": 0.187, "009_gelatin_box": 0.097,
    "010_potted_meat_can": 0.370, "011_banana": 0.066, "019_pitcher_base": 0.178, "021_bleach_cleanser": 1.131,
    "024_bowl": 0.147, "025_mug": 0.118, "035_power_drill": 0.895, "036_wood_block": 0.729, "037_scissors": 0.082,
    "040_large_marker": 0.0158, "051_large_clamp": 0.125, "052_extra_large_clamp": 0.102, "061_foam_brick": 0.028,
}
assert set(MASS_KG) == set(ycbv.CLASS_NAMES), "every YCB-V object needs its mass"
CATALOG: tuple[ObjectSpec, ...] = tuple(
    ObjectSpec(i, name, MASS_KG[name], symmetric=i in ycbv.SYMMETRIC_IDS) for i, name in enumerate(ycbv.CLASS_NAMES, 1))
NAMES: tuple[str, ...] = tuple(s.name for s in CATALOG)
SYMMETRIC_IDS: tuple[int, ...] = tuple(s.obj_id for s in CATALOG if s.symmetric)


class ModelsNotFoundError(FileNotFoundError):
    """Raised when the object models are not on disk; the message names the fix."""


def spec(key: int | str) -> ObjectSpec:
    """Look an object up by obj_id, YCB code, full or short name (:func:`ycbv.obj_id_of`).

    Raises:
        ValueError: an unknown or ambiguous key (the message lists the accepted forms).
    """
    return CATALOG[ycbv.obj_id_of(key) - 1]


def resolve_names(keys: list[int | str] | tuple[int | str, ...] | None) -> list[str]:
    """Turn a list of ids or names (None = all 21) into full names, validating each."""
    if keys is None:
        return list(NAMES)
    if len(keys) == 0:
        raise ValueError("the object list is empty; pass at least one YCB-Video object name or id")
    return [spec(k).name for k in keys]


def default_cache_dir() -> Path:
    """Per-user folder that ``ycb-grasp download-assets`` fills."""
    return Path(platformdirs.user_cache_dir("ycb-grasp")) / "models"


def models_root(root: str | os.PathLike | None = None) -> Path:
    """Find the folder holding the YCB models (argument, then ``$YCB_GRASP_MODELS``, then the cache).

    Raises:
        ModelsNotFoundError: if the chosen folder does not exist.
    """
    if root is not None:
        path, origin = Path(root), "the given root"
    elif os.environ.get(ENV_VAR):
        path, origin = Path(os.environ[ENV_VAR]), f"${ENV_VAR}"
    else:
        path, origin = default_cache_dir(), "the download cache"
    if not path.is_dir():
        raise ModelsNotFoundError(f"YCB models folder {path} ({origin}) does not exist: {DOWNLOAD_HINT}")
    return path


def find_model_files(root: Path, s: ObjectSpec) -> tuple[Path, Path | None, str]:
    """Locate the mesh and texture of one object in either layout; returns (mesh, texture, layout)."""
    ycb = root / s.name / "google_16k" / "textured.obj"
    if ycb.is_file():
        tex = ycb.with_name("texture_map.png")
        return ycb, tex if tex.is_file() else None, "ycb"
    for folder in (root / "models", root):
        ply = folder / f"obj_{s.obj_id:06d}.ply"
        if ply.is_file():
            tex = ply.with_suffix(".png")
            return ply, tex if tex.is_file() else None, "bop"
    raise ModelsNotFoundError(
        f"no model of {s.name} (obj_id {s.obj_id}) under {root}: expected {ycb} or "
        f"{root / 'models' / f'obj_{s.obj_id:06d}.ply'}; {DOWNLOAD_HINT}"
    )


@dataclass(frozen=True)
class ObjectModel:
    """One object's mesh on disk plus its catalogue facts.

    ``vertices`` and ``faces`` are in the model frame (bbox-centred, metres).
    ``source_offset`` is the bbox centre in the file's own frame (metres): a point ``p``
    of the file maps to ``p - source_offset`` in the model frame.
    """

    spec: ObjectSpec
    mesh_path: Path
    texture_path: Path | None
    layout: str
    _mesh: trimesh.Trimesh = field(repr=False, compare=False)

    @property
    def obj_id(self) -> int:
        return self.spec.obj_id

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def symmetric(self) -> bool:
        return self.spec.symmetric

    @cached_property
    def source_offset(self) -> np.ndarray:
        lo, hi = self._mesh.bounds
        return (lo + hi) / 2.0

    @cached_property
    def vertices(self) -> np.ndarray:
        """(V, 3) float64 vertices in the model frame, metres."""
        return np.asarray(self._mesh.vertices, dtype=np.float64) - self.source_offset

    @property
    def faces(self) -> np.ndarray:
        """(F, 3) int triangle indices."""
        return np.asarray(self._mesh.faces)

    @cached_property
    def extents(self) -> np.ndarray:
        """(3,) bounding-box size along the model axes, metres."""
        lo, hi = self._mesh.bounds
        return hi - lo

    @cached_property
    def hull_vertices(self) -> np.ndarray:
        """(H, 3) the vertices on the mesh's convex hull, model frame, metres: every extreme point of the
        model (its lowest point in any pose, its farthest pair) is one of them."""
        from scipy.spatial import ConvexHull

        return self.vertices[ConvexHull(self.vertices).vertices]

    @cached_property
    def diameter(self) -> float:
        """Largest distance between two mesh vertices, metres (BOP's model diameter)."""
        from scipy.spatial.distance import pdist

        return float(pdist(self.hull_vertices).max())

    @cached_property
    def sha256(self) -> str:
        """Hash of the mesh file's bytes: the cache key for derived data."""
        return hashlib.sha256(self.mesh_path.read_bytes()).hexdigest()

    def trimesh(self) -> trimesh.Trimesh:
        """A copy of the mesh in the model frame (metres), visuals kept."""
        mesh = self._mesh.copy()
        mesh.apply_translation(-self.source_offset)
        return mesh

    def sample_points(self, n: int = 1500, seed: int = 0) -> np.ndarray:
        """(n, 3) points sampled uniformly on the surface, model frame, metres; seeded."""
        points, _ = trimesh.sample.sample_surface(self._mesh, n, seed=seed)
        return np.asarray(points, dtype=np.float64) - self.source_offset


def load_model(key: int | str, root: str | os.PathLike | None = None) -> ObjectModel:
    """Load one object's model (mesh read from disk; metres, model frame).

    Args:
        key: obj_id, full or short name.
        root: models folder; defaults as described in the module docstring.
    """
    s = spec(key)
    mesh_path, tex, layout = find_model_files(models_root(root), s)
    mesh = trimesh.load(mesh_path, force="mesh", process=False)
    if layout == "bop":
        mesh.apply_scale(1e-3)
    return ObjectModel(s, mesh_path, tex, layout, mesh)


def load_models(keys=None, root: str | os.PathLike | None = None) -> dict[int, ObjectModel]:
    """Load several models, keyed by obj_id (None = all 21)."""
    return {spec(n).obj_id: load_model(n, root) for n in resolve_names(keys)}
