"""ycb_grasp.policies.clear_grasp (the PPO interface of YCBClear-v0, ordering="policy") and examples/train_ppo_clear.py."""

import importlib.util
import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SMALL = (160, 120)


def _clear_env(estimator="oracle", **kwargs):
    import ycb_grasp  # noqa: F401  (registers the envs)
    from ycb_grasp.policies.clear_grasp import ClearGraspWrapper

    return ClearGraspWrapper(gym.make("YCBClear-v0", ordering="policy", estimator=estimator, camera_size=SMALL, **kwargs))


@pytest.fixture(scope="module")
def oracle_env(ycb_root):
    env = _clear_env()
    yield env
    env.close()


def _slot_action(slot: int, rest=(0.0, 0.0, 0.0, -0.6)) -> np.ndarray:
    return np.array([-1.0 + (2 * slot + 1) / 5, *rest], np.float32)  # the middle of the slot's interval


def test_spaces_pass_sb3_check_env_and_other_envs_are_refused(oracle_env, monkeypatch):
    from stable_baselines3.common.env_checker import check_env

    from ycb_grasp.policies.clear_grasp import ClearGraspWrapper, observation_size

    assert oracle_env.observation_space.shape == (observation_size(5),) == (5 * 40 + 2,)
    assert oracle_env.action_space.shape == (5,)
    check_env(oracle_env, skip_render_check=True)
    u = oracle_env.unwrapped
    for name, value, message in (("ordering", "nearest_first", "ordering='policy'"), ("obs_mode", "state", "obs_mode='pose'")):
        with monkeypatch.context() as m:
            m.setattr(u, name, value)
            with pytest.raises(ValueError, match=message):
                ClearGraspWrapper(u)

    class Other(gym.Env):  # any env that is not YCBClear-v0
        observation_space = action_space = gym.spaces.Box(-1.0, 1.0, (1,))

    with pytest.raises(ValueError, match="YCBClear-v0 env, got Other"):
        ClearGraspWrapper(Other())


def test_the_slot_action_picks_that_slots_object_around_its_estimated_centre(oracle_env):
    from ycb_grasp.control.grasp import policy_slot
    from ycb_grasp.control.grasp import GraspCommand
    from ycb_grasp.policies.clear_grasp import clear_env_action
    from ycb_grasp.policies.target_grasp import OFFSET

    env, u = oracle_env, oracle_env.unwrapped
    names = {m.obj_id: m.name for m in u.object_models}
    for slot in (3, 0):
        feats, info = env.reset(seed=5, options={"scene": 1})
        ids = [e.obj_id for e in u.pose_estimates]
        assert len(ids) == 5 and policy_slot(_slot_action(slot)[0], 5) == slot
        row = feats[slot * 40:(slot + 1) * 40]
        assert row[0] == 1.0 and row[16:37].argmax() == ids[slot] - 1
        a = _slot_action(slot, (0.5, -0.5, 0.0, -0.6))
        cmd = GraspCommand.from_action(clear_env_action(a, env.view)[:4])
        assert np.allclose([cmd.x, cmd.y], row[1:3] + OFFSET * np.array([0.5, -0.5]), atol=1e-5)
        _, _, _, _, info = env.step(a)
        assert info["picks"][-1]["object"] == names[ids[slot]]
    with pytest.raises(ValueError, match="5 values"):
        clear_env_action(np.zeros(4), env.view)


def test_observations_are_the_estimates_and_the_attempt_record_not_the_simulator(ycb_root):
    from ycb_grasp.policies.clear_grasp import clear_view

    env = _clear_env("noisy", estimator_kwargs={"sigma_t": 0.03, "sigma_r": 10.0, "miss_rate": 0.0})
    try:
        feats, info = env.reset(seed=2, options={"scene": 4})
        u = env.unwrapped
        T = u.T_world_cam
        true_ids = {u.object_models[i].obj_id: i for i in u.active}
        errors = []
        for slot, e in enumerate(u.pose_estimates):
            row = feats[slot * 40:(slot + 1) * 40]
            assert np.allclose(row[1:4], T[:3, :3] @ e.t + T[:3, 3], atol=1e-5)  # the estimate, in the table frame
            assert np.allclose(row[4:13], (T[:3, :3] @ e.R).reshape(9), atol=1e-5)
            assert row[37] == pytest.approx(e.score) and row[38] == 0.0 and row[39] == 0.0
            errors.append(np.linalg.norm(row[1:4] - u.object_pose_world(true_ids[e.obj_id])[:3, 3]))
        assert min(errors) > 1e-3  # 3 cm noise per axis: no slot holds the true position
        assert np.allclose(feats[200:], [1.0, 0.0])

        # the features read the observation and info only: the simulator's poses and the ordering's
        # default target (nearest to home by the true position) do not enter
        obs = u._last_obs
        twin = dict(obs, target_obj_id=(obs["target_obj_id"] % 21) + 1, target_slot=5)
        poses = type(u).object_pose_world
        try:
            type(u).object_pose_world = lambda self, i: (_ for _ in ()).throw(AssertionError("ground truth read"))
            again = clear_view(env, twin, info).features
        finally:
            type(u).object_pose_world = poses
        assert np.array_equal(again, feats)

        feats, _, _, _, info = env.step(_slot_action(2))  # one attempt on slot 2's object
        tried = next(m.obj_id for m in u.object_models if m.name == info["picks"][-1]["object"])
        rows = {int(np.argmax(feats[s * 40 + 16:s * 40 + 37])) + 1: feats[s * 40:(s + 1) * 40]
                for s in range(5) if feats[s * 40] == 1.0}
        if tried in rows:  # still seen (not placed and not gone): its attempt is spent
            assert rows[tried][39] == 1.0 and rows[tried][38] == float(info["picks"][-1]["placed"])
        assert feats[200] == pytest.approx(4 / 5) and feats[201] == pytest.approx(len(info["placed"]) / 5)
    finally:
        env.close()


def test_open_objects_come_first_and_a_choice_past_them_picks_the_last_open_one(oracle_env):
    from ycb_grasp.policies.clear_grasp import chosen_row, clear_env_action, clear_view
    from ycb_grasp.control.grasp import policy_slot

    env, u = oracle_env, oracle_env.unwrapped
    feats, info = env.reset(seed=5, options={"scene": 2})
    obs = u._last_obs
    names = {m.obj_id: m.name for m in u.object_models}
    ids = [int(i) for i in obs["obj_ids"][:5]]
    assert env.view.open_rows == 5 and list(env.view.env_slots) == [0, 1, 2, 3, 4]
    # as if the objects of env slots 1 and 3 were done: 1 placed, 3 out of attempts (retries 0)
    done = dict(info, placed=[names[ids[1]]], picks=[{"object": names[ids[1]]}, {"object": names[ids[3]]}])
    view = clear_view(env, obs, done)
    assert view.open_rows == 3 and list(view.env_slots) == [0, 2, 4, 1, 3]
    rows = view.features[:200].reshape(5, 40)
    assert [int(r[16:37].argmax()) + 1 for r in rows] == [ids[s] for s in (0, 2, 4, 1, 3)]
    assert rows[3, 38] == 1.0 and rows[4, 38] == 0.0 and rows[4, 39] == 1.0 and not rows[:3, 38:].any()
    for a, row in ((-0.9, 0), (0.1, 2), (0.5, 2), (0.99, 2)):  # bins 0, 2, 3, 4: past the open rows -> row 2
        assert chosen_row(a, view) == row
        action = clear_env_action(np.array([a, 0.0, 0.0, 0.0, -0.6], np.float32), view)
        assert policy_slot(action[4], 5) == view.env_slots[row]


def test_nothing_estimated_gives_no_object_features_and_wastes_the_attempt(oracle_env, monkeypatch):
    u = oracle_env.unwrapped
    monkeypatch.setattr(u.perception.estimator, "estimate", lambda rgb, K: [])  # an estimator that sees nothing
    feats, _ = oracle_env.reset(seed=0, options={"scene": 0})
    assert len(u.clear.state.objects) == 5 and not feats[:200].any()  # nothing is known about the objects
    assert np.allclose(feats[200:], [1.0, 0.0])
    feats, reward, _, _, info = oracle_env.step(_slot_action(0))
    assert reward == 0.0 and info["picks"][-1]["failure"] == "no_target"
    assert np.allclose(feats[200:], [0.8, 0.0])


@pytest.fixture(scope="module")
def train_ppo_clear():
    spec = importlib.util.spec_from_file_location("train_ppo_clear", REPO / "examples" / "train_ppo_clear.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["train_ppo_clear"] = module
    spec.loader.exec_module(module)
    return module


def test_two_step_training_writes_model_curve_and_evaluates_the_policy(ycb_root, train_ppo_clear, tmp_path):
    from ycb_grasp.tasks.clear_scenes import load_scenes, scenes_to_json

    scenes = tmp_path / "scenes.json"
    scenes.write_text(json.dumps(scenes_to_json(load_scenes()[5:6], 0, 0)))
    out = tmp_path / "run"
    results = train_ppo_clear.main(["--estimator", "oracle", "--camera-size", *map(str, SMALL), "--timesteps", "2",
                                    "--n-steps", "2", "--batch-size", "2", "--epochs", "1", "--train-scene-file",
                                    str(scenes), "--eval-scenes", "1", "--no-scripted", "--window", "2",
                                    "--out", str(out), "--no-progress"])
    assert (out / "model.zip").is_file() and (out / "learning_curve.png").read_bytes()[:4] == b"\x89PNG"
    assert (out / "progress.csv").read_text().splitlines()[0] == "timestep,placed,attempts,no_target,scene"
    assert results["training"]["timesteps"] == 2
    saved = json.loads((out / "results.json").read_text())
    s = saved["evaluation"]["ppo"]
    assert set(saved["evaluation"]) == {"ppo"} and s["scenes"] == 1 and s["objects"] == 5 and 0 <= s["placed"] <= 5
    record = json.loads((out / "eval_episodes.jsonl").read_text())
    assert record["policy"] == "ppo" and record["scene"] == 0 and record["placed"] == s["placed"]
    assert 1 <= record["attempts"] <= 5 and len(record["picks"]) == record["attempts"]


def test_summary_counts_objects_with_wilson_intervals(train_ppo_clear):
    recs = [{"placed": 5, "grasped": 5, "failures": [None] * 5, "seconds": 2.0},
            {"placed": 2, "grasped": 3, "failures": [None, "no_target", "slip", None, "no_target"], "seconds": 4.0}]
    s = train_ppo_clear.summarise(recs)
    assert (s["scenes"], s["objects"], s["placed"], s["grasped"]) == (2, 10, 7, 8)
    assert s["placed_ci95"] == [39.7, 89.2]  # Wilson 95 % of 7 / 10
    assert s["failures"] == {"no_target": 2, "slip": 1} and s["median_seconds_per_scene"] == 3.0
    with pytest.raises(SystemExit):
        train_ppo_clear.parse_args(["--eval-scenes", "21"])
