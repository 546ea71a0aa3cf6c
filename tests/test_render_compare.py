"""Render-and-compare refinement: its rendering is the camera's, it pulls a perturbed pose back in the
fixed camera's and in the wrist camera's images, it renders the nominal look, refuses a K that is not the
image's, and the estimator option refines the target only, in every camera's image."""

import gymnasium as gym
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import ycb_grasp
from ycb_grasp.estimators import Estimate, OracleEstimator, make_estimator
from ycb_grasp.estimators.render_compare import RenderCompareRefiner, Window
from ycb_grasp.estimators.support_plane import refine_on_plane
from ycb_grasp.sim.randomization import ViewShift
from ycb_grasp.sim.sensor import ImageCorruption

OBJECTS = ["003_cracker_box", "005_tomato_soup_can", "006_mustard_bottle"]


def scene(**kwargs):
    env = gym.make(ycb_grasp.ENV_ID, objects=OBJECTS, num_objects=3, obs_mode="state", **kwargs)
    env.reset(seed=4)
    oracle = OracleEstimator()
    oracle.bind(env)
    return env, oracle.ground_truth()


def add_m(model, a: Estimate, b: Estimate) -> float:
    p = model.sample_points(500, seed=0)
    return float(np.linalg.norm((p @ a.R.T + a.t) - (p @ b.R.T + b.t), axis=1).mean())


def test_the_refiner_renders_the_camera_image_and_pulls_a_perturbed_pose_back(ycb_root):
    env, truth = scene()
    try:
        u = env.unwrapped
        refiner = RenderCompareRefiner.from_env(env)
        rgb = u.render_camera()
        drawn = refiner.render(truth, u.T_world_cam)
        assert np.abs(drawn.astype(int) - rgb).mean() < 0.5  # the same scene, the same renderer
        # a window around a box renders those pixels of the image: at full scale up to rounding, nearly when shrunk
        small, large = Window.around((slice(100, 220), slice(300, 400)), 160), Window.around((slice(50, 400),
                                                                                            slice(100, 500)), 160)
        assert small.scale == 1.0 and small.box == (slice(20, 140), slice(30, 130)) and large.scale == 0.4
        exact = refiner.render(truth, u.T_world_cam, small).astype(float) - small.sample(drawn)
        assert np.abs(exact).max() <= 1.0 and np.mean(exact != 0) < 1e-3  # up to the rasteriser's rounding
        shrunk = refiner.render(truth, u.T_world_cam, large).astype(float) - large.sample(drawn)
        assert np.abs(shrunk[large.box]).mean() < 4.0
        target = next(e for e in truth if e.obj_id == u.target_obj_id)
        model = next(m for m in u.object_models if m.obj_id == target.obj_id)
        others = [e for e in truth if e is not target]
        # a candidate drawn alone into the drawing of the others (the refinement's rendering) is the drawing of all
        hulls = {m.obj_id: m.hull_vertices for m in u.object_models}
        boxes = [refiner._box(hulls[e.obj_id], e, u.K, rgb.shape[1::-1]) for e in truth]  # the whole scene
        window = Window.around((slice(min(b[0].start for b in boxes), max(b[0].stop for b in boxes)),
                                slice(min(b[1].start for b in boxes), max(b[1].stop for b in boxes))), 160)
        table = refiner._window_layer([], u.T_world_cam, window, u.K)
        hidden = 0  # pixels of a drawn object that an other object hides
        for e in truth:
            backdrop = refiner._window_layer([o for o in truth if o is not e], u.T_world_cam, window, u.K)
            assert np.array_equal(refiner._drawn_over(backdrop, e, u.T_world_cam, window, u.K),
                                  refiner.render(truth, u.T_world_cam, window, u.K))
            alone = refiner._window_layer([e], u.T_world_cam, window, u.K)
            hidden += int(np.sum((alone[1] > table[1]) & (backdrop[1] > alone[1])))
        assert hidden > 100  # the composite respects occlusion (the mustard bottle stands behind the cracker box)
        # the truth is where the comparison is lowest: nothing moves it
        kept = refiner.refine(rgb, u.K, truth, target, model.hull_vertices, u.T_world_cam)
        assert np.array_equal(kept.estimate.R, target.R) and np.array_equal(kept.estimate.t, target.t)
        # a pose off by 7 deg and 9 mm, put onto the table as the estimator's support plane would
        R_off = Rotation.from_rotvec(np.deg2rad(7) * np.array([0.6, 0, 0.8])).as_matrix() @ target.R
        plane = (u.table_height, 0.04)
        t_off = refine_on_plane(R_off, target.t + np.array([0.007, -0.005, 0.0]), model.hull_vertices, u.T_world_cam,
                                *plane)
        off = Estimate(target.obj_id, target.score, R_off, t_off)
        result = refiner.refine(rgb, u.K, others + [off], off, model.hull_vertices, u.T_world_cam, plane)
        assert result.cost_after < 0.5 * result.cost_before and result.renders > 10
        assert add_m(model, result.estimate, target) < 0.4 * add_m(model, off, target)
        assert result.estimate.obj_id == off.obj_id and result.estimate.score == off.score
        with pytest.raises(ValueError, match="not the intrinsics of a 160x120 image"):
            refiner.refine(rgb[::4, ::4], u.K, truth, target, model.hull_vertices, u.T_world_cam)
        refiner.close()
    finally:
        env.close()


def test_the_refiner_pulls_a_perturbed_pose_back_in_a_wrist_look(ycb_root):
    """The wrist camera above the target, the hand open (as at the second look): the same refiner, given the wrist
    image, its K and its pose, renders what the wrist camera sees and moves a pose off by 7 degrees and 7 mm most
    of the way back."""
    env, _ = scene(wrist_camera=True, control_mode="grasp")
    try:
        u = env.unwrapped
        oracle = OracleEstimator()
        oracle.bind(env)
        target_world = u.object_pose_world(u.task.target_index)
        assert u.move_hand_to(target_world[:3, 3] + np.array([0.0, 0.0, 0.20]), 0.3) is None
        T_world_wrist = u.T_world_wrist
        with oracle.view(T_world_wrist):
            truth = oracle.ground_truth()
        rgb, K = u.render_wrist(), u.K_wrist
        assert not np.allclose(K, u.K)
        refiner = RenderCompareRefiner.from_env(env)
        target = next(e for e in truth if e.obj_id == u.target_obj_id)
        model = next(m for m in u.object_models if m.obj_id == target.obj_id)
        R_off = Rotation.from_rotvec(np.deg2rad(7) * np.array([0.6, 0, 0.8])).as_matrix() @ target.R
        off = Estimate(target.obj_id, target.score, R_off, target.t + np.array([0.007, 0.0, 0.0]))
        others = [e for e in truth if e is not target]
        window = Window.around(refiner._box(model.hull_vertices, target, K, (rgb.shape[1], rgb.shape[0])), 160)
        drawn = refiner.render(truth, T_world_wrist, window, K).astype(float)
        assert np.abs(drawn - window.sample(rgb))[window.box].mean() < 2.0  # the wrist camera's view, the fingers aside
        result = refiner.refine(rgb, K, others + [off], off, model.hull_vertices, T_world_wrist)
        assert result.cost_after < 0.5 * result.cost_before
        assert add_m(model, result.estimate, target) < 0.4 * add_m(model, off, target)
        refiner.close()
    finally:
        env.close()


def test_the_refiner_renders_the_nominal_look_whatever_the_episodes_lights(ycb_root):
    env, _ = scene(domain_randomization="lighting")
    try:
        world = env.unwrapped.world
        refiner = RenderCompareRefiner.from_env(env)
        assert not np.allclose(world.model.light_diffuse, world.look.light_diffuse)  # this episode's lights
        assert np.allclose(refiner.model.light_diffuse, world.look.light_diffuse)
        assert np.allclose(refiner.model.light_pos, world.look.light_pos)
    finally:
        env.close()


def test_the_refiner_renders_from_the_calibrated_camera_pose_after_the_camera_moved(ycb_root):
    """The shift scenario's moved camera (nominal lights, clean images): the rendering of the truth from the env's
    ``T_world_cam`` is the camera's image, pixel for pixel, also when the camera moves between renderings."""
    clean = ImageCorruption(blur_px=None, white_balance=None, noise_sigma=None, jpeg_quality=None)
    env, truth = scene(scenario="shift", image_corruption=clean,
                       view_shift=ViewShift(light_scale=((1.0, 1.0),), light_offset=(0.0, 0.0)))
    try:
        u = env.unwrapped
        assert not np.allclose(u.T_world_cam, u.world.nominal_T_world_cam, atol=1e-3)
        refiner = RenderCompareRefiner.from_env(env)
        assert np.array_equal(refiner.render(truth, u.T_world_cam), u.render_camera())
        env.reset(seed=5)  # another episode, another camera pose: the same refiner follows it
        oracle = OracleEstimator()
        oracle.bind(env)
        assert np.array_equal(refiner.render(oracle.ground_truth(), u.T_world_cam), u.render_camera())
    finally:
        env.close()


def perturbed_truth(oracle: OracleEstimator, perturbed):
    """A stand-in for the network's ``predict``: the truth, with the poses of the obj_ids ``perturbed(obj_id)``
    picks turned by 7 degrees and moved by 9 mm."""
    from yolopose.models.inference import Detection

    rotate = Rotation.from_rotvec(np.deg2rad(7) * np.array([0.6, 0.0, 0.8])).as_matrix()

    def predict(model, images, Ks, score_threshold, precision, classes=None):
        out = []
        for e in oracle.ground_truth():
            R, t = e.R, e.t
            if perturbed(e.obj_id):
                R, t = rotate @ R, t + np.array([0.007, -0.005, 0.0])
            out.append(Detection(e.obj_id, None, 0.9, np.zeros(4), R, t, np.zeros((32, 2))))
        return [out for _ in images]

    return predict


def refining_env(monkeypatch):
    """A ``yolopose --refine`` env whose network gives the truth with the target's pose perturbed
    (:func:`perturbed_truth`), reset at seed 4: (env, its bound oracle, the stand-in ``predict``)."""
    from yolopose.models import inference

    env = gym.make(ycb_grasp.ENV_ID, objects=OBJECTS, num_objects=3, obs_mode="pose", estimator="yolopose",
                   estimator_kwargs={"refine": True})
    oracle = OracleEstimator()
    oracle.bind(env)
    fake_predict = perturbed_truth(oracle, lambda obj_id: obj_id == env.unwrapped.target_obj_id)
    monkeypatch.setattr(inference, "predict", fake_predict)
    env.reset(seed=4)
    return env, oracle, fake_predict


def test_a_hypothesis_that_matches_the_image_better_replaces_the_networks_estimate(ycb_root, monkeypatch):
    """The network's target pose off by 7 degrees and 9 mm: a hypothesis at the truth (an earlier view's estimate)
    wins, refined in the image, with the network's score; one 8 cm off loses to the network's refined pose."""
    env, oracle, _ = refining_env(monkeypatch)
    try:
        u = env.unwrapped
        target = u.target_obj_id
        truth = {e.obj_id: e for e in oracle.ground_truth()}[target]
        model = next(m for m in u.object_models if m.obj_id == target)
        T_truth = u.object_pose_world(u.task.target_index)
        rgb = u.render_camera()
        alone = next(e for e in u.estimator.estimate(rgb, u.K) if e.obj_id == target)
        rounded = T_truth.copy()
        rounded[:3, :3] *= 1 + 3e-6  # off orthonormal as a float32 network's rotations are: rigid enough
        with u.estimator.hypotheses({target: rounded}):
            matched = next(e for e in u.estimator.estimate(rgb, u.K) if e.obj_id == target)
        assert add_m(model, matched, truth) < 1e-3 < add_m(model, alone, truth) and matched.score == 0.9
        T_far = T_truth.copy()
        T_far[:3, 3] += [0.08, 0.0, 0.0]
        with u.estimator.hypotheses({target: T_far}):
            kept = next(e for e in u.estimator.estimate(rgb, u.K) if e.obj_id == target)
        assert np.array_equal(kept.R, alone.R) and np.array_equal(kept.t, alone.t)
        assert u.estimator.hypotheses_world is None  # the block's hypotheses end with it
        with pytest.raises(ValueError, match="hypothesis of obj_id 3 .* rigid transform"):
            with u.estimator.hypotheses({3: np.diag([1.0, 1.0, 2.0, 1.0])}):
                pass
    finally:
        env.close()


def test_the_estimator_option_refines_the_targets_estimate_only(ycb_root, monkeypatch):
    """The network's output replaced by the truth with the target's pose perturbed: ``refine=True`` moves
    the target's estimate towards the truth and leaves the others; a look under another camera's view is refined
    in that camera's frame."""
    from yolopose.models import inference
    from yolopose.models.inference import Detection
    from ycb_grasp.estimators.learned import YOLOPoseEstimator
    from ycb_grasp.vector import batchable

    env, oracle, fake_predict = refining_env(monkeypatch)
    try:
        u = env.unwrapped
        truth = {e.obj_id: e for e in oracle.ground_truth()}
        est = {e.obj_id: e for e in u.pose_estimates}
        model = next(m for m in u.object_models if m.obj_id == u.target_obj_id)
        raw = fake_predict(None, [None], None, 0, None)[0]
        start = next(d for d in raw if d.obj_id == u.target_obj_id)
        start = Estimate(start.obj_id, start.score, start.R, start.t)
        target = u.target_obj_id
        assert add_m(model, est[target], truth[target]) < 0.5 * add_m(model, start, truth[target])
        for obj_id, e in est.items():
            if obj_id != target:  # as given, up to the support plane's micrometres
                assert np.array_equal(e.R, truth[obj_id].R) and np.allclose(e.t, truth[obj_id].t, atol=2e-5)
        with u.estimator.view(u.T_world_cam):  # a look under a view (here: the fixed camera's pose) is refined too
            looked = {e.obj_id: e for e in u.estimator.estimate(u.render_camera(), u.K)}
        assert add_m(model, looked[target], truth[target]) < 0.5 * add_m(model, start, truth[target])
    finally:
        env.close()
    assert YOLOPoseEstimator.run_label({"refine": True}) == "yolopose-refine"
    assert u.estimator.compares_hypotheses and not make_estimator("yolopose").compares_hypotheses
    assert not batchable(u.estimator) and u.estimator.renders_scene  # a vector env builds one per worker
    unbound = make_estimator("yolopose", refine=True, support_plane=False)
    with pytest.raises(ValueError, match="need the episode's target"):
        unbound.estimate(np.zeros((48, 64, 3), np.uint8), np.array([[50.0, 0, 32], [0, 50, 24], [0, 0, 1]]))
    with unbound.target(3), pytest.raises(ValueError, match="bind\\(env\\) first"):
        monkeypatch.setattr(inference, "predict", lambda *a, **k: [[Detection(3, None, 0.9, np.zeros(4), np.eye(3),
                                                                               np.array([0, 0, 0.8]), np.zeros((32, 2)))]])
        unbound.estimate(np.zeros((48, 64, 3), np.uint8), np.array([[50.0, 0, 32], [0, 50, 24], [0, 0, 1]]))

