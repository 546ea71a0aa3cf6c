"""Gymnasium API of YCBGrasp-v0: env checkers, registration, seeding, vector envs, pickling."""

import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import ycb_grasp
from ycb_grasp.env import YCBGraspEnv

EASY = ["004_sugar_box", "061_foam_brick"]


@pytest.mark.parametrize(
    "kwargs",
    [dict(obs_mode="state", control_mode="ee_delta", reward_mode="dense"),
     dict(obs_mode="rgb", control_mode="ee_delta", camera_size=(64, 48)),
     dict(obs_mode="state", control_mode="grasp")],
    ids=["state-ee_delta-dense", "rgb-ee_delta", "state-grasp"],
)
def test_env_checkers(ycb_root, kwargs):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(ycb_grasp.ENV_ID, objects=EASY, num_objects=(1, 2), render_mode="rgb_array", **kwargs)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", category=UserWarning)  # a checker warning fails the test
            gym_check_env(env.unwrapped, skip_render_check=False)
            # per-slot (5, 3)/(5, 9) pose arrays are deliberate; SB3's MultiInputPolicy flattens them
            warnings.filterwarnings("ignore", message=".*unconventional shape.*")
            sb3_check_env(env.unwrapped, warn=True)
    finally:
        env.close()


def test_make_without_prior_import(ycb_root):
    code = ("import gymnasium as gym\n"
            "env = gym.make('ycb_grasp:YCBGrasp-v0', objects=['061_foam_brick'], num_objects=1)\n"
            "obs, info = env.reset(seed=0)\n"
            "assert env.spec.max_episode_steps == 200 and info['target_obj_id'] == 21\n"
            "print('ok')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and out.stdout.strip().endswith("ok"), out.stderr[-2000:]


def test_registered_time_limit(ycb_root):
    env = gym.make(ycb_grasp.ENV_ID, objects=["061_foam_brick"], num_objects=1)
    try:
        env.reset(seed=0)
        truncated = False
        for n in range(1, 201):
            _, _, terminated, truncated, _ = env.step(np.zeros(5, np.float32))
            assert not terminated
            if truncated:
                break
        assert truncated and n == 200
    finally:
        env.close()


def _rollout(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    frames = [obs]
    for a in actions:
        frames.append(env.step(a)[0])
    return frames


def test_same_seed_same_scene_and_images(ycb_root):
    objects = EASY + ["005_tomato_soup_can", "010_potted_meat_can"]
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (3, 5)).astype(np.float32)
    a = YCBGraspEnv(objects=objects, obs_mode="rgb", camera_size=(160, 120))
    b = YCBGraspEnv(objects=objects, obs_mode="rgb", camera_size=(160, 120))
    try:
        b.reset(seed=99)  # a different history must not matter
        b.step(actions[0])
        ra, rb = _rollout(a, 7, actions), _rollout(b, 7, actions)
        for fa, fb in zip(ra, rb):
            assert fa["target_obj_id"] == fb["target_obj_id"]
            assert np.array_equal(fa["image"], fb["image"])
            assert np.array_equal(fa["proprio"], fb["proprio"])
        other = _rollout(a, 8, actions[:0])[0]
        assert not np.array_equal(other["image"], ra[0]["image"])
    finally:
        a.close()
        b.close()


def test_async_vector_env_and_pickle(ycb_root):
    env = YCBGraspEnv(objects=EASY, num_objects=1, obs_mode="rgb", camera_size=(64, 48))
    env.reset(seed=0)
    env.render_camera()
    clone = pickle.loads(pickle.dumps(env))  # the GL context is not part of the pickle
    assert not clone.world.renderer.is_open
    assert np.array_equal(clone.render_camera(), env.render_camera())
    clone.close()
    env.close()
    assert not env.world.renderer.is_open

    def make():
        return YCBGraspEnv(objects=EASY, num_objects=1, obs_mode="rgb", camera_size=(64, 48))

    # "spawn": a forked child must not inherit this process's EGL context (Mesa can deadlock)
    venv = gym.vector.AsyncVectorEnv([make, make], context="spawn")
    try:
        obs, info = venv.reset(seed=[1, 2])
        assert obs["image"].shape == (2, 48, 64, 3) and obs["image"].dtype == np.uint8
        obs, reward, terminated, truncated, info = venv.step(np.zeros((2, 5), np.float32))
        assert reward.shape == (2,) and info["K"].shape == (2, 3, 3)
        assert obs["image"].std() > 0
    finally:
        venv.close()


@pytest.mark.parametrize("kwargs", [dict(obs_mode="state", control_mode="grasp"),
                                    dict(obs_mode="pose", control_mode="ee_delta")], ids=["state-grasp", "pose-ee_delta"])
def test_flat_slots_pass_sb3s_checker_without_a_warning(ycb_root, kwargs):
    from gymnasium.wrappers import DtypeObservation, FlattenObservation
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(ycb_grasp.ENV_ID, objects=EASY, num_objects=(1, 2), flat_slots=True, **kwargs)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # any warning fails the test
            sb3_check_env(env.unwrapped, warn=True)
        obs, _ = env.reset(seed=3)
        assert obs["obj_rot"].shape == (45,) and obs["obj_pos"].shape == (15,)
        slots = gym.make(ycb_grasp.ENV_ID, objects=EASY, num_objects=(1, 2), **kwargs)
        ref, _ = slots.reset(seed=3)
        np.testing.assert_array_equal(obs["obj_pos"], ref["obj_pos"].reshape(-1))
        slots.close()
        flat = DtypeObservation(FlattenObservation(env), np.float32)  # the documented flat float32 vector
        vector, _ = flat.reset(seed=3)
        assert vector.dtype == np.float32 and vector.ndim == 1 and flat.observation_space.contains(vector)
    finally:
        env.close()


def test_default_env_passes_checkers(ycb_root):
    """The Done criterion: gym.make("YCBGrasp-v0") with every default (21 objects, 640x480)."""
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(ycb_grasp.ENV_ID)
    try:
        base = env.unwrapped
        assert len(base.object_models) == 21 and base.num_objects == (1, 5)
        assert base.obs_mode == "state" and base.control_mode == "ee_delta" and base.camera_size == (640, 480)
        with warnings.catch_warnings():
            warnings.simplefilter("error", category=UserWarning)
            gym_check_env(base)
            warnings.filterwarnings("ignore", message=".*unconventional shape.*")
            sb3_check_env(base, warn=True)
        obs, _ = env.reset(seed=11)
        # the gripper waits outside the camera view: the first image shows the objects unoccluded
        geoms = base.world.renderer.segmentation(base.model, base.data, base.index.camera)
        assert not np.isin(geoms, base.index.gripper_geoms).any()
        seg = base.segmentation()
        for obj_id in obs["obj_ids"][obs["obj_mask"] == 1]:
            assert (seg == obj_id).sum() > 50  # every spawned object is in view
    finally:
        env.close()


def test_closed_env_refuses_work_and_namespaced_id_makes_the_env(ycb_root):
    env = gym.make(ycb_grasp.NAMESPACED_ID, objects=EASY, num_objects=1, render_mode="rgb_array",
                   camera_size=(64, 48))
    assert isinstance(env.unwrapped, YCBGraspEnv)
    env.reset(seed=0)
    env.close()
    env.close()  # idempotent
    for call in (lambda: env.reset(seed=1), lambda: env.unwrapped.step(env.action_space.sample()), env.unwrapped.render):
        with pytest.raises(RuntimeError, match="closed YCBGrasp env"):
            call()


FORK_SCRIPT = """
import gymnasium as gym
from ycb_grasp.env import YCBGraspEnv

def make():
    return YCBGraspEnv(objects=["004_sugar_box"], num_objects=1, obs_mode="rgb", camera_size=(64, 48))

parent = make()
parent.reset(seed=0)
parent.render_camera()  # the parent now holds a GL context
venv = gym.vector.AsyncVectorEnv([make, make], context="fork")
try:
    venv.reset(seed=0)
except Exception as err:
    print("REFUSED:", err)
else:
    print("NO ERROR")
finally:
    venv.close(terminate=True)
"""


def test_fork_after_render_refuses_with_the_fix_instead_of_hanging(ycb_root):
    """Before: reset() of fork-started workers never returned once the parent had rendered."""
    done = subprocess.run([sys.executable, "-c", FORK_SCRIPT], capture_output=True, text=True, timeout=240)
    assert "REFUSED:" in done.stdout, done.stdout + done.stderr
    assert "context='spawn'" in done.stdout
