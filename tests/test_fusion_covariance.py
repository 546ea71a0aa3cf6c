"""The second look's covariance fusion: ray covariances, the fused pose, and the per-camera calibration."""

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ycb_grasp.estimators import Estimate
from ycb_grasp.policies.fusion import ViewUncertainty, fuse, load_uncertainties, ray_covariance, to_world
from ycb_grasp.policies.second_look import SecondLookConfig
from ycb_grasp.tools.fusion_calibration import ray_errors, view_errors


def _camera_looking_at(point, eye):
    """(4, 4) OpenCV camera -> world at ``eye`` whose optical axis (+z) points at ``point``."""
    z = np.asarray(point, float) - eye
    z /= np.linalg.norm(z)
    x = np.cross([0.0, 0.0, 1.0] if abs(z[2]) < 0.9 else [1.0, 0.0, 0.0], z)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = np.stack([x, np.cross(z, x), z], axis=1), eye
    return T


def test_a_ray_covariance_has_the_depth_sigma_along_the_ray_and_the_lateral_one_across():
    t = np.array([0.1, -0.2, 0.6])
    values, vectors = np.linalg.eigh(ray_covariance(t, 0.005, 0.03))
    np.testing.assert_allclose(values, [0.005 ** 2, 0.005 ** 2, 0.03 ** 2])
    np.testing.assert_allclose(abs(vectors[:, 2] @ t) / np.linalg.norm(t), 1.0)
    with pytest.raises(ValueError, match="metres > 0"):
        ray_covariance(t, 0.0, 0.03)


def test_two_cameras_at_right_angles_take_each_others_precise_directions():
    truth = np.array([0.05, 0.1, 0.05])
    sigma = (0.004, 0.04)
    views = []
    for eye, depth_error, rotation in (([0.6, 0.1, 0.05], 0.05, 0.1), ([0.05, -0.5, 0.05], -0.04, 0.5)):  # -x, +y
        T_wc = _camera_looking_at(truth, np.array(eye, float))
        ray = (truth - T_wc[:3, 3]) / np.linalg.norm(truth - T_wc[:3, 3])
        t_world = truth + depth_error * ray + np.array([0.0, 0.0, 0.002])  # mostly wrong in depth
        t_cam = T_wc[:3, :3].T @ (t_world - T_wc[:3, 3])
        R_cam = Rotation.from_euler("z", rotation).as_matrix()
        views.append(to_world(Estimate(3, 0.9 if rotation < 0.3 else 0.95, R_cam, t_cam), T_wc,
                              ViewUncertainty(*sigma, rotation=rotation)))
    fused = fuse(views, "covariance")
    assert np.linalg.norm(fused.T_world_obj[:3, 3] - truth) < 0.004  # each view is >= 4 cm off
    mean = fuse(views, "weighted").T_world_obj[:3, 3]
    assert np.linalg.norm(mean - truth) > 0.03  # the plain mean keeps half of each depth error
    assert np.linalg.eigvalsh(fused.cov).max() < sigma[0] ** 2 * 1.01  # no direction is left unsure
    # the rotation of the camera that reads orientations best, not of the best score (the second view)
    np.testing.assert_array_equal(fused.T_world_obj[:3, :3], views[0].T_world_obj[:3, :3])
    assert fused.score == 0.95 and fused.rotation_error == 0.1
    same = [to_world(Estimate(3, score, Rotation.from_euler("z", yaw).as_matrix(), [0.0, 0.0, 0.5]), np.eye(4),
                     ViewUncertainty(0.01, 0.03, 0.2)) for score, yaw in ((0.5, 0.1), (0.9, 0.2), (0.9, 0.3))]
    # one camera's views: the best score, and of equal scores the later view
    np.testing.assert_array_equal(fuse(same, "covariance").T_world_obj[:3, :3], same[2].T_world_obj[:3, :3])


def test_the_covariance_rule_needs_sigmas_everywhere():
    T_wc = np.eye(4)
    bare = to_world(Estimate(3, 0.9, np.eye(3), [0.0, 0.0, 0.5]), T_wc)
    sure = to_world(Estimate(3, 0.9, np.eye(3), [0.0, 0.01, 0.5]), T_wc, ViewUncertainty(0.01, 0.02, 0.2))
    assert bare.cov is None and sure.cov.shape == (3, 3) and sure.rotation_error == 0.2
    with pytest.raises(ValueError, match="needs every view's uncertainty"):
        fuse([bare, sure], "covariance")
    assert fuse([sure], "covariance") is sure
    with pytest.raises(ValueError, match="rotation error >= 0"):
        ViewUncertainty(0.01, 0.02, -1.0)
    with pytest.raises(ValueError, match="fusion_calibration=FILE.json"):
        SecondLookConfig(fusion="covariance")
    with pytest.raises(ValueError, match="min_score must be a score in \\[0, 1\\]"):
        SecondLookConfig(min_score=1.5)
    wrist = ViewUncertainty(0.005, 0.02, 0.3)
    with pytest.raises(ValueError, match="missing \\['wrist'\\]"):
        SecondLookConfig(fusion="covariance", uncertainty={"scene": wrist})
    cfg = SecondLookConfig(fusion="covariance", uncertainty={"scene": ViewUncertainty(0.01, 0.03, 0.2), "wrist": wrist})
    assert cfg.view_uncertainty("wrist") == wrist and SecondLookConfig().view_uncertainty("wrist") is None
    with pytest.raises(ValueError, match="no calibrated uncertainty for camera 'hand'"):
        cfg.view_uncertainty("hand")


CALIBRATION = {"scene": {"lateral": 0.007, "depth": 0.032, "rotation": 0.2},
               "wrist": {"lateral": 0.005, "depth": 0.02, "rotation": 0.5}}


def test_uncertainties_load_from_the_calibration_file_and_bad_ones_are_refused(tmp_path):
    path = tmp_path / "calibration.json"
    path.write_text(json.dumps({"uncertainty": CALIBRATION, "cameras": {}}))
    assert load_uncertainties(path) == {"scene": ViewUncertainty(0.007, 0.032, 0.2),
                                        "wrist": ViewUncertainty(0.005, 0.02, 0.5)}
    assert SecondLookConfig(fusion="covariance", uncertainty=str(path)).uncertainty == load_uncertainties(path)
    with pytest.raises(FileNotFoundError, match="calibrate-fusion"):
        load_uncertainties(tmp_path / "none.json")
    (tmp_path / "other.json").write_text("{}")
    with pytest.raises(ValueError, match="no 'uncertainty' entry"):
        load_uncertainties(tmp_path / "other.json")
    with pytest.raises(ValueError, match="camera 'wrist': an uncertainty has the fields lateral, depth"):
        load_uncertainties({"scene": CALIBRATION["scene"], "wrist": {"lateral": 0.005}})


def test_calibrated_sigmas_recover_known_error_spreads():
    rng = np.random.default_rng(0)
    records = []
    for _ in range(4000):
        t = rng.uniform([-0.2, -0.2, 0.4], [0.2, 0.2, 0.9])
        ray = t / np.linalg.norm(t)
        across = np.linalg.svd(ray[None])[2][1:]  # two unit vectors across the ray
        e = rng.normal(0.0, 0.03) * ray + across.T @ rng.normal(0.0, 0.006, 2)
        angle = abs(rng.normal(0.0, 0.1))
        records.append({"obj_id": 2, "t_cam": t.tolist(), "err_t_cam": e.tolist(), "err_r_obj": [0.0, 0.0, angle]})
    records.append({"obj_id": 2, "t_cam": [0.0, 0.0, 0.5], "err_t_cam": None, "err_r_obj": None})  # a miss
    depth, lateral = ray_errors(records[:1] + [{"t_cam": [0.0, 0.0, 2.0], "err_t_cam": [0.001, 0.0, -0.01]}])
    assert depth[-1] == pytest.approx(-0.01) and lateral[-1] == pytest.approx(0.001)
    s = view_errors(records)  # obj_id 2 (the cracker box) has no symmetry: angles stay as they are
    assert s["depth"] == pytest.approx(0.03, rel=0.05) and s["lateral"] == pytest.approx(0.006, rel=0.05)
    assert s["rotation"] == pytest.approx(0.1 * 0.6745, rel=0.05)  # the median of |N(0, 0.1)|
    assert s["estimates"] == 4000 and s["missed"] == 1 and abs(s["depth_bias"]) < 0.002
    with pytest.raises(ValueError, match="none of the 1 annotated objects"):
        view_errors(records[-1:])


def test_calibrate_fusion_reads_yolopose_csvs_of_a_rendered_split(ycb_root, tmp_path, capsys):
    """A rendered split and a results CSV with a known error along each object's camera ray."""
    from yolopose.data.bop import BopDataset
    from yolopose.data.bop_results import PoseEstimate, write_bop_csv
    from ycb_grasp.cli import main

    data = tmp_path / "data"
    assert main(["render-dataset", "--out", str(data), "--images", "3", "--split", "val", "--seed", "4",
                 "--objects", "004_sugar_box", "025_mug", "--num-objects", "2", "2", "--camera-size", "160", "120",
                 "--no-progress"]) == 0
    rows = []
    for sample in BopDataset(data, "val"):
        for obj in sample.objects:
            ray = obj.t / np.linalg.norm(obj.t)
            rows.append(PoseEstimate(sample.scene_id, sample.im_id, obj.obj_id, 0.9, obj.R, obj.t + 0.02 * ray, 0.1))
    csv = write_bop_csv(tmp_path / "val.csv", rows)
    out = tmp_path / "calibration.json"
    cameras = ["--camera", "scene", "val", str(csv), "--camera", "wrist", "val", str(csv)]
    assert main(["calibrate-fusion", "--data", str(data), *cameras, "--no-support-plane", "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    scene = result["uncertainty"]["scene"]
    assert scene["depth"] == pytest.approx(1.4826 * 0.02, rel=1e-3) and scene["lateral"] < 1e-5  # CSV: micrometres
    assert scene["rotation"] < 1e-4
    assert result["cameras"]["scene"]["depth_bias"] == pytest.approx(0.02, rel=1e-3)
    assert result["cameras"]["scene"]["plane_gap"] is None
    assert out.with_suffix(".md").is_file() and "| scene | val | off |" in capsys.readouterr().out
    # by default the estimates are first put back onto the table, as the loop's estimator does: the
    # resting objects' 2 cm depth error goes (within the renders' contact penetration)
    assert main(["calibrate-fusion", "--data", str(data), *cameras, "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["cameras"]["scene"]["plane_gap"] == 0.04 and result["cameras"]["wrist"]["plane_gap"] == 0.1
    assert abs(result["cameras"]["scene"]["depth_bias"]) < 0.002 and result["uncertainty"]["scene"]["depth"] < 0.003
    assert "| scene | val | 0.04 |" in capsys.readouterr().out
    assert main(["calibrate-fusion", "--data", str(data), "--camera", "hand", "val", str(csv), "--out", str(out)]) == 2
    assert "--camera names each of ['scene', 'wrist'] at most once" in capsys.readouterr().err


def test_a_second_look_episode_fuses_by_covariance(ycb_root, tmp_path):
    from ycb_grasp.tools.episodes import EpisodeConfig, EpisodeRunner, EstimatorSpec, PolicySpec

    path = tmp_path / "yolopose_val.json"
    path.write_text(json.dumps({"uncertainty": CALIBRATION}))
    config = EpisodeConfig(objects=("004_sugar_box", "005_tomato_soup_can", "061_foam_brick"), num_objects=(3, 3),
                           seed=10000, camera_size=(160, 120))
    policy = PolicySpec("scripted", {"second_look": True, "fusion": "covariance", "fusion_calibration": str(path)})
    assert policy.label == "second_look-covariance-calibration-yolopose_val"
    runner = EpisodeRunner(config, EstimatorSpec("noisy", {"sigma_t": 0.02}), policy)
    try:
        rec = runner.run(config.episode(0))
        fused = runner.policy.look_report["fused"]
    finally:
        runner.close()
    assert rec["second_look"] and rec["looks"][0]["fused"] and rec["fused_add"] != rec["add"]
    assert fused.cov.shape == (3, 3) and np.linalg.eigvalsh(fused.cov).max() < 0.02 ** 2  # both views' information
