"""The grasp-mode primitive: action <-> grasp mapping, early decisions, and what they save."""

import numpy as np
import pytest

from test_env_physics import top_down_grasp
from ycb_grasp.env import YCBGraspEnv
from ycb_grasp.tasks.pick import LIFT_SUCCESS
from ycb_grasp.control.grasp import GRASP_HEIGHT, GraspCommand


def test_actions_and_grasps_map_both_ways():
    rng = np.random.default_rng(0)
    for a in rng.uniform(-1, 1, (50, 4)):
        back = GraspCommand.from_action(a).to_action()
        np.testing.assert_allclose(back, a, atol=1e-6)
    cmd = GraspCommand(0.1, -0.05, np.pi * 0.75, GRASP_HEIGHT[0])  # yaw + pi is the same jaw
    np.testing.assert_allclose(GraspCommand.from_action(cmd.to_action()).yaw, -np.pi / 4, atol=1e-6)
    with pytest.raises(ValueError, match="outside the grasp mode's range"):
        GraspCommand(0.3, 0.0, 0.0, 0.1).to_action(strict=True)
    assert GraspCommand(0.3, 0.0, 0.0, 0.1).to_action()[0] == 1.0  # clipped when not strict


def _simulated_time(env, action):
    start = env.data.time
    _, reward, terminated, _, info = env.step(action)
    return env.data.time - start, info


def test_a_grasp_on_nothing_stops_once_the_jaw_has_closed(ycb_root):
    env = YCBGraspEnv(objects=["061_foam_brick"], num_objects=1, control_mode="grasp")
    try:
        env.reset(seed=0)
        x, y, yaw, h = top_down_grasp(env)
        miss_s, miss = _simulated_time(env, env.grasp_action(x + 0.15, y, yaw, h))
        env.reset(seed=0)
        hit_s, hit = _simulated_time(env, env.grasp_action(x, y, yaw, h))
        assert not miss["success"] and hit["success"] and hit["lift"] >= LIFT_SUCCESS
        # the miss skipped lift and hold; the success ended when its 1 s hold was counted
        assert miss_s < 2.0 and miss_s < hit_s - 1.0
        assert env.gripper_state().pos[2] > env.table_height + h + LIFT_SUCCESS  # the hand was lifting
    finally:
        env.close()
