"""Physics of YCBGrasp-v0: settling, grasp success, hold latch, blow-up handling, bad input."""

import numpy as np
import pytest

from ycb_grasp.env import YCBGraspEnv
from ycb_grasp.tasks.pick import HOLD_TIME, LIFT_SUCCESS
from ycb_grasp.sim.objects import ModelsNotFoundError
from ycb_grasp.sim.spawn import deepest_penetration, max_speeds

CONVEX = ["002_master_chef_can", "003_cracker_box", "004_sugar_box", "005_tomato_soup_can",
          "006_mustard_bottle", "007_tuna_fish_can", "008_pudding_box", "010_potted_meat_can",
          "036_wood_block", "061_foam_brick"]


def top_down_grasp(env):
    """(x, y, yaw, tcp height) across the target's narrowest horizontal width, from its GT pose."""
    i = env.target_index
    T = env.object_pose_world(i)
    pts = env.object_models[i].vertices @ T[:3, :3].T + T[:3, 3]
    c = pts[:, :2].mean(0)
    _, vecs = np.linalg.eigh(np.cov((pts[:, :2] - c).T))
    minor = vecs[:, 0]
    ext = (pts[:, :2] - c) @ minor
    centre = c + minor * (ext.max() + ext.min()) / 2
    top = pts[:, 2].max()
    height = max(0.022, min(top - 0.035, top / 2 + 0.02))
    return centre[0], centre[1], np.arctan2(minor[1], minor[0]) - np.pi / 2, height


def test_reset_settles_without_interpenetration(ycb_root):
    env = YCBGraspEnv(objects=CONVEX, num_objects=5)
    try:
        for seed in range(4):
            obs, _ = env.reset(seed=seed)
            assert obs["obj_mask"].sum() == 5
            qvel = env.index.obj_qvel[env.active]
            speed, spin = max_speeds(env.data, qvel)
            assert speed < 0.01 and spin < 0.1
            assert deepest_penetration(env.data, env.index.geom_object, env.active) <= 0.003
            z = env.data.xpos[env.index.obj_body[env.active], 2]
            assert np.all(z > env.table_height) and np.all(z < 0.3)
            ids = obs["obj_ids"][obs["obj_mask"] == 1]
            assert np.all(np.diff(ids) > 0)  # slots sorted by obj_id, no duplicates
            assert obs["obj_ids"][obs["target_slot"]] == obs["target_obj_id"]
    finally:
        env.close()


@pytest.mark.parametrize("name", ["061_foam_brick", "004_sugar_box", "021_bleach_cleanser"])
def test_grasp_mode_lifts_target(ycb_root, name):
    env = YCBGraspEnv(objects=[name], num_objects=1, control_mode="grasp", reward_mode="sparse")
    try:
        env.reset(seed=0)
        obs, reward, terminated, truncated, info = env.step(env.grasp_action(*top_down_grasp(env)))
        assert info["success"] and info["is_grasped"] and reward == 1.0
        assert terminated and not truncated
        assert info["lift"] >= LIFT_SUCCESS
        assert obs["proprio"][5] == 1.0  # is_grasped flag in proprioception
    finally:
        env.close()


def test_grasp_mode_miss_is_not_success(ycb_root):
    env = YCBGraspEnv(objects=["061_foam_brick"], num_objects=1, control_mode="grasp")
    try:
        env.reset(seed=0)
        x, y, yaw, h = top_down_grasp(env)
        _, reward, terminated, _, info = env.step(env.grasp_action(x + 0.15, y, yaw, h))
        assert terminated and not info["success"] and reward == 0.0 and not info["is_grasped"]
    finally:
        env.close()


def test_ee_delta_success_needs_one_second_hold(ycb_root):
    env = YCBGraspEnv(objects=["061_foam_brick", "004_sugar_box"], num_objects=1, target="061_foam_brick",
                      reward_mode="dense")
    try:
        env.reset(seed=1)
        x, y, yaw, h = top_down_grasp(env)
        safe = env.workspace.safe_z
        plan = [((x, y, safe), 0.18, 40), ((x, y, h), 0.18, 30), ((x, y, h), 0.0, 8), ((x, y, h + 0.2), 0.0, 40)]
        rewards, lifted_steps, info = [], 0, {}
        for pos, opening, steps in plan:
            for _ in range(steps):
                _, r, terminated, truncated, info = env.step(env.action_towards(np.array(pos), yaw, opening))
                rewards.append(r)
                lifted_steps += info["is_grasped"] and info["lift"] >= LIFT_SUCCESS
                assert not truncated
                if terminated:
                    break
            if terminated:
                break
        assert terminated and info["success"] and rewards[-1] == 1.0
        assert lifted_steps == round(HOLD_TIME / env.control_dt)  # success exactly after 1 s held
        assert all(-1.0 <= r < 0.0 for r in rewards[:-1])  # dense shaping is a cost before success
        assert rewards[-2] > rewards[0]  # shaping grows as the gripper reaches, grasps and lifts
    finally:
        env.close()


def test_physics_blow_up_truncates_with_error(ycb_root, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes warnings to MUJOCO_LOG.TXT in the cwd
    env = YCBGraspEnv(objects=["004_sugar_box", "061_foam_brick"], num_objects=2)
    try:
        obs0, _ = env.reset(seed=0)
        i = env.active[0]
        env.data.qvel[env.index.obj_qvel[i]:env.index.obj_qvel[i] + 3] = [0.0, 0.0, 1e4]
        obs, reward, terminated, truncated, info = env.step(np.zeros(5, np.float32))
        assert truncated and not terminated and reward == 0.0
        assert "physics_error" in info and "m/s" in info["physics_error"]
        assert env.observation_space.contains(obs)
        assert np.array_equal(obs["obj_pos"], obs0["obj_pos"])  # the last valid observation
        with pytest.raises(RuntimeError, match="reset"):
            env.step(np.zeros(5, np.float32))
        env.reset(seed=1)
        env.data.qvel[:] = np.nan
        _, _, _, truncated, info = env.step(np.zeros(5, np.float32))
        assert truncated and ("non-finite" in info["physics_error"] or "BADQVEL" in info["physics_error"])
        obs, info = env.reset(seed=2)
        assert "physics_error" not in info and env.observation_space.contains(obs)
    finally:
        env.close()


def test_bad_actions(ycb_root):
    env = YCBGraspEnv(objects=["061_foam_brick"], num_objects=1)
    try:
        env.reset(seed=0)
        for bad in ([np.nan, 0, 0, 0, 0], [0, 0, np.inf, 0, 0]):
            with pytest.raises(ValueError, match="NaN or inf"):
                env.step(np.array(bad, np.float32))
        with pytest.raises(ValueError, match="shape"):
            env.step(np.zeros(4, np.float32))
        # out-of-range actions are clipped to [-1, 1]: same result as the clipped action
        env.reset(seed=0)
        big = env.step(np.array([5.0, -7.0, 3.0, 9.0, -4.0]))[0]
        env.reset(seed=0)
        clipped = env.step(np.array([1.0, -1.0, 1.0, 1.0, -1.0]))[0]
        assert np.array_equal(big["proprio"], clipped["proprio"])
    finally:
        env.close()


def test_bad_constructor_arguments(ycb_root, tmp_path):
    with pytest.raises(ValueError, match="unknown YCB-Video object"):
        YCBGraspEnv(objects=["999_teapot"])
    for size in [(0, 480), (-640, 480), (100000, 480), (64.5, 48), "640x480"]:
        with pytest.raises(ValueError, match="camera_size"):
            YCBGraspEnv(objects=["061_foam_brick"], camera_size=size)
    with pytest.raises(ValueError, match="num_objects"):
        YCBGraspEnv(objects=["061_foam_brick"], num_objects=2)
    with pytest.raises(ValueError, match="num_objects"):
        YCBGraspEnv(objects=["061_foam_brick", "004_sugar_box"], num_objects=(2, 1))
    with pytest.raises(ValueError, match="obs_mode"):
        YCBGraspEnv(objects=["061_foam_brick"], obs_mode="depth")
    with pytest.raises(ValueError, match="render_mode"):
        YCBGraspEnv(objects=["061_foam_brick"], render_mode="human")
    with pytest.raises(ValueError, match="not in the objects list"):
        YCBGraspEnv(objects=["061_foam_brick"], target="004_sugar_box")
    with pytest.raises(ModelsNotFoundError, match="ycb-grasp download-assets"):
        YCBGraspEnv(objects=["061_foam_brick"], models_root=tmp_path / "nowhere")
    with pytest.raises(ModelsNotFoundError, match="ycb-grasp download-assets"):
        YCBGraspEnv(objects=["061_foam_brick"], models_root=tmp_path)  # exists, but holds no models
