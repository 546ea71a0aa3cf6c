"""What the learned estimator may read, and what the shipped checkpoint achieves (rendered scenes, CPU)."""

import gymnasium as gym
import numpy as np
import pytest

import ycb_grasp  # noqa: F401  (registers the env)
from yolopose.geometry.metrics import add, add_s

SEEDS = range(1000, 1012)  # 12 scenes of 3-5 objects: 48 object instances


@pytest.fixture(scope="module")
def yolopose_env(ycb_root):
    env = gym.make("YCBGrasp-v0", obs_mode="pose", estimator="yolopose", num_objects=(3, 5))
    yield env.unwrapped
    env.close()


def _as_tuples(estimates):
    return [(e.obj_id, round(e.score, 6), np.round(e.R, 6).tolist(), np.round(e.t, 6).tolist()) for e in estimates]


def test_learned_estimates_depend_on_the_image_not_on_the_simulated_objects(yolopose_env):
    """After the image is rendered, moving every object in the simulation changes nothing: the estimator
    reads the image, K, the camera pose and the table plane (support-plane refinement on), not the state."""
    u = yolopose_env
    u.reset(seed=SEEDS[0])
    rgb, K = u.render_camera(), u.K.copy()
    before = _as_tuples(u.estimator.estimate(rgb, K))
    assert before, "the shipped checkpoint should detect objects in this scene"
    idx = u.index
    for i in u.active:  # push every spawned object 0.3 m away and turn it
        a = idx.obj_qpos[int(i)]
        u.data.qpos[a:a + 3] += [0.3, -0.2, 0.05]
        u.data.qpos[a + 3:a + 7] = [0.0, 1.0, 0.0, 0.0]
    import mujoco

    mujoco.mj_forward(u.model, u.data)
    assert not np.array_equal(u.render_camera(), rgb)  # the simulation did change
    assert _as_tuples(u.estimator.estimate(rgb, K)) == before


def test_the_shipped_checkpoint_reaches_its_stated_accuracy_on_rendered_scenes(yolopose_env):
    """Stated accuracy, on 48 object instances in 12 seeded nominal-camera scenes (measured: 47 detected,
    33 within 0.1 d, median 11 mm): >= 90 % detected, >= 55 % within ADD(-S) 0.1 d, median ADD(-S) < 20 mm."""
    u = yolopose_env
    errors, within = [], []
    for seed in SEEDS:
        u.reset(seed=seed)
        found = {e.obj_id: e for e in u.pose_estimates}
        for i in u.active:
            model = u.object_models[int(i)]
            T = u.object_pose_cam(int(i))
            e = found.get(model.obj_id)
            metric = add_s if model.spec.symmetric else add
            err = np.inf if e is None else metric(model.sample_points(500, seed=0), T[:3, :3], T[:3, 3], e.R, e.t)
            errors.append(err)
            within.append(err < 0.1 * model.diameter)
    errors = np.array(errors)
    assert len(errors) == 48
    assert np.isfinite(errors).mean() >= 0.90
    assert np.mean(within) >= 0.55
    assert np.median(errors) < 0.020
