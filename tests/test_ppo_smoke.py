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


def test_ppo_learns_for_a_few_steps_and_writes_curve_model_and_results(ycb_root, train_ppo, tmp_path):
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
