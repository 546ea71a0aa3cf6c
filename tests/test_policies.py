"""Grasp planner and scripted grasp policy: geometry on synthetic boxes, end-to-end grasps, bad input."""

from dataclasses import astuple
from pathlib import Path

import numpy as np
import pytest
import trimesh

from ycb_grasp.env import YCBGraspEnv
from ycb_grasp.policies.planner import GraspPlanner, GripperGeometry, NoGraspError, PlannerConfig, point_model
from ycb_grasp.sim.objects import ObjectModel, spec
from ycb_grasp.policies.scripted import ControlSpec, ScriptedGraspPolicy, grasp_mode_action
from ycb_grasp.sim.robot import MAX_OPENING


def box_model(extents, name="004_sugar_box") -> ObjectModel:
    """A box-shaped ObjectModel (12 triangles: the planner must not rely on dense vertices)."""
    return ObjectModel(spec(name), Path(f"/synthetic/box_{'x'.join(map(str, extents))}.obj"), None, "ycb",
                       trimesh.creation.box(extents=extents))


def pose_on_table(extents, yaw=0.0, xy=(0.0, 0.0)) -> np.ndarray:
    """(4, 4) model -> world pose of a box resting on the table (z = 0) with its model z up."""
    T = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = [xy[0], xy[1], extents[2] / 2]
    return T


def test_point_model_covers_a_sparse_box_and_finds_its_centre():
    ext = (0.05, 0.09, 0.17)
    pm = point_model(box_model(ext), voxel=0.003)
    assert np.allclose(pm.com, 0.0, atol=1e-9)
    assert np.allclose(pm.points.min(0), -np.array(ext) / 2, atol=0.002)
    assert np.allclose(pm.points.max(0), np.array(ext) / 2, atol=0.002)
    assert len(pm.points) > 2000  # faces are sampled, not just the 8 corners
    # normals point outwards on the faces: e.g. the +x face
    on_px = pm.points[:, 0] > ext[0] / 2 - 1e-3
    assert np.mean(pm.normals[on_px, 0] > 0.9) > 0.8


@pytest.mark.parametrize("yaw", [0.0, 0.5])
def test_box_grasp_closes_across_its_narrow_side(yaw):
    ext = (0.05, 0.09, 0.17)
    planner = GraspPlanner()
    cands = planner.plan(pose_on_table(ext, yaw, (0.03, -0.02)), box_model(ext))
    best = cands[0]
    narrow_axis = np.array([np.cos(yaw), np.sin(yaw), 0.0])  # the model x axis in the world
    assert abs(best.width - 0.05) < 0.004
    assert abs(best.jaw_axis @ narrow_axis) > 0.99
    assert np.allclose(best.position[:2], [0.03, -0.02], atol=0.006)  # centred on the box
    g = planner.gripper
    # tall box: as deep as the palm allows (palm underside above the top + margin), pads on the box
    palm_bottom = best.position[2] + g.finger_top
    top_clear = palm_bottom - (ext[2] + planner.config.palm_margin)
    assert -1e-9 <= top_clear <= planner.config.height_step + 1e-9
    assert best.terms["alignment"] > 0.95
    for c in cands:
        assert c.opening <= g.max_opening + 1e-12
        assert c.width + 2 * planner.config.min_clearance <= c.opening + 1e-9
        assert c.position[2] >= g.min_tcp_z - 1e-12  # fingertips above the table
    assert [c.score for c in cands] == sorted((c.score for c in cands), reverse=True)


def test_flat_object_is_grasped_with_fingertips_just_above_the_table():
    ext = (0.15, 0.06, 0.012)
    best = GraspPlanner().best(pose_on_table(ext), box_model(ext))
    assert best.tcp_height == pytest.approx(GripperGeometry().min_tcp_z)
    assert abs(best.width - 0.06) < 0.004
    assert abs(best.jaw_axis[1]) > 0.99


def test_neighbour_blocks_the_narrow_side():
    ext = (0.05, 0.09, 0.10)
    target, model = pose_on_table(ext), box_model(ext)
    alone = GraspPlanner().best(target, model)
    assert abs(alone.jaw_axis[0]) > 0.99  # narrow side, along world x
    # a box 1.5 cm beside the +x face leaves no room for a finger there
    other_ext = (0.05, 0.2, 0.10)
    other = pose_on_table(other_ext, xy=(0.05 + 0.015, 0.0))
    crowded = GraspPlanner().best(target, model, [(other, box_model(other_ext, "036_wood_block"))])
    assert abs(crowded.jaw_axis[1]) > 0.99 and abs(crowded.width - 0.09) < 0.004
    assert crowded.clearance > 0.0


def test_too_wide_object_is_refused_with_its_width():
    ext = (0.20, 0.25, 0.03)
    with pytest.raises(NoGraspError, match=r"narrowest horizontal width 0\.20"):
        GraspPlanner().plan(pose_on_table(ext), box_model(ext))


def test_covered_object_is_refused_naming_what_lies_on_it():
    ext = (0.05, 0.09, 0.03)
    lid_ext = (0.16, 0.16, 0.01)
    lid = pose_on_table(lid_ext)
    lid[2, 3] = ext[2] + lid_ext[2] / 2  # resting on the target
    with pytest.raises(NoGraspError, match="036_wood_block overlap"):
        GraspPlanner().plan(pose_on_table(ext), box_model(ext), [(lid, box_model(lid_ext, "036_wood_block"))])


def test_fixed_opening_plans_for_a_fully_open_hand():
    ext = (0.05, 0.09, 0.10)
    c = GraspPlanner().best(pose_on_table(ext), box_model(ext), opening=MAX_OPENING)
    assert c.opening == pytest.approx(MAX_OPENING)
    with pytest.raises(ValueError, match="opening"):
        GraspPlanner().plan(pose_on_table(ext), box_model(ext), opening=0.5)


def test_planner_is_deterministic():
    ext = (0.05, 0.09, 0.10)
    a = GraspPlanner().plan(pose_on_table(ext, 0.3), box_model(ext))
    b = GraspPlanner().plan(pose_on_table(ext, 0.3), box_model(ext))
    assert [(c.score, *c.position) for c in a] == [(c.score, *c.position) for c in b]


def test_config_validation():
    with pytest.raises(ValueError, match="min_clearance"):
        PlannerConfig(clearance=0.005, min_clearance=0.01)


@pytest.fixture(scope="module")
def sugar_env(ycb_root):
    env = YCBGraspEnv(objects=["004_sugar_box"], num_objects=1)
    yield env
    env.close()


def test_gripper_geometry_matches_the_compiled_hand(sugar_env):
    assert np.allclose(astuple(ControlSpec.from_env(sugar_env).gripper), astuple(GripperGeometry()))


def test_policy_grasps_sugar_box_in_ee_delta_mode(sugar_env):
    env = sugar_env
    policy = ScriptedGraspPolicy(env)
    obs, _ = env.reset(seed=3)
    T = env.target_pose_cam()
    plan = policy.reset(T[:3, :3], T[:3, 3], env.models[obs["target_obj_id"]])
    assert plan.grasp.width < 0.1
    phases, info = [], {}
    for _ in range(200):
        # the policy sees the proprioception only, never the simulator's object state
        obs, _, terminated, truncated, info = env.step(policy.act({"proprio": obs["proprio"]}))
        phases.append(policy.phase)
        if terminated or truncated:
            break
    assert info["success"] and not truncated
    assert len(phases) < 100  # a few seconds of simulated time
    order = [p for i, p in enumerate(phases) if i == 0 or phases[i - 1] != p]
    assert order == ["approach", "descend", "close", "lift", "hold"]


def test_policy_grasp_mode_action_lifts_the_box(ycb_root):
    env = YCBGraspEnv(objects=["004_sugar_box"], num_objects=1, control_mode="grasp")
    try:
        obs, _ = env.reset(seed=1)
        policy = ScriptedGraspPolicy(env)
        T = env.target_pose_cam()
        policy.reset(T[:3, :3], T[:3, 3], env.models[obs["target_obj_id"]], opening=MAX_OPENING)
        a = policy.grasp_mode_action()
        assert np.allclose(a, env.grasp_action(*policy.plan.grasp.position[:2], policy.plan.grasp.yaw,
                                               policy.plan.grasp.tcp_height), atol=1e-6)
        _, reward, terminated, _, info = env.step(a)
        assert info["success"] and reward == 1.0 and terminated
    finally:
        env.close()


def test_policy_refuses_bad_poses_and_use_before_reset(sugar_env):
    policy = ScriptedGraspPolicy(sugar_env)
    sugar_env.reset(seed=0)
    model = sugar_env.models[spec("004_sugar_box").obj_id]
    with pytest.raises(RuntimeError, match="reset"):
        policy.act({"proprio": np.zeros(6, np.float32)})
    with pytest.raises(RuntimeError, match="reset"):
        policy.grasp_mode_action()
    T = sugar_env.target_pose_cam()
    with pytest.raises(ValueError, match="NaN or inf"):
        policy.reset(T[:3, :3], np.array([np.nan, 0.0, 0.8]), model)
    with pytest.raises(ValueError, match="not a rotation"):
        policy.reset(2 * T[:3, :3], T[:3, 3], model)
    with pytest.raises(ValueError, match="shape"):
        policy.reset(T[:3, :3], T[:2, 3], model)
    with pytest.raises(ValueError, match="other object 0"):
        policy.reset(T[:3, :3], T[:3, 3], model, others=[(T[:3, :3], np.full(3, np.inf), model)])
    with pytest.raises(TypeError, match="ControlSpec"):
        ScriptedGraspPolicy("env")
    with pytest.raises(ValueError, match="T_world_cam"):
        ScriptedGraspPolicy(ControlSpec()).reset(T[:3, :3], T[:3, 3], model)


def test_grasp_mode_action_rejects_unreachable_grasps():
    ext = (0.05, 0.09, 0.10)
    c = GraspPlanner().best(pose_on_table(ext, xy=(0.3, 0.0)), box_model(ext))
    with pytest.raises(ValueError, match="outside the grasp mode's range"):
        grasp_mode_action(c)


def test_a_descent_that_stalls_on_an_unseen_neighbour_tries_another_grasp():
    """The planner is shown the target alone (its neighbours 'missed'): in this seeded pile the first
    grasp's finger lands on a neighbour. Without retries the hand closes there (a collision); with them
    it rises and succeeds with another planned grasp."""
    from ycb_grasp.policies.api import ScriptedPolicy, make_policy
    from ycb_grasp.tools.episodes import Episode, EpisodeConfig, EpisodeRunner, EstimatorSpec

    class NeighboursMissed(ScriptedPolicy):
        def reset(self, env, obs):
            p = env.unwrapped.perception
            p.estimates = [p.target_estimate]
            super().reset(env, obs)

    objects = ("003_cracker_box", "005_tomato_soup_can", "006_mustard_bottle", "010_potted_meat_can", "011_banana",
               "004_sugar_box", "025_mug", "035_power_drill", "021_bleach_cleanser", "036_wood_block")
    runner = EpisodeRunner(EpisodeConfig(objects=objects, scenario="clutter"), EstimatorSpec("oracle"))
    outcomes = []
    try:
        for retries in (0, 2):
            runner.policy = NeighboursMissed(retries=retries)
            rec = runner.run(Episode(23, 23, objects[23 % len(objects)]))
            outcomes.append((rec["success"], rec["failure"], len(runner.policy._policy.tried)))
    finally:
        runner.close()
    assert outcomes == [(False, "collision", 1), (True, None, 1)]
    assert ScriptedPolicy.run_label({"retries": 2}) == "scripted" and ScriptedPolicy.run_label({"retries": 0}) == "scripted-retries0"
    assert ScriptedPolicy.run_label({"second_look": True, "fusion": "best", "retries": 1}) == "second_look-best-retries1"
    with pytest.raises(ValueError, match="retries must be an int >= 0"):
        make_policy("scripted", retries=-1)
