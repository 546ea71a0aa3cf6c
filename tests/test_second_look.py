"""The second look: estimator views, the fusion rules, the scripted policy's wrist look, and clear's deferral."""

import math
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import ycb_grasp
from ycb_grasp.estimators import Estimate, make_estimator
from ycb_grasp.estimators.base import check_view
from ycb_grasp.policies.api import ScriptedPolicy, make_policy
from ycb_grasp.policies.fusion import WorldEstimate, fuse, fuse_views, to_world
from ycb_grasp.policies.second_look import AttemptViews, SecondLookConfig
from ycb_grasp.sim import camera as cam
from ycb_grasp.tools.pose_errors import pose_errors

OBJECTS = ["004_sugar_box", "005_tomato_soup_can", "061_foam_brick"]
SMALL = (160, 120)


def pose_env(estimator, **kwargs):
    kwargs = {"objects": OBJECTS, "num_objects": 3, "camera_size": SMALL, "obs_mode": "pose", "wrist_camera": True,
              "estimator": estimator, **kwargs}
    return gym.make(ycb_grasp.ENV_ID, **kwargs)


def hand_over_target(env, height=0.3, steps=25):
    """Drive the open hand above the target (ee_delta) so that the wrist camera looks down at it."""
    u = env.unwrapped
    goal = u.object_pose_world(u.target_index)[:3, 3] + [0.02, -0.03, height]
    for _ in range(steps):
        env.step(u.action_towards(goal, 0.4, 0.18))


def world_pose(R, t):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


# ---------------------------------------------------------------------- views
def test_a_view_gives_the_ground_truth_estimators_exact_poses_in_that_camera(ycb_root):
    env = pose_env("oracle")
    try:
        env.reset(seed=3)
        hand_over_target(env)
        u, est = env.unwrapped, env.unwrapped.estimator
        rgb, K = u.render_wrist(), u.K_wrist
        T_cam_world = cam.invert(u.T_world_wrist)
        with est.view(u.T_world_wrist):
            wrist = est.estimate(rgb, K)
        assert est.view_T_world_cam is None  # the view ends with the block
        assert [e.obj_id for e in wrist] == [u.object_models[i].obj_id for i in u.active]
        for e, i in zip(wrist, u.active):
            T = T_cam_world @ u.object_pose_world(int(i))
            np.testing.assert_allclose(e.R, T[:3, :3], atol=1e-12)
            np.testing.assert_allclose(e.t, T[:3, 3], atol=1e-12)
        fixed = est.estimate(u.render_camera(), u.K)  # default: the fixed camera, exactly as before
        for e, i in zip(fixed, u.active):
            T = u.object_pose_cam(int(i))
            assert np.array_equal(e.R, T[:3, :3]) and np.array_equal(e.t, T[:3, 3])
        with pytest.raises(ValueError, match="rigid transform"):
            est.set_view(np.diag([1.0, 1.0, 2.0, 1.0]))
        with pytest.raises(ValueError, match=r"\(4, 4\)"):
            check_view(np.eye(3))
    finally:
        env.close()


def test_noisy_adds_the_same_draws_in_the_views_frame_and_offset_its_table_error(ycb_root):
    env = pose_env("oracle")
    try:
        env.reset(seed=5)
        hand_over_target(env)
        u = env.unwrapped
        rgb, T_w = u.render_wrist(), u.T_world_wrist
        truth_fixed = {e.obj_id: e for e in u.estimator.estimate(u.render_camera(), u.K)}
        with u.estimator.view(T_w):
            truth_wrist = {e.obj_id: e for e in u.estimator.estimate(rgb, u.K_wrist)}

        noisy = make_estimator("noisy", sigma_t=0.02, sigma_r=5.0)
        noisy.bind(env)
        noisy.reset(7)
        in_fixed = noisy.estimate(rgb, u.K)
        noisy.reset(7)
        with noisy.view(T_w):
            in_wrist = noisy.estimate(rgb, u.K_wrist)
        for a, b in zip(in_fixed, in_wrist):  # the same noise, in each camera's own frame
            np.testing.assert_allclose(a.t - truth_fixed[a.obj_id].t, b.t - truth_wrist[b.obj_id].t, atol=1e-12)
            np.testing.assert_allclose(a.R @ truth_fixed[a.obj_id].R.T, b.R @ truth_wrist[b.obj_id].R.T, atol=1e-12)
        with noisy.view(T_w):
            fresh = noisy.estimate(rgb, u.K_wrist)  # a second look draws fresh noise
        assert not np.allclose(fresh[0].t, in_wrist[0].t)

        offset = make_estimator("offset", axis="y", magnitude=0.01)
        offset.bind(env)
        with offset.view(T_w):
            moved = next(e for e in offset.estimate(rgb, u.K_wrist) if e.obj_id == u.target_obj_id)
        true = truth_wrist[u.target_obj_id]
        dt, dr = pose_errors(true.R, true.t, moved.R, moved.t, T_w[:3, :3])
        np.testing.assert_allclose(dt, [0.0, 0.01, 0.0], atol=1e-12)
        np.testing.assert_allclose(dr, 0.0, atol=1e-12)
    finally:
        env.close()


def test_the_learned_estimators_support_plane_follows_the_view():
    from ycb_grasp.estimators.learned import YOLOPoseEstimator

    fixed = world_pose(Rotation.from_euler("x", 150, degrees=True).as_matrix(), [0.0, -0.4, 0.6])
    wrist = world_pose(np.diag([1.0, -1.0, -1.0]), [0.05, 0.0, 0.4])
    est = YOLOPoseEstimator.__new__(YOLOPoseEstimator)  # the calibration needs no network
    est._env, est._plane, est.support_plane = None, None, True
    est.set_support_plane(fixed, 0.01)
    assert np.array_equal(est._calibration()[0], fixed)
    with est.view(wrist):
        T, h = est._calibration()
        assert np.array_equal(T, wrist) and h == 0.01
    est._env = SimpleNamespace(T_world_cam=fixed, table_height=0.0)
    assert np.array_equal(est._calibration()[0], fixed)
    with est.view(wrist):
        assert np.array_equal(est._calibration()[0], wrist)


# ---------------------------------------------------------------------- fusion
def _view(obj_id, score, t, yaw=0.0):
    return WorldEstimate(obj_id, score, world_pose(Rotation.from_euler("z", yaw).as_matrix(), t))


def test_fusion_rules():
    a, b = _view(3, 1.0, [0.0, 0.0, 0.1], 0.1), _view(3, 1.0, [0.02, -0.04, 0.1], 0.3)
    w = fuse([a, b], "weighted")
    np.testing.assert_allclose(w.T_world_obj[:3, 3], [0.01, -0.02, 0.1])  # equal scores: the mean
    np.testing.assert_array_equal(w.T_world_obj[:3, :3], b.T_world_obj[:3, :3])  # ties: the later rotation
    c = _view(3, 0.25, [0.04, 0.0, 0.1])
    np.testing.assert_allclose(fuse([a, c], "weighted").T_world_obj[:3, 3], [0.008, 0.0, 0.1])
    assert fuse([a, c], "best") is a and fuse([a, c], "last") is c and fuse([c, None], "last") is c
    assert fuse([None, None]) is None and fuse([None, a]) is a
    both = fuse_views([[a, _view(5, 0.9, [0.1, 0, 0])], [c]], "best")
    assert sorted(both) == [3, 5] and both[3] is a
    with pytest.raises(ValueError, match="fusion rule"):
        fuse([a], "mean")
    with pytest.raises(ValueError, match="one object"):
        fuse([a, _view(4, 1.0, [0, 0, 0])])
    e = Estimate(3, 0.5, np.eye(3), [0.1, 0.2, 0.3])
    T_wc = world_pose(Rotation.from_euler("xyz", [2.0, 0.1, -0.3]).as_matrix(), [0.1, -0.5, 0.7])
    back = to_world(e, T_wc).in_camera(T_wc)
    np.testing.assert_allclose(back.t, e.t, atol=1e-12) and np.testing.assert_allclose(back.R, e.R, atol=1e-12)


def test_the_views_of_an_attempt_ask_for_another_look_while_unsure():
    cfg = SecondLookConfig(min_score=0.5, max_looks=2)
    s = AttemptViews(cfg, 3, [_view(3, 0.9, [0.0, 0.0, 0.05])])
    assert not s.wants_another_look()  # no wrist look yet
    s.add(0, [])  # the wrist look missed the target
    assert s.wants_another_look() and s.confident() and s.target.score == 0.9
    box = SimpleNamespace(vertices=np.array([[0, 0, -0.05], [0, 0, 0.15]]))
    pos = s.relook_pose(lambda obj_id: box, 0.0, np.array([-0.3, -0.3, 0.02]), np.array([0.3, 0.36, 0.45]), 0.02)
    np.testing.assert_allclose(pos, [0.0, 0.0, 0.05 + 0.15 + 0.05 + 0.02])  # above the top of the object
    s.add(1, [_view(3, 0.2, [0.01, 0.0, 0.05])])
    assert not s.wants_another_look()  # the budget of two wrist looks is spent
    assert s.report("grasp")["looks"] == [0, 1]
    low = AttemptViews(cfg, 3, [_view(3, 0.3, [0.0, 0.0, 0.05])])
    assert not low.confident()
    far = AttemptViews(cfg, 3, [_view(3, 0.6, [0.0, 0.0, 0.05]), _view(5, 0.9, [0.1, 0.0, 0.05])])
    far.add(0, [_view(3, 0.95, [0.0, 0.0, 0.55]), _view(5, 0.9, [0.12, 0.0, 0.05])])  # the target 0.5 m off
    assert far.target_fused == [False] and far.wants_another_look()  # not fused, counts as unsure
    np.testing.assert_allclose(far.target.T_world_obj[:3, 3], [0.0, 0.0, 0.05])
    np.testing.assert_allclose(far.fused()[5].T_world_obj[:3, 3], [0.11, 0.0, 0.05])  # 2 cm apart: averaged
    trusting = AttemptViews(SecondLookConfig(max_disagreement=None), 3, [_view(3, 0.6, [0.0, 0.0, 0.05])])
    trusting.add(0, [_view(3, 0.6, [0.0, 0.0, 0.55])])
    np.testing.assert_allclose(trusting.target.T_world_obj[:3, 3], [0.0, 0.0, 0.3])
    with pytest.raises(ValueError, match="max_looks"):
        SecondLookConfig(max_looks=0)


def test_a_rescue_looks_over_the_target_else_over_its_neighbours_on_the_spawn_box_else_over_the_box():
    box = SimpleNamespace(vertices=np.array([[0, 0, -0.02], [0, 0, 0.02]]))
    args = (lambda obj_id: box, 0.0, np.array([-0.3, -0.3, 0.02]), np.array([0.3, 0.36, 0.45]), 0.02)
    area = ((-0.2, 0.1), (-0.2, 0.2))
    cfg = SecondLookConfig(rescue=True)
    seen = AttemptViews(cfg, 3, [_view(3, 0.9, [0.05, 0.05, 0.02]), _view(5, 0.9, [-0.1, 0.0, 0.02])])
    np.testing.assert_allclose(seen.search_pose(*args, area=area), seen.relook_pose(*args))
    np.testing.assert_allclose(seen.search_pose(*args, area=area)[:2], [0.05, 0.05])
    neighbours = [_view(5, 0.9, [-0.1, 0.0, 0.02]), _view(7, 0.8, [0.0, 0.1, 0.02]), _view(9, 0.7, [0.0, 0.3, 0.02])]
    hidden = AttemptViews(cfg, 3, neighbours)  # obj 9 rests outside the box (e.g. in clear's place zone): left out
    assert hidden.relook_pose(*args) is None
    np.testing.assert_allclose(hidden.search_pose(*args, area=area), [-0.05, 0.05, 0.22])
    alone = AttemptViews(cfg, 3, [_view(9, 0.7, [0.0, 0.3, 0.02])])
    np.testing.assert_allclose(alone.search_pose(*args, area=area), [-0.05, 0.0, 0.22])


def test_compare_takes_the_latest_wrist_looks_target_and_hands_the_fused_target_to_the_next_look():
    first = [_view(3, 0.9, [0.0, 0.0, 0.05]), _view(5, 0.8, [0.1, 0.0, 0.05])]
    weighted = AttemptViews(SecondLookConfig(), 3, first)
    assert weighted.hypotheses() is None  # only compare hands hypotheses to the estimator
    s = AttemptViews(SecondLookConfig(fusion="compare"), 3, first)
    np.testing.assert_array_equal(s.hypotheses()[3], first[0].T_world_obj)  # before a look: the fixed camera's
    s.add(0, [_view(3, 0.3, [0.02, 0.0, 0.05]), _view(5, 0.8, [0.12, 0.0, 0.05])])
    fused = s.fused()
    np.testing.assert_allclose(fused[3].T_world_obj[:3, 3], [0.02, 0.0, 0.05])  # the look's target, whatever its score
    np.testing.assert_allclose(fused[5].T_world_obj[:3, 3], [0.11, 0.0, 0.05])  # the others: weighted
    np.testing.assert_allclose(s.hypotheses()[3][:3, 3], [0.02, 0.0, 0.05])
    s.add(1, [])  # a look that missed the target keeps the latest one that saw it
    np.testing.assert_allclose(s.target.T_world_obj[:3, 3], [0.02, 0.0, 0.05])


# ---------------------------------------------------------------------- the policy in the envs
def test_the_fused_estimate_with_the_oracle_is_the_truth_and_the_look_is_scored(ycb_root):
    env = pose_env("oracle", control_mode="grasp")
    try:
        obs, _ = env.reset(seed=1)
        u = env.unwrapped
        policy = make_policy("scripted", second_look=True)
        policy.reset(env, obs)
        report = policy.look_report
        assert report["decision"] == "grasp" and report["looks"] == [0]
        truth = u.object_pose_world(u.target_index)
        # the mean of the truth at reset and at the look: the resting objects creep ~1 um in between
        np.testing.assert_allclose(report["fused"].T_world_obj, truth, atol=1e-5)
        score = u.perception.looks[0]
        assert score.camera == "wrist" and score.detected and score.add < 1e-9 and 0 < score.target_visib_fract <= 1
        assert u.perception.score_world(0, report["fused"].T_world_obj)[0] < 1e-5
        gs = u.gripper_state()  # the hand waits at the pre-grasp pose, fully open
        np.testing.assert_allclose(gs.pos[2], u.table_height + u.workspace.safe_z, atol=3e-3)
        _, _, terminated, _, info = env.step(policy.act(obs))
        assert terminated and info["success"]
    finally:
        env.close()


def test_a_wrist_look_that_misses_the_target_looks_again_closer_above_it(ycb_root):
    env = pose_env("noisy", control_mode="grasp",
                   estimator_kwargs={"miss_rate": 0.5, "sigma_t": 0.0, "sigma_r": 0.0})
    try:
        obs, info = env.reset(seed=0)  # seeded: the fixed camera sees the target, the first wrist look misses it
        u = env.unwrapped
        assert info["target_detected"]
        policy = make_policy("scripted", second_look=True)
        policy.reset(env, obs)
        assert policy.look_report["looks"] == [0, 1] and policy.look_report["decision"] == "grasp"
        assert [s.detected for s in u.perception.looks] == [False, True]
        centre = u.object_pose_world(u.target_index)[:3, 3]
        hand = u.gripper_state().pos  # at the second look: above the target's centre, lower than the first
        np.testing.assert_allclose(hand[:2], centre[:2], atol=3e-3)
        assert u.table_height + 0.22 - 3e-3 <= hand[2] < u.table_height + u.workspace.safe_z - 0.05
        np.testing.assert_allclose(policy.look_report["fused"].T_world_obj[:3, 3], centre, atol=1e-5)
        _, _, _, _, info = env.step(policy.act(obs))
        assert info["success"]
    finally:
        env.close()


def test_a_second_look_episode_with_the_noisy_estimator_records_both_estimates(ycb_root, tmp_path):
    from ycb_grasp.tools.episodes import EpisodeConfig, EpisodeRunner, EstimatorSpec, PolicySpec

    config = EpisodeConfig(objects=tuple(OBJECTS), num_objects=(3, 3), seed=10000, camera_size=SMALL)
    spec = EstimatorSpec("noisy", {"sigma_t": 0.02})
    policy = PolicySpec("scripted", {"second_look": True})
    assert policy.label == "second_look" and PolicySpec("scripted", {"second_look": True, "fusion": "best"}).label \
        == "second_look-best"
    runner = EpisodeRunner(config, spec, policy)
    try:
        rec = runner.run(config.episode(0))
    finally:
        runner.close()
    assert rec["estimator"] == "noisy_t20mm_r5deg_m0+second_look" and rec["second_look"]
    assert rec["look_decision"] == "grasp" and len(rec["looks"]) == 1 and rec["steps"] > 20
    look = rec["looks"][0]
    assert look["camera"] == "wrist" and look["detected"] and look["score"] == 1.0 and 0 < look["target_visib_fract"] <= 1
    assert look["fused"]
    assert rec["add"] > 0 and look["add"] > 0 and rec["fused_add"] > 0 and math.isfinite(rec["fused_add_s"])
    assert rec["fused_add"] != rec["add"] and 0 <= rec["target_visib_fract"] <= 1 and rec["first_score"] == 1.0


def test_the_default_policy_takes_no_look_and_records_no_look_fields(ycb_root):
    from ycb_grasp.tools.episodes import EpisodeConfig, EpisodeRunner, EstimatorSpec

    assert ScriptedPolicy.run_label({}) == "scripted" and ScriptedPolicy.env_kwargs({}) == {}
    config = EpisodeConfig(objects=tuple(OBJECTS), num_objects=(3, 3), seed=10000, camera_size=SMALL,
                           control_mode="grasp")
    runner = EpisodeRunner(config, EstimatorSpec("noisy", {"sigma_t": 0.02}))
    try:
        assert not runner.env.unwrapped.wrist_camera
        rec = runner.run(config.episode(0))
        assert runner.policy.look_report is None and "looks" not in rec and rec["estimator"] == "noisy_t20mm_r5deg_m0"
    finally:
        runner.close()
    with pytest.raises(ValueError, match="wrist_camera=True"):
        env = gym.make(ycb_grasp.ENV_ID, objects=OBJECTS, num_objects=3, camera_size=SMALL, obs_mode="pose")
        try:
            obs, _ = env.reset(seed=0)
            make_policy("scripted", second_look=True).reset(env, obs)
        finally:
            env.close()


def test_grasp_mode_keeps_the_first_plan_when_no_grasp_fits_the_fused_pose(ycb_root, monkeypatch):
    from ycb_grasp.policies.planner import NoGraspError

    env = gym.make(ycb_grasp.ENV_ID, objects=OBJECTS, num_objects=3, camera_size=SMALL, obs_mode="pose",
                   control_mode="grasp", wrist_camera=True)
    try:
        obs, _ = env.reset(seed=0)
        one_look = make_policy("scripted")
        one_look.reset(env, obs)
        planned = one_look.act(obs)

        def no_grasp(self, *args, **kwargs):
            raise NoGraspError("no grasp fits the fused pose (stand-in)")

        policy = make_policy("scripted", second_look=True)
        monkeypatch.setattr(type(policy), "_plan_on_fused", no_grasp)
        obs, _ = env.reset(seed=0)
        policy.reset(env, obs)
        assert policy.look_report["decision"] == "kept_plan" and policy.look_report["looks"]
        np.testing.assert_array_equal(policy.act(obs), planned)
    finally:
        env.close()


def test_a_rescue_looks_from_the_wrist_when_the_fixed_camera_missed_the_target(ycb_root):
    from ycb_grasp.tools.episodes import EpisodeConfig, EpisodeRunner, EstimatorSpec, PolicySpec

    config = EpisodeConfig(objects=tuple(OBJECTS), num_objects=(3, 3), seed=10000, camera_size=SMALL)
    spec = EstimatorSpec("noisy", {"miss_rate": 0.5, "sigma_t": 0.0, "sigma_r": 0.0})
    with pytest.raises(ValueError, match="needs second_look=True"):
        make_policy("scripted", rescue=True)
    rescue = PolicySpec("scripted", {"second_look": True, "rescue": True})
    assert rescue.label == "second_look-rescue"
    records = {}
    for policy in (PolicySpec("scripted", {"second_look": True}), rescue):
        runner = EpisodeRunner(config, spec, policy)
        try:  # seeded: episode 1's fixed camera misses the target and the wrist finds it; episode 5's both miss it
            records[policy.label] = [runner.run(config.episode(i)) for i in (1, 5)]
        finally:
            runner.close()
    one, two = records["second_look"], records["second_look-rescue"]
    assert [r["detected"] for r in two] == [False] * 2 and all(r["failure"] == "missed" and not r["looks"] for r in one)
    found, hidden = two
    assert found["success"] and found["look_reason"] == "missed" and found["look_decision"] == "grasp"
    assert found["looks"][0]["detected"] and found["fused_add"] < 1e-9 and found["steps"] > 20
    assert hidden["failure"] == "missed" and hidden["look_decision"] == "missed" and hidden["steps"] > 0
    assert hidden["looks"] == [{**hidden["looks"][0], "detected": False}] and "wrist looks" in hidden["detail"]


def test_a_rescue_looks_above_the_target_when_no_grasp_fits_its_first_estimate(ycb_root, monkeypatch):
    from ycb_grasp.policies.planner import NoGraspError
    from ycb_grasp.policies.scripted import ScriptedGraspPolicy

    env = pose_env("noisy", control_mode="grasp", estimator_kwargs={"sigma_t": 0.02})
    try:
        def no_first_grasp(self, *args, **kwargs):
            raise NoGraspError("no grasp fits the first estimate (stand-in)")

        monkeypatch.setattr(ScriptedGraspPolicy, "reset", no_first_grasp)
        obs, info = env.reset(seed=0)
        u = env.unwrapped
        first = to_world(u.target_estimate, u.T_world_cam).T_world_obj
        policy = make_policy("scripted", second_look=True)
        with pytest.raises(Exception, match="no grasp fits the first estimate") as err:
            policy.reset(env, obs)
        assert err.value.kind == "no_grasp" and not u.perception.looks  # without a rescue: no look
        policy = make_policy("scripted", second_look=True, rescue=True)
        policy.reset(env, obs)
        report = policy.look_report
        assert report["reason"] == "no_grasp" and report["decision"] == "grasp" and report["looks"] == [0]
        hand = u.gripper_state().pos  # the rescue looked from above the first estimate, at the look height
        np.testing.assert_allclose(hand[:2], first[:2, 3], atol=3e-3)
        assert hand[2] >= u.table_height + 0.22 - 3e-3
        _, _, _, _, info = env.step(policy.act(obs))
        assert info["success"]
    finally:
        env.close()


def test_clear_rescues_a_missed_object_when_it_comes_round_again(ycb_root):
    from ycb_grasp.tools.clear_eval import ClearConfig, ClearRunner
    from ycb_grasp.tools.episodes import EstimatorSpec, PolicySpec

    config = ClearConfig(scenes=2, camera_size=SMALL)
    spec = EstimatorSpec("noisy", {"miss_rate": 0.4, "sigma_t": 0.0, "sigma_r": 0.0})
    runner = ClearRunner(config, spec, PolicySpec("scripted", {"second_look": True, "rescue": True}))
    try:  # seeded: scene 1's power drill is missed, deferred, missed again when it is the last one, and rescued
        rec = runner.run(config.plan()[1])
    finally:
        runner.close()
    assert [d["object"] for d in rec["deferrals"]] == ["035_power_drill"] and rec["placed"] == 5
    last = rec["picks"][-1]
    assert last["object"] == "035_power_drill" and last["placed"] and last["look_reason"] == "missed"
    assert [p["look_reason"] for p in rec["picks"][:-1]] == ["pre_grasp"] * 4


def test_the_cli_refuses_a_second_look_for_another_policy_and_bad_settings(tmp_path, capsys):
    from ycb_grasp.cli import main

    assert main(["evaluate", "--estimator", "oracle", "--second-look", "--policy", "sb3", "--out", str(tmp_path)]) == 2
    assert "--second-look is an option of the scripted policy, not of --policy sb3" in capsys.readouterr().err
    assert main(["evaluate", "--estimator", "oracle", "--second-look", "--policy-arg", "fusion=mean", "--episodes", "1",
                 "--out", str(tmp_path)]) == 2
    assert "fusion rule must be one of ['weighted', 'best', 'last', 'covariance', 'compare']" in capsys.readouterr().err
    assert main(["evaluate", "--estimator", "oracle", "--second-look", "--policy-arg", "fusion=compare", "--episodes",
                 "1", "--out", str(tmp_path)]) == 2
    assert "fusion='compare' needs an estimator that weighs hypotheses by render-and-compare" in capsys.readouterr().err


def test_clear_defers_an_object_once_without_spending_an_attempt(ycb_root):
    env = gym.make(ycb_grasp.CLEAR_ENV_ID, estimator="oracle", camera_size=SMALL)
    try:
        env.reset(seed=0, options={"scene": 0})
        u = env.unwrapped
        first = u.task.target_index
        assert u.can_defer()
        _, info = u.defer("test")
        assert u.task.target_index != first and info["deferred"] == [u.object_models[first].name]
        assert info["picks"] == [] and u.clear.state.attempts[first] == 0
        for _ in range(3):  # the three others go first
            assert u.task.target_index != first
            _, _, _, _, info = u.skip("missed")
        assert u.task.target_index != first  # the fourth other object, then the deferred one
        u.skip("missed")
        assert u.task.target_index == first and not u.can_defer()
        with pytest.raises(RuntimeError, match="cannot be deferred"):
            u.defer()
    finally:
        env.close()


# ---------------------------------------------------------------------- wrist-view training images
def test_render_dataset_wrist_camera_writes_pre_grasp_views_whose_poses_explain_the_masks(tmp_path, ycb_root):
    import json

    import cv2

    from ycb_grasp.sim.objects import load_model
    from ycb_grasp.sim.wrist_camera import WRIST_CAMERA
    from ycb_grasp.tools.render_dataset import RenderConfig, render_dataset
    from yolopose.data.bop import BopDataset

    W, H = 160, 120
    config = RenderConfig(images=3, seed=2, objects=("004_sugar_box", "007_tuna_fish_can"), num_objects=(2, 2),
                          camera_size=(W, H), masks=True, depth=True, images_per_scene=3, camera="wrist")
    render_dataset(tmp_path, config, progressbar=False)
    info = json.loads((tmp_path / "dataset_info.json").read_text())["splits"]["train_synt"]
    assert info["camera"]["K"] == WRIST_CAMERA.intrinsics((W, H)).reshape(-1).tolist() and "wrist_views" in info["camera"]
    cams = json.loads((tmp_path / "train_synt" / "000000" / "scene_camera.json").read_text())
    heights = set()
    for cam_entry in cams.values():
        R_w2c, t_w2c = np.array(cam_entry["cam_R_w2c"]).reshape(3, 3), np.array(cam_entry["cam_t_w2c"]) / 1000
        np.testing.assert_allclose(R_w2c.T[:, 2], [0, 0, -1], atol=1e-9)  # looking straight down
        heights.add(round(float((-R_w2c.T @ t_w2c)[2]), 4))
    assert len(heights) == 3 and all(0.22 + 0.074 - 1e-3 <= h <= 0.45 + 0.074 for h in heights)  # seeded poses
    seen = 0
    for sample in BopDataset(tmp_path, "train_synt", visib_threshold=0.0):
        for k, obj in enumerate(sample.objects):
            full_path = obj.mask_visib_path.parent.parent / "mask" / obj.mask_visib_path.name
            full = cv2.imread(str(full_path), cv2.IMREAD_GRAYSCALE) > 127
            if full.sum() < 30:
                continue
            seen += 1
            pts = load_model(obj.obj_id).sample_points(400, seed=k) @ obj.R.T + obj.t
            uv = np.round(pts[:, :2] / pts[:, 2:] * [sample.K[0, 0], sample.K[1, 1]] + sample.K[:2, 2]).astype(int)
            inside = (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
            grown = cv2.dilate(full.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
            assert grown[uv[inside, 1], uv[inside, 0]].mean() > 0.98  # the wrist-frame pose explains the mask
            assert 0.0 <= obj.visib_fract <= 1.0
    assert seen >= 3  # every view shows the object it was taken above
    with pytest.raises(ValueError, match="camera must be one of"):
        RenderConfig(images=1, camera="side")


def test_second_look_report_rebuilds_the_stored_table(tmp_path):
    """benchmarks/experiments/second_look_report.py on the stored records writes the stored table."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    results = Path(__file__).resolve().parents[1] / "benchmarks/results/second_look"
    subprocess.run([sys.executable, str(results.parents[2] / "benchmarks/experiments/second_look_report.py"),
                    str(results / "runs"), str(tmp_path)], check=True, capture_output=True)
    assert json.loads((tmp_path / "second_look.json").read_text()) == json.loads((results / "second_look.json").read_text())
    assert (tmp_path / "second_look.md").read_text() == (results / "second_look.md").read_text()
