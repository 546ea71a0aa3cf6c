"""The second look's covariance fusion: ray covariances, the fused position, and the sigmas' calibration."""

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ycb_grasp.estimators import Estimate
from ycb_grasp.policies.fusion import fuse, load_sigmas, ray_covariance, to_world
from ycb_grasp.policies.second_look import SecondLookConfig
from ycb_grasp.tools.fusion_calibration import ray_errors, translation_sigmas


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
    for eye, depth_error in (([0.6, 0.1, 0.05], 0.05), ([0.05, -0.5, 0.05], -0.04)):  # rays along -x and +y
        T_wc = _camera_looking_at(truth, np.array(eye, float))
        ray = (truth - T_wc[:3, 3]) / np.linalg.norm(truth - T_wc[:3, 3])
        t_world = truth + depth_error * ray + np.array([0.0, 0.0, 0.002])  # mostly wrong in depth
        t_cam = T_wc[:3, :3].T @ (t_world - T_wc[:3, 3])
        views.append(to_world(Estimate(3, 0.9, np.eye(3), t_cam), T_wc, sigma))
    fused = fuse(views, "covariance")
    assert np.linalg.norm(fused.T_world_obj[:3, 3] - truth) < 0.004  # each view is >= 4 cm off
    mean = fuse(views, "weighted").T_world_obj[:3, 3]
    assert np.linalg.norm(mean - truth) > 0.03  # the plain mean keeps half of each depth error
    assert np.linalg.eigvalsh(fused.cov).max() < sigma[0] ** 2 * 1.01  # no direction is left unsure
    np.testing.assert_array_equal(fused.T_world_obj[:3, :3], views[1].T_world_obj[:3, :3])  # ties: the later view


def test_the_covariance_rule_needs_sigmas_everywhere():
    T_wc = np.eye(4)
    bare = to_world(Estimate(3, 0.9, np.eye(3), [0.0, 0.0, 0.5]), T_wc)
    sure = to_world(Estimate(3, 0.9, np.eye(3), [0.0, 0.01, 0.5]), T_wc, (0.01, 0.02))
    assert bare.cov is None and sure.cov.shape == (3, 3)
    with pytest.raises(ValueError, match="needs every view's translation covariance"):
        fuse([bare, sure], "covariance")
    assert fuse([sure], "covariance") is sure
    with pytest.raises(ValueError, match="fusion_sigmas=FILE.json"):
        SecondLookConfig(fusion="covariance")
    with pytest.raises(ValueError, match="missing \\['wrist'\\]"):
        SecondLookConfig(fusion="covariance", sigmas={"scene": (0.01, 0.03)})
    cfg = SecondLookConfig(fusion="covariance", sigmas={"scene": (0.01, 0.03), "wrist": [0.005, 0.02]})
    assert cfg.sigma("wrist") == (0.005, 0.02) and SecondLookConfig().sigma("wrist") is None
    with pytest.raises(ValueError, match="no translation sigmas for camera 'hand'"):
        cfg.sigma("hand")


def test_sigmas_load_from_the_calibration_file_and_bad_ones_are_refused(tmp_path):
    path = tmp_path / "sigmas.json"
    path.write_text(json.dumps({"sigmas": {"scene": [0.007, 0.032], "wrist": [0.005, 0.02]}, "cameras": {}}))
    assert load_sigmas(path) == {"scene": (0.007, 0.032), "wrist": (0.005, 0.02)}
    assert SecondLookConfig(fusion="covariance", sigmas=str(path)).sigmas == load_sigmas(path)
    with pytest.raises(FileNotFoundError, match="calibrate-fusion"):
        load_sigmas(tmp_path / "none.json")
    (tmp_path / "other.json").write_text("{}")
    with pytest.raises(ValueError, match="no 'sigmas' entry"):
        load_sigmas(tmp_path / "other.json")
    with pytest.raises(ValueError, match="'wrist' has \\[0.005\\]"):
        load_sigmas({"scene": [0.007, 0.032], "wrist": [0.005]})


def test_calibrated_sigmas_recover_known_error_spreads():
    rng = np.random.default_rng(0)
    records = []
    for _ in range(4000):
        t = rng.uniform([-0.2, -0.2, 0.4], [0.2, 0.2, 0.9])
        ray = t / np.linalg.norm(t)
        across = np.linalg.svd(ray[None])[2][1:]  # two unit vectors across the ray
        e = rng.normal(0.0, 0.03) * ray + across.T @ rng.normal(0.0, 0.006, 2)
        records.append({"t_cam": t.tolist(), "err_t_cam": e.tolist()})
    records.append({"t_cam": [0.0, 0.0, 0.5], "err_t_cam": None})  # a miss
    depth, lateral = ray_errors(records[:1] + [{"t_cam": [0.0, 0.0, 2.0], "err_t_cam": [0.001, 0.0, -0.01]}])
    assert depth[-1] == pytest.approx(-0.01) and lateral[-1] == pytest.approx(0.001)
    s = translation_sigmas(records)
    assert s["depth"] == pytest.approx(0.03, rel=0.05) and s["lateral"] == pytest.approx(0.006, rel=0.05)
    assert s["estimates"] == 4000 and s["missed"] == 1 and abs(s["depth_bias"]) < 0.002
    with pytest.raises(ValueError, match="none of the 1 annotated objects"):
        translation_sigmas(records[-1:])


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
    out = tmp_path / "sigmas.json"
    assert main(["calibrate-fusion", "--data", str(data), "--camera", "scene", "val", str(csv), "--camera", "wrist",
                 "val", str(csv), "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    lateral, depth = result["sigmas"]["scene"]
    assert depth == pytest.approx(1.4826 * 0.02, rel=1e-3) and lateral < 1e-5  # the CSV keeps micrometres
    assert result["cameras"]["scene"]["depth_bias"] == pytest.approx(0.02, rel=1e-3)
    assert out.with_suffix(".md").is_file() and "| scene | val |" in capsys.readouterr().out
    assert main(["calibrate-fusion", "--data", str(data), "--camera", "hand", "val", str(csv), "--out", str(out)]) == 2
    assert "--camera names each of ['scene', 'wrist'] at most once" in capsys.readouterr().err


def test_a_second_look_episode_fuses_by_covariance(ycb_root, tmp_path):
    from ycb_grasp.tools.episodes import EpisodeConfig, EpisodeRunner, EstimatorSpec, PolicySpec

    path = tmp_path / "yolopose_val.json"
    path.write_text(json.dumps({"sigmas": {"scene": [0.007, 0.032], "wrist": [0.005, 0.02]}}))
    config = EpisodeConfig(objects=("004_sugar_box", "005_tomato_soup_can", "061_foam_brick"), num_objects=(3, 3),
                           seed=10000, camera_size=(160, 120))
    policy = PolicySpec("scripted", {"second_look": True, "fusion": "covariance", "fusion_sigmas": str(path)})
    assert policy.label == "second_look-covariance-sigmas-yolopose_val"
    runner = EpisodeRunner(config, EstimatorSpec("noisy", {"sigma_t": 0.02}), policy)
    try:
        rec = runner.run(config.episode(0))
        fused = runner.policy.look_report["fused"]
    finally:
        runner.close()
    assert rec["second_look"] and rec["looks"][0]["fused"] and rec["fused_add"] != rec["add"]
    assert fused.cov.shape == (3, 3) and np.linalg.eigvalsh(fused.cov).max() < 0.02 ** 2  # both views' information
