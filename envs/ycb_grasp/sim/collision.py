"""Collision geometry of the YCB objects: convex parts, computed once and cached on disk.

MuJoCo collides a mesh geom through its convex hull, so a concave object (mug, bowl,
clamps, drill, scissors, banana, pitcher) needs several convex parts to keep its handle,
opening or jaws. Those objects get a CoACD convex decomposition of a decimated copy of the
mesh with coarse settings (seconds per object, deterministic seed); every other object
gets one part, its convex hull.

Frames and units: every part is a small OBJ file in the object's model frame (bbox-centred,
metres), so a geom with ``pos=0`` in the object body places it correctly.

Cache: ``$YCB_GRASP_CACHE/collision`` if that variable is set, else
``platformdirs.user_cache_dir("ycb-grasp")/collision``. One folder per object, named by
the object, the mesh file's sha256 and a hash of the settings, so editing the mesh or the
settings recomputes it. Folders are written to a temporary name and renamed into place
(atomic: a crash never leaves a half-written entry, and concurrent writers are safe).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import platformdirs
import trimesh
from tqdm.auto import tqdm

from ycb_grasp.sim.objects import ObjectModel

CACHE_ENV_VAR = "YCB_GRASP_CACHE"
FORMAT_VERSION = 1

#: Objects whose convex hull would hide a handle, opening or gap: decomposed with CoACD.
CONCAVE: frozenset[str] = frozenset(
    {
        "011_banana",
        "019_pitcher_base",
        "024_bowl",
        "025_mug",
        "035_power_drill",
        "037_scissors",
        "051_large_clamp",
        "052_extra_large_clamp",
    }
)


@dataclass(frozen=True)
class DecompositionSettings:
    """CoACD settings (coarse: a few seconds per object on one core).

    Attributes:
        faces: the mesh is decimated to this many triangles before CoACD.
        threshold: CoACD concavity threshold (relative to the bbox diagonal); larger = fewer parts.
        max_convex_hull: parts are merged down to at most this many.
        preprocess_resolution: voxel resolution of CoACD's manifold pre-processing.
        resolution: surface samples for the concavity metric.
        mcts_nodes, mcts_iterations, mcts_max_depth: CoACD's cutting-plane search budget.
        max_ch_vertex: vertex cap per convex part.
        seed: CoACD random seed (decomposition is deterministic for a fixed seed).
    """

    faces: int = 1000
    threshold: float = 0.15
    max_convex_hull: int = 12
    preprocess_resolution: int = 20
    resolution: int = 400
    mcts_nodes: int = 8
    mcts_iterations: int = 20
    mcts_max_depth: int = 2
    max_ch_vertex: int = 48
    seed: int = 0

    def digest(self) -> str:
        """Short hash of the settings (part of the cache key)."""
        text = json.dumps({"v": FORMAT_VERSION, **asdict(self)}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:12]


@dataclass(frozen=True)
class CollisionGeometry:
    """The convex parts of one object.

    Attributes:
        name: YCB object name.
        method: ``"coacd"`` or ``"hull"``.
        parts: OBJ files, one convex part each, model frame, metres.
        volume: summed volume of the parts, m^3 (used to turn mass into density).
        from_cache: True if read from the cache, False if computed by this call.
    """

    name: str
    method: str
    parts: tuple[Path, ...]
    volume: float
    from_cache: bool


def cache_dir() -> Path:
    """Folder of the collision cache (see the module docstring)."""
    root = os.environ.get(CACHE_ENV_VAR) or platformdirs.user_cache_dir("ycb-grasp")
    return Path(root) / "collision"


def _entry_dir(model: ObjectModel, settings: DecompositionSettings, root: Path) -> Path:
    method_key = settings.digest() if model.name in CONCAVE else "hull"
    return root / f"{model.name}-{model.sha256[:16]}-{method_key}"


def _read_entry(folder: Path, name: str) -> CollisionGeometry | None:
    meta_path = folder / "meta.json"
    if not meta_path.is_file():
        return None
    meta = json.loads(meta_path.read_text())
    parts = tuple(folder / p for p in meta["parts"])
    if not all(p.is_file() for p in parts):
        return None
    return CollisionGeometry(name, meta["method"], parts, float(meta["volume"]), from_cache=True)


def _decompose(model: ObjectModel, settings: DecompositionSettings) -> list[trimesh.Trimesh]:
    """CoACD on a decimated copy of the model-frame mesh; returns convex parts (metres)."""
    import coacd

    mesh = model.trimesh()
    if len(mesh.faces) > settings.faces:
        mesh = mesh.simplify_quadric_decimation(face_count=settings.faces)
    coacd.set_log_level("error")
    raw = coacd.run_coacd(
        coacd.Mesh(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int32)),
        threshold=settings.threshold,
        max_convex_hull=settings.max_convex_hull,
        preprocess_mode="auto",
        preprocess_resolution=settings.preprocess_resolution,
        resolution=settings.resolution,
        mcts_nodes=settings.mcts_nodes,
        mcts_iterations=settings.mcts_iterations,
        mcts_max_depth=settings.mcts_max_depth,
        max_ch_vertex=settings.max_ch_vertex,
        seed=settings.seed,
    )
    return [trimesh.Trimesh(np.asarray(v), np.asarray(f)).convex_hull for v, f in raw]


def _compute(model: ObjectModel, settings: DecompositionSettings) -> tuple[str, list[trimesh.Trimesh]]:
    if model.name in CONCAVE:
        return "coacd", _decompose(model, settings)
    return "hull", [model.trimesh().convex_hull]


def _write_entry(folder: Path, method: str, parts: list[trimesh.Trimesh], model: ObjectModel) -> None:
    """Write parts + meta.json into a temporary folder, then rename it into place atomically."""
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}-", dir=folder.parent))
    try:
        names = []
        for i, part in enumerate(parts):
            name = f"part_{i:03d}.obj"
            part.export(tmp / name)
            names.append(name)
        meta = {
            "format": FORMAT_VERSION,
            "object": model.name,
            "mesh_sha256": model.sha256,
            "method": method,
            "parts": names,
            "volume": float(sum(p.volume for p in parts)),
            "frame": "model frame (bbox-centred), metres",
        }
        (tmp / "meta.json").write_text(json.dumps(meta, indent=1))
        try:
            os.rename(tmp, folder)
        except OSError:
            if not (folder / "meta.json").is_file():
                raise
            # another process finished the same entry first: keep theirs
            shutil.rmtree(tmp, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def collision_geometry(
    model: ObjectModel,
    settings: DecompositionSettings | None = None,
    root: str | os.PathLike | None = None,
) -> CollisionGeometry:
    """Convex parts of one object, from the cache or computed (and cached) now.

    Args:
        model: the object (its mesh sha256 is part of the cache key).
        settings: CoACD settings for concave objects (default: :class:`DecompositionSettings`).
        root: cache folder; default :func:`cache_dir`.
    """
    settings = settings or DecompositionSettings()
    folder = _entry_dir(model, settings, Path(root) if root is not None else cache_dir())
    cached = _read_entry(folder, model.name)
    if cached is not None:
        return cached
    method, parts = _compute(model, settings)
    _write_entry(folder, method, parts, model)
    entry = _read_entry(folder, model.name)
    if entry is None:
        raise RuntimeError(f"collision cache entry {folder} is unreadable right after writing it")
    return CollisionGeometry(entry.name, entry.method, entry.parts, entry.volume, from_cache=False)


def collision_geometries(
    models: list[ObjectModel],
    settings: DecompositionSettings | None = None,
    root: str | os.PathLike | None = None,
    progress: bool = True,
) -> dict[str, CollisionGeometry]:
    """:func:`collision_geometry` for several objects, with a progress bar over the ones computed."""
    settings = settings or DecompositionSettings()
    base = Path(root) if root is not None else cache_dir()
    missing = {m.name for m in models if _read_entry(_entry_dir(m, settings, base), m.name) is None}
    out: dict[str, CollisionGeometry] = {}
    bar = tqdm(total=len(missing), desc="collision geometry (CoACD, cached)", unit="obj",
               disable=not progress or not missing)
    for m in models:
        if m.name in missing:
            bar.set_postfix_str(m.name)
        out[m.name] = collision_geometry(m, settings, base)
        if m.name in missing:
            bar.update(1)
    bar.close()
    return out
