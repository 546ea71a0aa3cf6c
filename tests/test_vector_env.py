"""ycb_grasp.vector.BatchedEstimateVecEnv: the workers' frames estimated in one batch call in this process give
the observations, rewards and infos of plain envs with the same estimator and seeds."""

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from ycb_grasp.estimators import Estimate, PoseEstimator, make_estimator  # noqa: E402
from ycb_grasp.estimators.base import check_inputs  # noqa: E402
from ycb_grasp.vector import BatchedEstimateVecEnv, batchable, pose_env_factory  # noqa: E402

OBJECTS = ["004_sugar_box", "005_tomato_soup_can", "061_foam_brick"]
SEED, STEPS, STEPS_ALL = 7, 4, 2  # STEPS_ALL steps with batch='all', the rest with 'ready'


class PixelEstimator(PoseEstimator):
    """A deterministic estimator of the image, K and camera pose alone: any change of the scene, the sensor
    noise or the camera pose (an RNG drawn in another order) changes its estimates."""

    name = "pixels"

    def __init__(self) -> None:
        self._env = None

    def bind(self, env) -> None:
        self._env = env.unwrapped

    def estimate(self, rgb, K):
        check_inputs(rgb, K)
        T = self.camera_pose(self._env.T_world_cam)
        mean = rgb.reshape(-1, 3).mean(axis=0) / 255.0
        out = []
        for obj_id in (4, 5, 21):  # the objects' obj_ids (sugar box, soup can, foam brick)
            c = rgb[:, obj_id::21].mean() / 255.0
            t = np.array([mean[0] - 0.5, mean[1] - 0.5, 0.5 + mean[2] + c]) + 0.01 * T[:3, 3] + 1e-4 * K[0, 0]
            out.append(Estimate(obj_id, float(np.clip(c, 0.0, 1.0)), T[:3, :3].T, t))
        return out


class TargetPixelEstimator(PixelEstimator):
    """:class:`PixelEstimator` whose estimate of the episode's target moves with its obj_id: it must be told
    the target of every frame, also when a vector env estimates the frames in its main process."""

    name = "target-pixels"
    reads_target = True

    def estimate(self, rgb, K):
        target = self.task_target(self._env)
        if target is None:
            raise ValueError("no episode target for this frame")
        return [Estimate(e.obj_id, e.score, e.R, e.t + (0.001 * target if e.obj_id == target else 0.0))
                for e in super().estimate(rgb, K)]


#: A factory that builds its env with an estimator of its own instead of the one it is given; a lambda is
#: pickled by value, so its worker does not import this module (nor stable-baselines3 and torch with it).
IGNORES_ITS_ESTIMATOR = lambda estimator: pose_env_factory(  # noqa: E731
    control_mode="grasp", camera_size=(64, 48), objects=OBJECTS[:1])(make_estimator("oracle"))


def _make():
    return pose_env_factory(control_mode="grasp", camera_size=(64, 48), objects=OBJECTS, num_objects=(1, 2),
                            scenario="shift", flat_slots=True)


def _plain_run(make, seed, actions, estimator_class=PixelEstimator):
    """(observations, rewards, dones, infos) of a plain env stepped as an SB3 worker steps it."""
    env = make(estimator_class())
    obs, _ = env.reset(seed=seed)
    observations, rewards, dones, infos = [obs], [], [], []
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        if terminated or truncated:
            obs, reset_info = env.reset()
            info = {**info, "reset": reset_info}
        observations.append(obs)
        rewards.append(reward)
        dones.append(terminated or truncated)
        infos.append(info)
    env.close()
    return observations, rewards, dones, infos


def _same_info(a: dict, b: dict) -> None:
    keys = set(a) - {"estimator_latency"}
    assert keys == set(b) - {"estimator_latency", "terminal_observation", "TimeLimit.truncated"}
    for k in keys:
        if k == "reset":
            _same_info(a[k], b[k])
        else:
            np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(b[k]), err_msg=k)


@pytest.mark.parametrize("estimator_class", [PixelEstimator, TargetPixelEstimator])
def test_batched_estimates_give_the_plain_envs_observations_rewards_and_infos(ycb_root, estimator_class):
    make = _make()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (STEPS, 2, 4)).astype(np.float32)
    venv = BatchedEstimateVecEnv([make, make], estimator_class())
    try:
        assert venv.batched and venv.num_envs == 2 and venv.batch == "all"
        venv.seed(SEED)
        vec_obs = [venv.reset()]
        vec_reset_infos = [venv.reset_infos]
        vec_steps = []
        for step, a in enumerate(actions):
            if step == STEPS_ALL:
                # grasp mode: every step ends the episode, so each step asks one frame per worker; "all": in one call
                assert venv.estimate_times.calls == 1 + STEPS_ALL and venv.estimate_times.frames == 2 * (1 + STEPS_ALL)
                venv.batch = "ready"  # the rest: the frames there whenever the estimator is free
            obs, rewards, dones, infos = venv.step(a)
            vec_obs.append(obs)
            vec_steps.append((rewards, dones, infos, venv.reset_infos))
        assert venv.estimate_times.frames == 2 * (1 + STEPS)
        assert all(info["estimator_latency"] > 0 for info in vec_reset_infos[0])
    finally:
        venv.close()
    for k in range(2):
        observations, rewards, dones, infos = _plain_run(make, SEED + k, actions[:, k], estimator_class)
        for step, obs in enumerate(observations):
            for key in obs:
                np.testing.assert_array_equal(vec_obs[step][key][k], obs[key], err_msg=f"env {k} step {step} {key}")
        for step in range(STEPS):
            v_rewards, v_dones, v_infos, v_reset_infos = vec_steps[step]
            assert v_rewards[k] == rewards[step] and v_dones[k] == dones[step]
            _same_info(infos[step], {**v_infos[k], "reset": v_reset_infos[k]})
    # the two workers' episodes differ (seeds 7 and 8), so comparing them to plain envs tells them apart
    assert not np.array_equal(vec_obs[0]["obj_pos"][0], vec_obs[0]["obj_pos"][1])


def test_ground_truth_estimators_run_in_the_workers_with_the_plain_envs_results(ycb_root):
    make = _make()
    venv = BatchedEstimateVecEnv([make], "noisy", {"sigma_t": 0.02, "seed": 3})
    try:
        assert not venv.batched and venv.estimator is None
        venv.seed(SEED)
        first = venv.reset()
        second, *_ = venv.step(np.zeros((1, 4), np.float32))
        assert venv.estimate_times.calls == 0
    finally:
        venv.close()
    env = make(make_estimator("noisy", sigma_t=0.02, seed=3))
    try:
        obs, _ = env.reset(seed=SEED)
        env.step(np.zeros(4, np.float32))
        obs2, _ = env.reset()
        for key in obs:
            np.testing.assert_array_equal(first[key][0], obs[key], err_msg=key)
            np.testing.assert_array_equal(second[key][0], obs2[key], err_msg=key)
    finally:
        env.close()


def test_bad_arguments_and_factories_raise_clear_errors(ycb_root):
    from ycb_grasp.vector import WorkerError

    assert batchable(PixelEstimator()) and not batchable(make_estimator("oracle"))
    with pytest.raises(ValueError, match="non-empty list of env factories"):
        BatchedEstimateVecEnv([], PixelEstimator())
    with pytest.raises(ValueError, match="batch must be"):
        BatchedEstimateVecEnv([_make()], PixelEstimator(), batch="some")
    with pytest.raises(ValueError, match="start_method"):
        BatchedEstimateVecEnv([_make()], PixelEstimator(), start_method="fork")
    with pytest.raises(ValueError, match="cannot serve every worker"):
        BatchedEstimateVecEnv([_make()], make_estimator("noisy"))
    with pytest.raises(ValueError, match="sets obs_mode='pose'"):
        pose_env_factory(obs_mode="state")
    with pytest.raises(WorkerError, match="with the estimator it is given"):
        BatchedEstimateVecEnv([IGNORES_ITS_ESTIMATOR], PixelEstimator())

