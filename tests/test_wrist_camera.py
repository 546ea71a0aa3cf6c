"""The wrist (eye-in-hand) camera: its pose follows the hand, K and the pose project onto the rendered
image, it changes neither the physics nor the fixed camera's images, and bad arguments fail clearly."""

import pickle
import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import ycb_grasp
from ycb_grasp.env import YCBGraspEnv
from ycb_grasp.sim import camera as cam
from ycb_grasp.sim.scene import GROUP_HIDDEN
from ycb_grasp.sim.wrist_camera import WRIST_CAMERA

CONVEX = ["005_tomato_soup_can", "010_potted_meat_can", "061_foam_brick"]
OFFSET = np.array([0.0, 0.0, WRIST_CAMERA.height])  # camera centre - TCP, world frame, at any yaw


def drive(env, goal, yaw, opening, steps):
    """``steps`` ee_delta steps towards a TCP pose; the last step's info."""
    u = env.unwrapped
    for _ in range(steps):
        _, _, _, _, info = env.step(u.action_towards(goal, yaw, opening))
    return info


def wrist_uv(info, p_world):
    """(u, v) pixel of a world point in the wrist image, and its depth (m)."""
    p = (cam.invert(info["T_world_wrist"]) @ np.append(p_world, 1.0))[:3]
    return cam.project(info["K_wrist"], p[None])[0], p[2]


def test_wrist_pose_follows_the_gripper(ycb_root):
    env = YCBGraspEnv(objects=["061_foam_brick"], num_objects=1, camera_size=(64, 48), wrist_camera=True)
    try:
        _, info = env.reset(seed=0)
        u = env.unwrapped
        assert u.model.tree_sleep_policy[u.model.body_treeid[u.index.gripper_bodies[0]]] == \
            mujoco.mjtSleepPolicy.mjSLEEP_AUTO_NEVER  # the hand's camera pose never goes stale
        np.testing.assert_allclose(info["T_world_wrist"][:3, 3], u.gripper_state().pos + OFFSET, atol=1e-6)
        for goal, yaw in [((0.1, -0.1, 0.3), 0.0), ((-0.12, 0.05, 0.18), 0.0), ((0.0, 0.1, 0.25), 0.9)]:
            goal = np.array(goal)
            for _ in range(25):  # moving (up to 0.2 m/s) then at rest
                _, _, _, _, info = env.step(u.action_towards(goal, yaw, 0.12))
                T, st = info["T_world_wrist"], u.gripper_state()
                R = T[:3, :3]
                assert np.allclose(R.T @ R, np.eye(3), atol=1e-9) and np.isclose(np.linalg.det(R), 1.0)
                # the pose of the last physics step's kinematics: at most one 2 ms step behind the joints
                np.testing.assert_allclose(T[:3, 3], st.pos + OFFSET, atol=1.5e-3)
                np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-9)  # optical axis: straight down
            np.testing.assert_allclose(st.pos, goal, atol=2e-3)
            np.testing.assert_allclose(T[:3, 3], st.pos + OFFSET, atol=1e-4)
            c, s = np.cos(st.yaw), np.sin(st.yaw)
            np.testing.assert_allclose(T[:3, 0], [c, s, 0], atol=1e-6)  # image right = the hand's +x
            np.testing.assert_allclose(T[:3, 1], [s, -c, 0], atol=1e-6)  # image down = the hand's -y
            assert np.isclose(st.yaw, yaw, atol=0.02)
        assert np.allclose(u.T_world_wrist, T) and np.allclose(info["K_wrist"], WRIST_CAMERA.intrinsics((64, 48)))
    finally:
        env.close()


def test_target_under_the_hand_is_centred_in_the_wrist_image(ycb_root):
    """Segmentation-free: the pixels the target changes (against the same render with the target hidden)
    are where K_wrist and T_world_wrist project its surface, above it and 5 cm beside it."""
    W, H = 320, 240
    env = YCBGraspEnv(objects=CONVEX, num_objects=3, camera_size=(W, H), wrist_camera=True)
    try:
        env.reset(seed=4, options={"target": "005_tomato_soup_can"})
        u = env.unwrapped
        m, target = u.model, u.target_index
        T_obj = u.object_pose_world(target)
        surface = u.object_models[target].sample_points(3000, seed=0) @ T_obj[:3, :3].T + T_obj[:3, 3]
        hide = u.index.obj_visual_geoms[target]
        for dx, steps in [(0.0, 30), (0.05, 10)]:  # pre-grasp 0.2 m above the can's centre, then 5 cm to +x
            info = drive(env, T_obj[:3, 3] + [dx, 0.0, 0.2], 0.0, 0.14, steps)
            img = u.render_wrist()
            assert img.shape == (H, W, 3) and img.dtype == np.uint8
            saved = m.geom_group[hide].copy()
            m.geom_group[hide] = GROUP_HIDDEN
            try:
                table_only = u.render_wrist()
            finally:
                m.geom_group[hide] = saved
            changed = np.abs(img.astype(int) - table_only.astype(int)).sum(-1) > 30
            vv, uu = np.nonzero(changed)
            (pu, pv), depth = wrist_uv(info, T_obj[:3, 3])
            assert 0.25 < depth < 0.35
            assert changed[int(round(pv)), int(round(pu))]  # the can's own pixels, not the table's colour
            if dx == 0.0:  # straight above: the can's centre projects onto the principal point
                np.testing.assert_allclose([pu, pv], info["K_wrist"][:2, 2], atol=1.0)
                assert np.hypot(pu - W / 2, pv - H / 2) < 0.03 * W
            else:  # the hand moved to +x = image right, so the can moved left
                assert pu < info["K_wrist"][0, 2] - 0.5 * info["K_wrist"][0, 0] * dx / depth
            # a convex object's silhouette is the projection of its surface: the same bounding box
            uv = np.array([wrist_uv(info, p)[0] for p in surface])
            np.testing.assert_allclose([uu.min(), vv.min(), uu.max(), vv.max()],
                                       [*uv.min(0), *uv.max(0)], atol=2.0)
    finally:
        env.close()


@pytest.mark.parametrize("wrist_size, scenario", [(None, "pick"), ((64, 48), "shift")],
                         ids=["shared-renderer", "own-renderer-shifted-corrupted"])
def test_wrist_camera_changes_no_physics_or_main_images(ycb_root, wrist_size, scenario):
    kw = dict(objects=CONVEX, num_objects=2, obs_mode="rgb", camera_size=(96, 72), scenario=scenario)
    plain, wrist = YCBGraspEnv(**kw), YCBGraspEnv(**kw, wrist_camera=True, wrist_camera_size=wrist_size)
    try:
        assert plain.model.ncam == 1 and "wrist_image" not in plain.observation_space.spaces
        assert plain.K_wrist is None and plain.world.wrist_renderer is None
        with pytest.raises(RuntimeError, match="wrist_camera=True"):
            plain.render_wrist()
        assert set(wrist.observation_space.spaces) == set(plain.observation_space.spaces) | {"wrist_image"}
        ww, wh = wrist_size or (96, 72)
        assert wrist.observation_space["wrist_image"].shape == (wh, ww, 3)
        assert (wrist.world.wrist_renderer is wrist.world.renderer) == (wrist_size is None)
        for seed in (2, 3):
            (o1, i1), (o2, i2) = plain.reset(seed=seed), wrist.reset(seed=seed)
            goal = plain.object_pose_world(plain.target_index)[:3, 3] + [0.0, 0.0, 0.15]
            for k in range(12):  # the hand comes into both views
                assert set(i2) - set(i1) == {"K_wrist", "T_world_wrist"} and set(i1) <= set(i2)
                for key in i1:
                    assert np.array_equal(i1[key], i2[key]), key
                for key in o1:
                    assert np.array_equal(o1[key], o2[key]), key
                assert np.array_equal(plain.data.qpos, wrist.data.qpos)
                assert np.array_equal(plain.data.qvel, wrist.data.qvel)
                assert wrist.observation_space.contains(o2) and o2["wrist_image"].std() > 0
                wrist.render_wrist()  # an extra wrist render between steps changes nothing either
                a = plain.action_towards(goal, 0.3, 0.1)
                o1, _, _, _, i1 = plain.step(a)
                o2, _, _, _, i2 = wrist.step(a)
        clone = pickle.loads(pickle.dumps(wrist))  # the copy renders its own wrist image
        assert (clone.world.wrist_renderer is clone.world.renderer) == (wrist_size is None)
        assert np.array_equal(clone.render_wrist(), wrist.render_wrist())
        clone.close()
    finally:
        plain.close()
        wrist.close()
    assert not wrist.world.renderer.is_open and not wrist.world.wrist_renderer.is_open


def test_env_checker_passes_with_the_wrist_camera(ycb_root):
    env = gym.make(ycb_grasp.ENV_ID, objects=["004_sugar_box", "061_foam_brick"], num_objects=(1, 2),
                   obs_mode="rgb", camera_size=(64, 48), wrist_camera=True, wrist_camera_size=(48, 32),
                   render_mode="rgb_array")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", category=UserWarning)  # a checker warning fails the test
            gym_check_env(env.unwrapped, skip_render_check=False)
        assert env.observation_space["wrist_image"].shape == (32, 48, 3)
    finally:
        env.close()


@pytest.mark.parametrize("kwargs, error, match", [
    (dict(wrist_camera=True, wrist_camera_size=(8, 8)), ValueError, r"wrist_camera_size must be \(width, height\)"),
    (dict(wrist_camera=True, wrist_camera_size=(320,)), ValueError, "wrist_camera_size must be"),
    (dict(wrist_camera=True, wrist_camera_size=(320.5, 240)), ValueError, "wrist_camera_size must be"),
    (dict(wrist_camera=True, wrist_camera_size="320x240"), ValueError, "wrist_camera_size must be"),
    (dict(wrist_camera_size=(320, 240)), ValueError, "needs wrist_camera=True"),
    (dict(wrist_camera="yes"), TypeError, "wrist_camera must be True or False"),
])
def test_bad_wrist_arguments_are_clear_errors(kwargs, error, match):
    with pytest.raises(error, match=match):
        YCBGraspEnv(objects=["061_foam_brick"], **kwargs)


def test_wrist_views_rise_where_the_camera_would_touch_an_object(ycb_root):
    """ycb_grasp.bop.views.place_hand_clear: a hand pose whose camera is nearer an object than the masks'
    projection allows rises to WRIST_NEAREST; every other pose is place_hand's."""
    from ycb_grasp.bop import views
    from ycb_grasp.bop.gt_info import MIN_DEPTH

    env = YCBGraspEnv(objects=["021_bleach_cleanser"], num_objects=1, camera_size=(160, 120), wrist_camera=True)
    try:
        env.reset(seed=0)
        i = int(env.active[0])
        T = env.object_pose_world(i)
        top = float((env.object_models[i].vertices @ T[:3, :3].T + T[:3, 3])[:, 2].max())
        high = np.array([T[0, 3], T[1, 3], top + 0.05])
        views.place_hand(env, high, 0.3, 0.18)
        plain = env.T_world_wrist.copy()
        views.place_hand_clear(env, high, 0.3, 0.18)
        assert np.array_equal(env.T_world_wrist, plain) and views.nearest_depth(env) > MIN_DEPTH
        low = np.array([T[0, 3], T[1, 3], top - 0.03])
        views.place_hand(env, low, 0.3, 0.18)
        assert views.nearest_depth(env) < MIN_DEPTH  # its masks could not be projected
        views.place_hand_clear(env, low, 0.3, 0.18)
        assert views.nearest_depth(env) == pytest.approx(views.WRIST_NEAREST, abs=1e-6)
        np.testing.assert_allclose(env.T_world_wrist[:2, 3], plain[:2, 3], atol=1e-9)  # raised, not moved sideways
    finally:
        env.close()
