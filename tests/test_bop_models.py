"""ycb_grasp.bop.models: measured symmetries and the models_info.json the BOP reader reads."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from ycb_grasp.bop.models import SYMMETRY_TOLERANCE, detect_symmetries, write_bop_models
from ycb_grasp.sim.objects import load_model
from yolopose.data.bop import load_models_info


def _deviation(model, T: np.ndarray) -> float:
    """Mean distance of transformed surface points to the surface, / diameter (fresh samples)."""
    points = model.sample_points(4000, seed=11)
    surface = cKDTree(model.sample_points(40000, seed=12))
    return float(surface.query(points @ T[:3, :3].T + T[:3, 3])[0].mean() / model.diameter)


def test_bowl_is_continuous_about_its_axis_of_revolution(ycb_root):
    bowl = load_model("024_bowl", root=ycb_root)
    sym = detect_symmetries(bowl)
    assert len(sym.discrete) == 0 and len(sym.continuous) == 1
    axis, offset = sym.continuous[0]
    thin = int(np.argmin(bowl.extents))  # a bowl is flat along its axis of revolution
    assert abs(axis[thin]) == pytest.approx(1.0)
    np.testing.assert_allclose(offset, 0.0)
    R = Rotation.from_rotvec(np.radians(37) * axis).as_matrix()
    T = np.eye(4)
    T[:3, :3] = R
    assert _deviation(bowl, T) < SYMMETRY_TOLERANCE


def test_foam_brick_discrete_symmetries_hold_and_a_mug_has_none(ycb_root):
    brick = load_model("061_foam_brick", root=ycb_root)
    sym = detect_symmetries(brick)
    assert len(sym.continuous) == 0 and len(sym.discrete) >= 3
    long_axis = np.eye(3)[int(np.argmax(brick.extents))]
    half_turns = 0
    for T in sym.discrete:
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
        assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)
        assert _deviation(brick, T) < SYMMETRY_TOLERANCE
        rotvec = Rotation.from_matrix(T[:3, :3]).as_rotvec()
        half_turns += np.degrees(np.linalg.norm(rotvec)) > 170 and abs(rotvec @ long_axis) > 0.95 * np.pi
    assert half_turns == 1
    mug = detect_symmetries(load_model("025_mug", root=ycb_root))
    assert len(mug.discrete) == 0 and len(mug.continuous) == 0
    assert min(mug.scores.values()) > SYMMETRY_TOLERANCE


def test_models_info_round_trip_through_the_bop_reader(ycb_root, tmp_path):
    folder = write_bop_models(tmp_path, ["bowl", "large_clamp"], root=ycb_root, progressbar=False)
    info = load_models_info(folder / "models_info.json")
    bowl, clamp = load_model(13, root=ycb_root), load_model(19, root=ycb_root)
    assert info[13].diameter == pytest.approx(bowl.diameter)
    np.testing.assert_allclose(info[13].size, bowl.extents)
    np.testing.assert_allclose(info[13].min_corner, -bowl.extents / 2)
    assert len(info[13].symmetries_continuous) == 1 and len(info[13].symmetries_discrete) == 0
    assert len(info[19].symmetries_discrete) == 1
    T = info[19].symmetries_discrete[0]  # translation back in metres
    assert np.linalg.norm(T[:3, 3]) < 0.1 * clamp.diameter
    assert np.degrees(Rotation.from_matrix(T[:3, :3]).magnitude()) == pytest.approx(180.0, abs=2.0)
    assert _deviation(clamp, T) < SYMMETRY_TOLERANCE
