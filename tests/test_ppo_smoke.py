"""examples/train_ppo.py: the target-centric wrapper and a short PPO learn() on estimated poses."""

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def train_ppo():
    spec = importlib.util.spec_from_file_location("train_ppo", REPO / "examples" / "train_ppo.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["train_ppo"] = module
    spec.loader.exec_module(module)
    return module


def test_wrapper_features_are_the_estimate_in_the_table_frame(ycb_root, train_ppo):
    args = train_ppo.parse_args(["--estimator", "oracle", "--objects", "061_foam_brick", "--camera-size", "160", "120"])
    env = train_ppo.make_env("oracle", args)
    try:
        obs, _ = env.reset(seed=3)
        u = env.unwrapped
        assert env.observation_space.contains(obs) and obs.shape == (37,)
        T = u.object_pose_world(u.target_index)
        assert obs[0] == 1.0
        assert np.allclose(obs[1:4], T[:3, 3], atol=1e-5) and np.allclose(obs[4:13], T[:3, :3].reshape(9), atol=1e-5)
        assert np.allclose(obs[13:16], u.object_models[u.target_index].extents)
        assert obs[16:].argmax() == 21 - 1 and obs[16:].sum() == 1.0
    finally:
        env.close()
    args = train_ppo.parse_args(["--estimator", "noisy", "--miss", "1", "--objects", "061_foam_brick",
                                 "--camera-size", "160", "120"])
    env = train_ppo.make_env("noisy", args)
    try:
        obs, _ = env.reset(seed=3)
        assert not obs[:16].any() and obs[16 + 20] == 1.0  # missed: only the target's identity is known
    finally:
        env.close()


def test_ppo_runs_16_timesteps_and_writes_its_curve_model_results_and_a_closed_loop_run(ycb_root, train_ppo, tmp_path):
    results = train_ppo.main(["--estimator", "noisy", "--objects", "061_foam_brick", "004_sugar_box",
                              "--camera-size", "160", "120", "--timesteps", "16", "--n-steps", "8",
                              "--batch-size", "8", "--epochs", "2", "--eval-episodes", "2", "--window", "4",
                              "--out", str(tmp_path), "--no-progress"])
    rows = (tmp_path / "noisy" / "progress.csv").read_text().splitlines()
    assert rows[0] == "timestep,success" and len(rows) == 1 + 16  # one grasp attempt per episode
    assert (tmp_path / "noisy" / "model.zip").is_file()
    assert (tmp_path / "learning_curve.png").read_bytes()[:4] == b"\x89PNG"
    saved = json.loads((tmp_path / "results.json").read_text())
    cell = saved["evaluation"]["trained on noisy"]["evaluated on noisy"]
    assert cell == results["evaluation"]["trained on noisy"]["evaluated on noisy"] and cell["episodes"] == 2
    assert "| trained on noisy |" in (tmp_path / "results.md").read_text()
    # the saved model is scored in the closed loop by --policy sb3, on the scripted policy's episodes
    from ycb_grasp.cli import main as cli_main

    out = tmp_path / "loop"
    common = ["evaluate", "--estimator", "noisy", "--objects", "061_foam_brick", "004_sugar_box", "--num-objects", "1", "1",
              "--camera-size", "160", "120", "--control-mode", "grasp", "--episodes", "3", "--out", str(out), "--no-progress"]
    assert cli_main([*common, "--policy", "sb3", "--policy-arg", f"path={tmp_path / 'noisy' / 'model.zip'}"]) == 0
    assert cli_main(common) == 0
    learned = [json.loads(x) for x in (out / "noisy_t10mm_r5deg_m0+sb3-model" / "episodes.jsonl").read_text().splitlines()]
    scripted = [json.loads(x) for x in (out / "noisy_t10mm_r5deg_m0" / "episodes.jsonl").read_text().splitlines()]
    assert [(r["object"], r["seed"], r["add"]) for r in learned] == [(r["object"], r["seed"], r["add"]) for r in scripted]
    assert json.loads((out / "noisy_t10mm_r5deg_m0+sb3-model" / "run.json").read_text())["policy"]["name"] == "sb3"


def test_the_sb3_policy_acts_as_the_training_wrapper_did(ycb_root, train_ppo, tmp_path):
    """Same features in, same grasp out: the in-loop policy is the wrapper the model was trained through."""
    from stable_baselines3 import PPO

    from ycb_grasp.policies.api import SB3GraspPolicy, make_policy

    args = train_ppo.parse_args(["--estimator", "oracle", "--objects", "061_foam_brick", "--camera-size", "160", "120"])
    env = train_ppo.make_env("oracle", args)
    try:
        model = PPO("MlpPolicy", env, n_steps=8, batch_size=8, seed=0)
        model.save(tmp_path / "m.zip")
        policy = make_policy("sb3", path=str(tmp_path / "m.zip"))
        assert isinstance(policy, SB3GraspPolicy)
        features, _ = env.reset(seed=5)
        base = env.unwrapped
        obs = base._last_obs
        policy.reset(env, obs)
        wrapped_action, _ = model.predict(features, deterministic=True)
        from ycb_grasp.policies.target_grasp import env_action, target_features

        _, centre = target_features(env, obs)
        assert np.allclose(policy.act(obs), env_action(wrapped_action, centre))
    finally:
        env.close()
    with pytest.raises(FileNotFoundError, match="examples/train_ppo.py"):
        make_policy("sb3", path=str(tmp_path / "none.zip"))
    with pytest.raises(ValueError, match="unknown policy 'nope'"):
        make_policy("nope")
