"""Write a BOP ``models/`` folder (PLY in mm + ``models_info.json``) from the object library.

Each ``obj_0000NN.ply`` is the object's mesh in its model frame (bbox-centred, as
:mod:`ycb_grasp.sim.objects` defines it) scaled to millimetres, binary PLY with per-vertex
texture coordinates ``texture_u``/``texture_v`` and a ``comment TextureFile obj_0000NN.png``
header line when the source has a texture (the texture is copied next to it), which is what
the BOP toolkit and :func:`ycb_grasp.sim.objects.load_model` read.

``models_info.json`` holds per obj_id: ``diameter``, ``min_x/y/z``, ``max_x/y/z``,
``size_x/y/z`` (mm) and, for the five objects the YOLOPose paper treats as symmetric,
``symmetries_discrete`` (4x4 row-major model->model transforms, translation in mm) and/or
``symmetries_continuous`` (``{"axis": unit vector, "offset": point on the axis in mm}``).

Symmetries are measured on the mesh, not copied from BOP, because our meshes' frames differ
from the BOP YCB-V models' frames. Continuous: about each bbox axis whose two other extents
agree, 12 rotations by k*360/13 degrees (13 is prime, so no discrete symmetry of order
2, 3, 4 or 6 passes them all) must each keep the surface in place. Discrete: the 23
non-identity rotations that map the bbox axes onto themselves (the cube's rotation group,
about the bbox centre) whose bbox extents stay put, each refined by ICP (it may move at most
:data:`MAX_ICP_ROTATION_DEG` and a tenth of the diameter, so it cannot slide back to the
identity). A transform passes when the mean distance of transformed surface samples to the
nearest original surface sample is below :data:`SYMMETRY_TOLERANCE` times the diameter.
Rotations about a continuous axis are not listed as discrete. The surface check is purely
geometric: texture is not considered.
"""

from __future__ import annotations

import itertools
import json
import os
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation
from tqdm.auto import tqdm

from ycb_grasp.sim.objects import ObjectModel, load_model, resolve_names, spec

SYMMETRY_TOLERANCE = 0.018  # mean surface deviation / diameter below which a transform is a symmetry
MAX_ICP_ROTATION_DEG = 10.0
N_REFERENCE_POINTS = 30_000
N_QUERY_POINTS = 8_000
N_ICP_POINTS = 3_000
CONTINUOUS_TEST_STEPS = 13


@dataclass(frozen=True)
class Symmetries:
    """Symmetries of one model in its model frame (metres).

    Attributes:
        discrete: (K, 4, 4) transforms T with T applied to the model giving the same surface.
        continuous: (axis (3,) unit vector, offset (3,) metres) pairs.
        scores: transform description -> mean deviation / diameter of every tested candidate.
    """

    discrete: np.ndarray
    continuous: tuple[tuple[np.ndarray, np.ndarray], ...]
    scores: dict[str, float]


def _cube_rotations() -> np.ndarray:
    """(23, 3, 3) signed permutation matrices with determinant +1, identity excluded."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1, -1), repeat=3):
            R = np.zeros((3, 3))
            R[range(3), perm] = signs
            if np.linalg.det(R) > 0 and not np.allclose(R, np.eye(3)):
                out.append(R)
    return np.array(out)


def _describe(R: np.ndarray) -> str:
    rotvec = Rotation.from_matrix(R).as_rotvec()
    angle = np.degrees(np.linalg.norm(rotvec))
    axis = rotvec / max(np.linalg.norm(rotvec), 1e-12)
    return f"rot {angle:.0f} deg about [{axis[0]:+.2f} {axis[1]:+.2f} {axis[2]:+.2f}]"


def _candidate_frames(model: ObjectModel) -> list[tuple[np.ndarray, np.ndarray]]:
    """Frames whose axes may be symmetry axes: (F (4, 4) model->frame, extents (3,) metres).

    The model frame itself (axis-aligned bbox) and trimesh's minimum-volume oriented box,
    which finds the axes of a block that sits rotated inside its axis-aligned bbox.
    """
    to_obb, obb_extents = trimesh.bounds.oriented_bounds(model.vertices)
    return [(np.eye(4), model.extents), (np.asarray(to_obb, dtype=np.float64), np.asarray(obb_extents))]


def _same_rotation(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two found symmetries are one (found from both frames, or refined part-way).

    A bounded shape has at most one symmetry per rotation, and distinct elements of a finite
    rotation group of order up to 36 differ by at least 10 degrees.
    """
    return np.degrees(Rotation.from_matrix(a[:3, :3] @ b[:3, :3].T).magnitude()) < MAX_ICP_ROTATION_DEG


def detect_symmetries(model: ObjectModel, tolerance: float = SYMMETRY_TOLERANCE, seed: int = 0) -> Symmetries:
    """Find the model's rotational symmetries as described in the module docstring (seeded)."""
    reference = model.sample_points(N_REFERENCE_POINTS, seed=seed)  # (N, 3) metres
    query = model.sample_points(N_QUERY_POINTS, seed=seed + 1)  # (M, 3) metres
    probe = model.sample_points(N_QUERY_POINTS // 2, seed=seed + 2)  # (M/2, 3) metres
    tree = cKDTree(reference)
    diameter = model.diameter
    scores: dict[str, float] = {}

    cap = 3 * tolerance * diameter  # distances are capped: far misses cost the same, and fast

    def mean_capped(target: cKDTree, points: np.ndarray) -> float:
        d = target.query(points, distance_upper_bound=cap, workers=-1)[0]
        return float(np.minimum(d, cap).mean())

    def score(T: np.ndarray) -> float:
        moved = query @ T[:3, :3].T + T[:3, 3]  # (M, 3)
        forward = mean_capped(tree, moved)  # moved samples lie on the surface ...
        backward = mean_capped(cKDTree(moved), probe)  # ... and cover all of it
        return max(forward, backward) / diameter

    frames = _candidate_frames(model)
    continuous: list[tuple[np.ndarray, np.ndarray]] = []
    for frame_name, (F, extents) in zip(("bbox", "obb"), frames):
        F_inv = np.linalg.inv(F)
        centre = F_inv[:3, 3]  # frame origin in the model frame
        for axis_index in range(3):
            others = extents[np.arange(3) != axis_index]
            if abs(others[0] - others[1]) > tolerance * diameter:
                continue
            axis = F_inv[:3, axis_index]
            if any(abs(axis @ a) > np.cos(np.radians(5.0)) for a, _ in continuous):
                continue
            angles = 2 * np.pi * np.arange(1, CONTINUOUS_TEST_STEPS) / CONTINUOUS_TEST_STEPS
            worst = 0.0
            for angle in angles:
                R = Rotation.from_rotvec(angle * axis).as_matrix()
                worst = max(worst, score(_homogeneous(R, centre - R @ centre)))
            scores[f"continuous about {frame_name} axis {'xyz'[axis_index]}"] = worst
            if worst < tolerance:
                continuous.append((axis, centre))

    passed: list[tuple[float, np.ndarray]] = []
    for frame_name, (F, extents) in zip(("bbox", "obb"), frames):
        F_inv = np.linalg.inv(F)
        for P in _cube_rotations():
            if np.abs(np.abs(P) @ extents - extents).max() > tolerance * diameter:
                continue
            T0 = F_inv @ _homogeneous(P) @ F  # rotation about the frame's centre, model frame
            if any(np.allclose(T0[:3, :3] @ axis, axis, atol=0.05) for axis, _ in continuous):
                continue
            best_T, best = T0, score(T0)
            if best < 3 * tolerance:
                T1, _, _ = trimesh.registration.icp(query[:N_ICP_POINTS], reference, initial=T0, max_iterations=50,
                                                    reflection=False, scale=False)
                drift = np.degrees(Rotation.from_matrix(T1[:3, :3] @ T0[:3, :3].T).magnitude())
                if drift < MAX_ICP_ROTATION_DEG and np.linalg.norm(T1[:3, 3] - T0[:3, 3]) < 0.1 * diameter:
                    s1 = score(T1)
                    if s1 < best:
                        best_T, best = T1, s1
            scores[f"{frame_name} {_describe(P)}"] = best
            if best < tolerance:
                passed.append((best, best_T))
    discrete: list[np.ndarray] = []
    for _, T in sorted(passed, key=lambda p: p[0]):  # best first; drop its near-duplicates
        if not any(_same_rotation(T, kept) for kept in discrete):
            discrete.append(T)
    return Symmetries(np.array(discrete).reshape(-1, 4, 4), tuple(continuous), scores)


def _homogeneous(R: np.ndarray, t: np.ndarray | None = None) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    if t is not None:
        T[:3, 3] = t
    return T


def models_info_entry(model: ObjectModel, symmetries: Symmetries | None = None) -> dict:
    """One ``models_info.json`` record (mm) for a model; symmetries only when given."""
    extents_mm = model.extents * 1000.0
    lo = -extents_mm / 2.0  # model frame is bbox-centred
    entry = {"diameter": model.diameter * 1000.0}
    entry.update({f"min_{a}": float(v) for a, v in zip("xyz", lo)})
    entry.update({f"max_{a}": float(v) for a, v in zip("xyz", lo + extents_mm)})
    entry.update({f"size_{a}": float(v) for a, v in zip("xyz", extents_mm)})
    if symmetries is not None and len(symmetries.discrete):
        mm = symmetries.discrete.copy()
        mm[:, :3, 3] *= 1000.0
        entry["symmetries_discrete"] = [T.reshape(-1).tolist() for T in mm]
    if symmetries is not None and symmetries.continuous:
        entry["symmetries_continuous"] = [
            {"axis": axis.tolist(), "offset": (offset * 1000.0).tolist()} for axis, offset in symmetries.continuous
        ]
    return entry


def _export_ply(model: ObjectModel, path: Path) -> None:
    """Binary PLY in mm, model frame; UVs as texture_u/texture_v and a TextureFile comment."""
    mesh = model.trimesh()
    mesh.apply_scale(1000.0)
    uv = getattr(mesh.visual, "uv", None)
    data = trimesh.exchange.ply.export_ply(mesh, encoding="binary", vertex_normal=False)
    header_end = data.index(b"end_header\n")
    header = data[:header_end].decode("ascii")
    if uv is not None and len(uv) == len(mesh.vertices) and model.texture_path is not None:
        header = re.sub(r"property (float|double) s\n", r"property \1 texture_u\n", header)
        header = re.sub(r"property (float|double) t\n", r"property \1 texture_v\n", header)
        if "texture_u" not in header:
            raise RuntimeError(f"trimesh wrote no texture coordinates for {model.name}; header:\n{header}")
        lines = header.split("\n")
        lines.insert(2, f"comment TextureFile {path.with_suffix('.png').name}")
        header = "\n".join(lines)
    path.write_bytes(header.encode("ascii") + data[header_end:])


def write_bop_models(out_dir: str | os.PathLike, obj_ids: list[int | str] | None = None,
                     root: str | os.PathLike | None = None, symmetries: bool = True,
                     progressbar: bool = True) -> Path:
    """Write ``out_dir/models/`` (obj_0000NN.ply + .png, models_info.json); returns that folder.

    Args:
        out_dir: dataset root; ``models/`` is created inside it.
        obj_ids: objects to write (ids or names; None = all 21).
        root: where the source models are (see :func:`ycb_grasp.sim.objects.models_root`).
        symmetries: measure and record the symmetric objects' symmetries (a few seconds each).
        progressbar: show a tqdm bar over the objects.
    """
    folder = Path(out_dir) / "models"
    folder.mkdir(parents=True, exist_ok=True)
    info_path = folder / "models_info.json"
    info = json.loads(info_path.read_text()) if info_path.is_file() else {}
    for name in tqdm(resolve_names(obj_ids), desc="BOP models", unit="obj", disable=not progressbar):
        model = load_model(spec(name).obj_id, root)
        ply = folder / f"obj_{model.obj_id:06d}.ply"
        _export_ply(model, ply)
        if model.texture_path is not None:
            shutil.copyfile(model.texture_path, ply.with_suffix(".png"))
        sym = detect_symmetries(model) if symmetries and model.symmetric else None
        info[str(model.obj_id)] = models_info_entry(model, sym)
    info = {k: info[k] for k in sorted(info, key=int)}
    info_path.write_text(json.dumps(info, indent=2))
    return folder
