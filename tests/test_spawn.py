"""Object layouts: resting poses, their cache, the windowed footprint raster, and faster settling."""

import cv2
import numpy as np
import pytest
import trimesh

from ycb_grasp.sim import stable_poses as sp
from ycb_grasp.env import YCBGraspEnv
from ycb_grasp.sim.spawn import _footprint_mask


def test_the_windowed_footprint_marks_the_cells_a_full_grid_raster_marks():
    rng = np.random.default_rng(0)
    shape = (300, 320)
    for _ in range(500):
        pts = (rng.uniform(-40, 360, 2) + rng.normal(0, rng.uniform(2, 60), (10, 2))).astype(np.int32)
        poly, margin = cv2.convexHull(pts), int(rng.integers(1, 6))
        full = np.zeros(shape, np.uint8)
        cv2.fillConvexPoly(full, poly, 1)
        cv2.polylines(full, [poly], True, 1, thickness=2 * margin)
        window, mask = _footprint_mask(poly, margin, shape)
        placed = np.zeros(shape, np.uint8)
        placed[window] = mask
        assert np.array_equal(placed, full)


def test_a_box_rests_on_its_six_faces_the_large_ones_most_often(tmp_path, monkeypatch):
    box = trimesh.creation.box((0.2, 0.1, 0.04)).vertices
    rotations, probs = sp.stable_poses("box", box, np.zeros(3), root=tmp_path)
    assert len(probs) == 6 and probs.sum() == pytest.approx(1.0)
    for R in rotations:
        z = (box @ R.T)[:, 2]
        assert np.sum(np.isclose(z, z.min(), atol=1e-9)) == 4  # a face, not an edge, is down
    largest_down = [abs((R @ [0, 0, 1])[2]) > 0.99 for R in rotations]  # the 0.2 x 0.1 faces
    assert probs[np.array(largest_down)].sum() > 0.5
    monkeypatch.setattr(sp, "compute_stable_poses", lambda *a: pytest.fail("recomputed a cached entry"))
    again, _ = sp.stable_poses("box", box, np.zeros(3), root=tmp_path)
    np.testing.assert_array_equal(again, rotations)
    assert len(list(tmp_path.glob("box-*.npz"))) == 1


def test_resting_spawns_settle_in_fewer_steps_than_tumbling_ones(ycb_root):
    steps = {}
    for mode in ("resting", "random"):
        env = YCBGraspEnv(objects=["003_cracker_box", "006_mustard_bottle", "025_mug", "061_foam_brick"],
                          num_objects=4, spawn_orientation=mode)
        try:
            total = 0
            for seed in range(3):
                env.reset(seed=seed)
                total += round(env.data.time / env.model.opt.timestep)  # physics steps of the final settle
            steps[mode] = total
        finally:
            env.close()
    assert steps["resting"] < 0.6 * steps["random"]


def test_an_unknown_spawn_orientation_is_refused(ycb_root):
    with pytest.raises(ValueError, match="spawn_orientation='upright' is not supported"):
        YCBGraspEnv(objects=["061_foam_brick"], spawn_orientation="upright")
