"""Pose estimators (oracle, noisy, yolopose, yolopose-epnp) and the env's obs_mode="pose"."""

import math
import os
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils import seeding
from gymnasium.utils.env_checker import check_env as gym_check_env
from scipy.spatial.transform import Rotation

import ycb_grasp
from ycb_grasp.estimators import (ESTIMATORS, Estimate, NoisyEstimator, OracleEstimator, PoseEstimator,
                                  check_inputs, make_estimator)
from ycb_grasp.observations import DEFAULT_SLOTS, select_slots

OBJECTS = ["004_sugar_box", "005_tomato_soup_can", "061_foam_brick"]
SMALL = (160, 120)


def make_env(**kwargs):
    kwargs = {"objects": OBJECTS, "num_objects": 3, "camera_size": SMALL, "obs_mode": "pose", **kwargs}
    return gym.make(ycb_grasp.ENV_ID, **kwargs)


def rotation_angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    return float(np.rad2deg(Rotation.from_matrix(R_a @ R_b.T).magnitude()))


# ---------------------------------------------------------------------- registry and interface
def test_registry_builds_each_ground_truth_estimator_and_rejects_bad_names_and_arguments():
    assert isinstance(make_estimator("oracle"), OracleEstimator)
    noisy = make_estimator("noisy", sigma_t=0.02, sigma_r=3.0, miss_rate=0.1, seed=4)
    assert (noisy.sigma_t, noisy.sigma_r, noisy.miss_rate, noisy.seed) == (0.02, 3.0, 0.1, 4)
    assert set(ESTIMATORS) == {"oracle", "noisy", "offset", "yolopose", "yolopose-epnp"}
    with pytest.raises(ValueError, match="unknown estimator 'posecnn'.*oracle"):
        make_estimator("posecnn")
    with pytest.raises(ValueError, match="bad arguments for estimator 'noisy'.*sigma_t"):
        make_estimator("noisy", sigma=0.01)
    with pytest.raises(ValueError, match="bad arguments for estimator 'oracle'"):
        make_estimator("oracle", seed=1)
    with pytest.raises(ValueError, match="bad arguments for estimator 'yolopose-epnp'"):
        make_estimator("yolopose-epnp", pose="rotest")  # the pose source is the estimator's name
    for bad, match in [({"sigma_t": -0.01}, "sigma_t"), ({"sigma_r": 90.0}, "sigma_r"), ({"miss_rate": 1.5}, "miss_rate")]:
        with pytest.raises(ValueError, match=match):
            NoisyEstimator(**bad)


def test_inputs_are_validated_and_ground_truth_needs_a_bound_env():
    K = np.array([[500.0, 0, 80], [0, 500.0, 60], [0, 0, 1]])
    rgb = np.zeros((120, 160, 3), np.uint8)
    check_inputs(rgb, K)
    with pytest.raises(ValueError, match="uint8"):
        check_inputs(rgb.astype(np.float32), K)
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        check_inputs(rgb[..., 0], K)
    with pytest.raises(ValueError, match="pinhole"):
        check_inputs(rgb, np.eye(4))
    with pytest.raises(RuntimeError, match="call bind"):
        OracleEstimator().estimate(rgb, K)
    with pytest.raises(ValueError, match="NaN"):
        Estimate(1, 0.5, np.full((3, 3), np.nan), np.zeros(3))
    with pytest.raises(ValueError, match="obj_id"):
        Estimate(22, 0.5, np.eye(3), np.zeros(3))


def test_env_rejects_estimator_arguments_outside_pose_mode(ycb_root):
    with pytest.raises(ValueError, match="need obs_mode='pose'"):
        make_env(obs_mode="state", estimator="oracle")
    with pytest.raises(ValueError, match="name or a PoseEstimator"):
        make_env(estimator=3)
    with pytest.raises(ValueError, match="only apply to an estimator given by name"):
        make_env(estimator=OracleEstimator(), estimator_kwargs={"seed": 1})


def test_oracle_returns_the_ground_truth_exactly(ycb_root):
    env = make_env(estimator="oracle")
    try:
        obs, info = env.reset(seed=3)
        u = env.unwrapped
        assert len(u.pose_estimates) == len(u.active) == 3
        for slot, (e, i) in enumerate(zip(u.pose_estimates, u.active)):
            T = u.object_pose_cam(int(i))
            assert e.obj_id == u.object_models[int(i)].obj_id and e.score == 1.0
            assert np.array_equal(e.R, T[:3, :3]) and np.array_equal(e.t, T[:3, 3])
            assert np.array_equal(obs["obj_rot"][slot], T[:3, :3].reshape(9).astype(np.float32))
            assert np.array_equal(obs["obj_pos"][slot], T[:3, 3].astype(np.float32))
        assert info["target_detected"] and info["target_add"] == 0.0 and info["target_add_s"] == 0.0
        assert info["estimator_latency"] > 0.0
        assert obs["obj_ids"][obs["target_slot"]] == obs["target_obj_id"] == info["target_obj_id"]
    finally:
        env.close()


# ---------------------------------------------------------------------- noisy statistics
def test_noisy_estimator_matches_its_configured_noise_statistics():
    sigma_t, sigma_r, miss = 0.02, 8.0, 0.25
    est = NoisyEstimator(sigma_t=sigma_t, sigma_r=sigma_r, miss_rate=miss, seed=7)
    truth = Estimate(5, 1.0, Rotation.from_euler("xyz", [0.3, -1.0, 2.0]).as_matrix(), np.array([0.05, -0.02, 0.9]))
    n = 20000
    out = [est.corrupt(truth) for _ in range(n)]
    kept = [e for e in out if e is not None]
    # misses: binomial, 5 standard deviations
    assert abs((n - len(kept)) / n - miss) < 5 * math.sqrt(miss * (1 - miss) / n)
    dt = np.array([e.t - truth.t for e in kept])  # (m, 3) metres
    m = len(dt)
    assert np.all(np.abs(dt.mean(0)) < 5 * sigma_t / math.sqrt(m))
    assert np.allclose(dt.std(0), sigma_t, rtol=0.03)
    norm = np.linalg.norm(dt, axis=1)  # Maxwell: mean 2 sqrt(2/pi) sigma, std sqrt(3 - 8/pi) sigma
    assert norm.mean() == pytest.approx(2 * math.sqrt(2 / math.pi) * sigma_t, rel=0.02)
    assert norm.std() == pytest.approx(math.sqrt(3 - 8 / math.pi) * sigma_t, rel=0.03)
    angles = np.array([rotation_angle_deg(e.R, truth.R) for e in kept])  # |N(0, sigma_r)|
    assert angles.mean() == pytest.approx(math.sqrt(2 / math.pi) * sigma_r, rel=0.02)
    assert angles.std() == pytest.approx(math.sqrt(1 - 2 / math.pi) * sigma_r, rel=0.03)
    assert math.sqrt(np.mean(angles ** 2)) == pytest.approx(sigma_r, rel=0.02)
    axes = np.array([Rotation.from_matrix(e.R @ truth.R.T).as_rotvec() for e in kept])
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    assert np.all(np.abs(axes.mean(0)) < 0.03)  # uniform on the sphere: each component has mean 0, std 1/sqrt(3)
    for e in kept[:50]:
        assert np.allclose(e.R @ e.R.T, np.eye(3), atol=1e-12) and np.linalg.det(e.R) > 0


def test_noisy_estimator_is_reseeded_per_episode_and_scales_the_same_draws():
    truth = Estimate(3, 1.0, np.eye(3), np.array([0.0, 0.0, 1.0]))
    a = NoisyEstimator(sigma_t=0.01, sigma_r=2.0, seed=1)
    b = NoisyEstimator(sigma_t=0.03, sigma_r=6.0, seed=1)
    a.reset(seed=11)
    b.reset(seed=11)
    ea, eb = a.corrupt(truth), b.corrupt(truth)
    assert np.allclose((eb.t - truth.t), 3 * (ea.t - truth.t))
    assert rotation_angle_deg(eb.R, truth.R) == pytest.approx(3 * rotation_angle_deg(ea.R, truth.R))
    a.reset(seed=11)
    assert np.array_equal(a.corrupt(truth).t, ea.t)
    a.reset(seed=12)
    assert not np.array_equal(a.corrupt(truth).t, ea.t)


def test_noise_draws_are_not_the_scene_draws_of_any_episode_seed():
    # the env draws its scene from gymnasium's np_random(seed); the noise stream of (noise seed, episode
    # seed) must be another one, also for episode seed 0 (numpy seeds [s, 0] and s the same way)
    streams = {}
    for noise_seed in (0, 3):
        for episode_seed in (0, 3, 4):
            est = NoisyEstimator(seed=noise_seed)
            est.reset(seed=episode_seed)
            streams[noise_seed, episode_seed] = tuple(est.rng.random(4))
    scenes = {tuple(seeding.np_random(s)[0].random(4)) for s in (0, 3, 4)}
    assert len(set(streams.values())) == len(streams)
    assert not scenes & set(streams.values())
    with pytest.raises(ValueError, match="seed must be an integer >= 0"):
        NoisyEstimator(seed=-1)


def test_noisy_estimates_in_the_env_are_seeded_by_the_episode(ycb_root):
    env = make_env(estimator="noisy", estimator_kwargs={"sigma_t": 0.01, "sigma_r": 5.0})
    try:
        first, info = env.reset(seed=5)
        assert 0 < info["target_add"] < 0.2 and info["target_add_s"] <= info["target_add"]
        env.reset(seed=6)
        again, _ = env.reset(seed=5)
        for key in first:
            assert np.array_equal(first[key], again[key]), key
    finally:
        env.close()


# ---------------------------------------------------------------------- padded observation
class ListEstimator(PoseEstimator):
    """A user-defined estimator returning a fixed list (duplicates and false positives included)."""

    name = "fixed"

    def __init__(self, items):
        self.items = items

    def estimate(self, rgb, K):
        check_inputs(rgb, K)
        return list(self.items)


def _est(obj_id, score, z=1.0):
    return Estimate(obj_id, score, Rotation.from_euler("z", obj_id).as_matrix(), np.array([0.01 * obj_id, 0.0, z]))


def test_select_slots_keeps_the_best_per_object_then_the_top_five_sorted_by_obj_id():
    items = [_est(9, 0.6), _est(9, 0.9), _est(2, 0.3), _est(17, 0.8), _est(1, 0.1), _est(12, 0.7), _est(20, 0.5),
             _est(5, 0.2)]
    slots = select_slots(items, DEFAULT_SLOTS)
    assert [e.obj_id for e in slots] == [2, 9, 12, 17, 20]
    assert [e.score for e in slots] == [0.3, 0.9, 0.7, 0.8, 0.5]
    with pytest.raises(TypeError, match="obj_id, score, R"):
        select_slots([object()], DEFAULT_SLOTS)


def test_pose_observation_is_padded_masked_and_points_at_the_target(ycb_root):
    # scene objects: sugar box (3), tomato soup can (4), foam brick (21); target = foam brick
    far = Estimate(21, 0.4, np.eye(3), np.array([0.0, 0.0, 7.5]))  # beyond the space: clipped in obs, not in info
    env = make_env(estimator=ListEstimator([_est(4, 0.9), far, _est(4, 0.2), _est(13, 0.6)]), target="061_foam_brick")
    try:
        obs, info = env.reset(seed=0)
        space = env.observation_space
        assert space.contains(obs)
        assert obs["obj_ids"].shape == (DEFAULT_SLOTS,) and obs["obj_rot"].shape == (DEFAULT_SLOTS, 9)
        assert obs["obj_pos"].shape == (DEFAULT_SLOTS, 3) and obs["obj_score"].shape == (DEFAULT_SLOTS,)
        assert obs["obj_ids"].tolist() == [4, 13, 21, 0, 0] and obs["obj_mask"].tolist() == [1, 1, 1, 0, 0]
        assert np.allclose(obs["obj_score"], [0.9, 0.6, 0.4, 0, 0])
        for key in ("obj_rot", "obj_pos", "obj_score"):
            assert not obs[key][3:].any(), key
        assert obs["target_obj_id"] == 21 and obs["target_slot"] == 2
        assert obs["obj_pos"][2].tolist() == [0.0, 0.0, 3.0]
        T = env.unwrapped.target_pose_cam()
        assert info["target_detected"] and info["target_add"] > 6.0  # the unclipped 7.5 m estimate
        assert info["target_add"] == pytest.approx(np.linalg.norm(T[:3, 3] - far.t), abs=0.1)
        assert info["estimator_latency"] > 0.0
    finally:
        env.close()


def test_a_missed_target_gets_the_empty_slot_and_infinite_error(ycb_root):
    env = make_env(estimator="noisy", estimator_kwargs={"miss_rate": 1.0})
    try:
        obs, info = env.reset(seed=2)
        assert env.observation_space.contains(obs)
        assert not obs["obj_mask"].any() and not obs["obj_ids"].any() and not obs["obj_rot"].any()
        assert obs["target_slot"] == DEFAULT_SLOTS
        assert not info["target_detected"] and math.isinf(info["target_add"]) and math.isinf(info["target_add_s"])
        assert env.unwrapped.target_estimate is None
    finally:
        env.close()


@pytest.mark.parametrize("control_mode", ["grasp", "ee_delta"])
def test_pose_mode_passes_the_gymnasium_and_sb3_checkers(ycb_root, control_mode):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = make_env(num_objects=(1, 2), control_mode=control_mode, estimator="noisy",
                   estimator_kwargs={"miss_rate": 0.3}, estimate_every_step=False)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", category=UserWarning)
            gym_check_env(env.unwrapped)
            warnings.filterwarnings("ignore", message=".*unconventional shape.*")
            sb3_check_env(env.unwrapped, warn=True)
    finally:
        env.close()


def test_estimate_every_step_reruns_the_estimator_after_each_step(ycb_root):
    env = make_env(estimator="noisy", estimator_kwargs={"sigma_t": 0.01}, estimate_every_step=True)
    try:
        obs0, info0 = env.reset(seed=1)
        obs1, _, _, _, info1 = env.step(np.zeros(5, np.float32))
        assert "estimator_latency" in info1
        assert not np.array_equal(obs0["obj_pos"], obs1["obj_pos"])  # fresh noise draws on the new image
    finally:
        env.close()
    env = make_env(estimator="noisy", estimator_kwargs={"sigma_t": 0.01})
    try:
        obs0, info0 = env.reset(seed=1)
        obs1, _, _, _, info1 = env.step(np.zeros(5, np.float32))
        assert "estimator_latency" not in info1 and info1["target_add"] == info0["target_add"]
        assert np.array_equal(obs0["obj_pos"], obs1["obj_pos"])
    finally:
        env.close()


# ---------------------------------------------------------------------- yolopose estimators (untrained network)
@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    """A randomly initialised small network at 72x96 input, saved as a checkpoint (plumbing, not accuracy)."""
    from yolopose import YOLOPose, get_config, save_checkpoint
    from ycbv import CLASS_NAMES as YCBV_CLASS_NAMES

    config = get_config("small")
    config.image_size = (72, 96)
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("ckpt") / "untrained"
    save_checkpoint(path, YOLOPose(config, YCBV_CLASS_NAMES), config, YCBV_CLASS_NAMES, "untrained-test")
    return path


def test_yolopose_needs_an_existing_checkpoint_and_says_how_to_get_one(tmp_path):
    with pytest.raises(FileNotFoundError, match="no YOLOPose checkpoint at .*missing.*yolopose train --out RUN.*shipped yolopose_cpu.safetensors"):
        make_estimator("yolopose", checkpoint=tmp_path / "missing")


@pytest.mark.parametrize("name", ["yolopose", "yolopose-epnp"])
def test_yolopose_estimators_return_rotations_and_metric_translations(ycb_root, tiny_checkpoint, name):
    est = make_estimator(name, checkpoint=tiny_checkpoint, score_threshold=0.0, support_plane=False)
    assert est.name == name
    rgb = np.random.default_rng(0).integers(0, 256, (120, 160, 3), dtype=np.uint8)
    K = np.array([[266.0, 0, 78], [0, 266.0, 60], [0, 0, 1]])
    out = est.estimate(rgb, K)
    assert len(out) <= 10 and (len(out) == 10 if name == "yolopose" else True)
    assert [e.score for e in out] == sorted((e.score for e in out), reverse=True)
    for e in out:
        assert isinstance(e, Estimate) and 1 <= e.obj_id <= 21 and 0 < e.score <= 1
        assert np.allclose(e.R @ e.R.T, np.eye(3), atol=1e-5) and np.linalg.det(e.R) > 0


def test_a_batch_estimate_equals_the_one_by_one_estimates(ycb_root, tiny_checkpoint):
    """One network call for three images of two sizes, each under its own view's support plane.
    (RotEst poses: EPnP on an untrained network's keypoints turns float rounding into other poses.)"""
    est = make_estimator("yolopose", checkpoint=tiny_checkpoint, score_threshold=0.0, runtime="torch", precision="fp32")
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 256, shape, dtype=np.uint8) for shape in ((120, 160, 3), (120, 160, 3), (96, 128, 3))]
    Ks = [np.array([[266.0, 0, 78], [0, 266.0, 60], [0, 0, 1]])] * 2 + [np.array([[200.0, 0, 64], [0, 200.0, 48], [0, 0, 1]])]
    fixed = np.eye(4)
    fixed[:3, :3] = [[1, 0, 0], [0, -1, 0], [0, 0, -1]]  # looking straight down from 1 m
    fixed[2, 3] = 1.0
    other = fixed.copy()
    other[2, 3] = 0.8
    est.set_support_plane(fixed, 0.0)
    views = [None, other, None]
    batch = est.estimate_batch(images, Ks, views)
    single = [est.estimate(images[0], Ks[0])]
    with est.view(other):
        single.append(est.estimate(images[1], Ks[1]))
    single.append(est.estimate(images[2], Ks[2]))
    assert [len(b) for b in batch] == [len(s) for s in single] and sum(map(len, batch)) > 0
    for got, want in zip(batch, single):
        for a, b in zip(got, want):
            assert a.obj_id == b.obj_id and a.score == pytest.approx(b.score, abs=1e-5)
            np.testing.assert_allclose(a.R, b.R, atol=1e-4)
            np.testing.assert_allclose(a.t, b.t, atol=1e-4)
    with pytest.raises(ValueError, match="3 images and 2 camera matrices"):
        est.estimate_batch(images, Ks[:2])
    with pytest.raises(ValueError, match="image 2 of the batch: rgb must be"):
        est.estimate_batch(images[:2] + [images[2].astype(np.float32)], Ks)


def test_the_default_batch_estimate_runs_each_image_under_its_view(ycb_root):
    env = make_env(estimator="oracle")
    try:
        env.reset(seed=3)
        u = env.unwrapped
        est, rgb = u.perception.estimator, u.render_camera()
        wrist = u.T_world_cam.copy()
        wrist[:3, 3] += [0.05, 0.0, -0.2]
        batch = est.estimate_batch([rgb, rgb], u.K, views=[None, wrist])
        with est.view(wrist):
            expected = est.estimate(rgb, u.K)
        assert [e.obj_id for e in batch[0]] == [e.obj_id for e in est.estimate(rgb, u.K)]
        for a, b in zip(batch[1], expected):
            assert np.array_equal(a.R, b.R) and np.array_equal(a.t, b.t)
        assert not np.allclose(batch[0][0].t, batch[1][0].t)  # the second image's poses are in the wrist camera's frame
        with pytest.raises(ValueError, match="2 images and 1 views"):
            est.estimate_batch([rgb, rgb], u.K, views=[None])
    finally:
        env.close()


def test_yolopose_in_the_env_handles_a_miss_and_records_latency(ycb_root, tiny_checkpoint):
    env = make_env(estimator="yolopose-epnp", estimator_kwargs={"checkpoint": str(tiny_checkpoint)})
    try:
        obs, info = env.reset(seed=0)
        assert env.observation_space.contains(obs)
        # an untrained network spreads its class probability (~1/22 each): nothing passes the 0.5 threshold
        assert not obs["obj_mask"].any() and obs["target_slot"] == DEFAULT_SLOTS
        assert not info["target_detected"] and math.isinf(info["target_add"])
        assert 0 < info["estimator_latency"] < 30
    finally:
        env.close()


def test_a_lower_bar_for_the_target_keeps_its_best_detection_only(ycb_root, tiny_checkpoint, monkeypatch):
    """Detections of known scores (the network's output replaced): the target's best one above the lower bar is kept
    when none passes the threshold (0.5 for this checkpoint); the other objects still need the threshold."""
    import yolopose.models.inference as inference
    from yolopose.models.inference import Detection
    from ycb_grasp.estimators.learned import YOLOPoseEstimator
    from ycb_grasp.vector import batchable

    asked = []  # the score thresholds the network was run with

    def fake_predict(model, images, Ks, score_threshold, precision, classes):
        asked.append((score_threshold, classes))
        target, other = env.unwrapped.target_obj_id, next(m.obj_id for m in env.unwrapped.object_models
                                                          if m.obj_id != env.unwrapped.target_obj_id)
        det = [(other, 0.9, 0), (other + 1, 0.25, 1), (target, 0.2, 2), (target, 0.16, 3), (target, 0.1, 4)]
        return [[Detection(i, None, p, np.zeros(4), np.eye(3), np.array([0.0, 0.0, 0.8]), np.zeros((32, 2)), q)
                 for i, p, q in det if p > score_threshold] for _ in images]

    kwargs = {"checkpoint": str(tiny_checkpoint), "target_score_threshold": 0.15, "support_plane": False}
    env = make_env(estimator="yolopose", estimator_kwargs=kwargs)
    try:
        monkeypatch.setattr(inference, "predict", fake_predict)
        obs, info = env.reset(seed=0)
        u = env.unwrapped
        assert asked[0] == (0.15, [u.target_obj_id]) and info["target_detected"] and u.target_estimate.score == 0.2
        assert sorted((e.obj_id, e.score) for e in u.pose_estimates) == sorted(
            [(u.target_obj_id, 0.2), (next(e.obj_id for e in u.pose_estimates if e.score == 0.9), 0.9)])
        assert batchable(u.estimator) and u.estimator.reads_target
        # a batch takes each image's own target: the second image's task looks for the object of score 0.9
        rgb, other = u.render_camera(), next(e.obj_id for e in u.pose_estimates if e.score == 0.9)
        first, second = u.estimator.estimate_batch([rgb, rgb], u.K, targets=[None, other])
        assert {e.obj_id for e in first} == {u.target_obj_id, other} and [e.obj_id for e in second] == [other]
        with u.estimator.target(other):
            assert [e.obj_id for e in u.estimator.estimate(rgb, u.K)] == [other]
        with pytest.raises(ValueError, match="one obj_id .* per image; got 1 for 2"):
            u.estimator.estimate_batch([rgb, rgb], u.K, targets=[other])
    finally:
        env.close()
    assert YOLOPoseEstimator.run_label({"target_score_threshold": 0.15}) == "yolopose-tthr0.15"
    with pytest.raises(ValueError, match="target_score_threshold must be in"):
        make_estimator("yolopose", checkpoint=str(tiny_checkpoint), target_score_threshold=0.6)
    unbound = make_estimator("yolopose", checkpoint=str(tiny_checkpoint), target_score_threshold=0.1, support_plane=False)
    with pytest.raises(ValueError, match="need the episode's target"):
        unbound.estimate(np.zeros((48, 64, 3), np.uint8), np.array([[50.0, 0, 32], [0, 50, 24], [0, 0, 1]]))


def test_a_query_taken_as_the_target_gives_no_other_detection(ycb_root, tiny_checkpoint, monkeypatch):
    """The target's best query (by its probability of the target's class) may be another class's detection
    above the threshold: under the lower bar it becomes the target, and that other detection goes."""
    import yolopose.models.inference as inference
    from yolopose.models.inference import Detection

    def fake_predict(model, images, Ks, score_threshold, precision, classes):
        target = classes[0]
        others = [m.obj_id for m in env.unwrapped.object_models if m.obj_id != target][:2]
        det = [(others[0], 0.9, 0), (others[1], 0.6, 1), (target, 0.3, 1)]  # query 1: others[1] first, target second
        return [[Detection(i, None, p, np.zeros(4), np.eye(3), np.array([0.0, 0.0, 0.8]), np.zeros((32, 2)), q)
                 for i, p, q in det] for _ in images]

    kwargs = {"checkpoint": str(tiny_checkpoint), "target_score_threshold": 0.15, "support_plane": False}
    env = make_env(estimator="yolopose", estimator_kwargs=kwargs)
    try:
        monkeypatch.setattr(inference, "predict", fake_predict)
        env.reset(seed=0)
        u = env.unwrapped
        assert sorted(e.score for e in u.pose_estimates) == [0.3, 0.9] and u.target_estimate.score == 0.3
    finally:
        env.close()


def test_yolopose_uses_the_checkpoints_calibrated_threshold(tiny_checkpoint, tmp_path):
    from yolopose.cli import main as yolopose_main

    calibrated = tmp_path / "calibrated"
    assert yolopose_main(["convert", "--checkpoint", str(tiny_checkpoint), "--out", str(calibrated),
                          "--score-threshold", "0.2"]) == 0
    assert make_estimator("yolopose", checkpoint=calibrated).score_threshold == 0.2
    assert make_estimator("yolopose", checkpoint=calibrated, score_threshold=0.7).score_threshold == 0.7
    assert make_estimator("yolopose", checkpoint=tiny_checkpoint).score_threshold == 0.5  # no calibration stored
    assert yolopose_main(["convert", "--checkpoint", str(tiny_checkpoint), "--out", str(calibrated),
                          "--score-threshold", "1.5"]) == 2


def test_yolopose_runtimes_agree_and_take_their_thread_count(tiny_checkpoint):
    """``runtime`` auto = OpenVINO on the CPU with the given threads; in fp32 it equals torch's estimates."""
    from yolopose.precision import cpu_has_bf16

    default = make_estimator("yolopose", checkpoint=tiny_checkpoint, num_threads=1, support_plane=False)
    assert default.runtime == "openvino" and default.model.num_threads == 1
    assert default.precision == ("bf16" if cpu_has_bf16() else "fp32")
    rgb = np.random.default_rng(1).integers(0, 256, (120, 160, 3), dtype=np.uint8)
    K = np.array([[266.0, 0, 78], [0, 266.0, 60], [0, 0, 1]])
    kwargs = dict(checkpoint=tiny_checkpoint, score_threshold=0.0, support_plane=False, precision="fp32")
    ov_out = make_estimator("yolopose", runtime="openvino", **kwargs).estimate(rgb, K)
    torch_out = make_estimator("yolopose", runtime="torch", **kwargs).estimate(rgb, K)
    assert [e.obj_id for e in ov_out] == [e.obj_id for e in torch_out]
    for a, b in zip(ov_out, torch_out):
        assert a.score == pytest.approx(b.score, abs=1e-4)
        np.testing.assert_allclose(a.t, b.t, atol=1e-4)
    with pytest.raises(ValueError, match="runtime must be one of"):
        make_estimator("yolopose", checkpoint=tiny_checkpoint, runtime="onnx")


def test_evaluation_workers_fix_the_thread_count_before_the_estimator_is_built(monkeypatch):
    """A worker's share of the cores reaches torch (OMP_NUM_THREADS) before its estimator compiles."""
    from ycb_grasp.tools import episodes as episodes_tool

    seen = {}

    class Runner:
        def __init__(self, config, spec, policy, videos=0, run_dir=None):
            seen["threads"] = os.environ.get("OMP_NUM_THREADS")

    monkeypatch.setattr(episodes_tool, "EpisodeRunner", Runner)
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    threads = torch.get_num_threads()
    try:
        episodes_tool.worker_runner(None, None, None, threads=1)
        assert seen["threads"] == "1" and torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(threads)


def test_yolopose_takes_the_envs_object_models_at_bind(ycb_root, tiny_checkpoint, monkeypatch):
    """bind() reuses the env's meshes and computes the hulls then: no mesh is read on a frame."""
    from ycb_grasp.estimators import learned

    env = make_env(estimator="yolopose", estimator_kwargs={"checkpoint": str(tiny_checkpoint)})
    try:
        est = env.unwrapped.estimator
        ids = {m.obj_id for m in env.unwrapped.object_models}
        assert set(est._models) == ids and all("hull_vertices" in est._models[i].__dict__ for i in ids)  # computed
        monkeypatch.setattr(learned, "load_model", lambda *a, **k: pytest.fail("a mesh was read after bind"))
        for obj_id in ids:
            assert est.hull(obj_id).shape[1] == 3 and est.extents(obj_id).shape == (3,)
    finally:
        env.close()
