"""ycb_grasp.policies.episode_log: the PPO examples' per-episode training log, on a real SB3 learn()."""

import gymnasium as gym
import numpy as np
import pytest

from ycb_grasp.policies.episode_log import EpisodeLog


class OneStepEnv(gym.Env):
    """Episodes of one step; ``info["success"]`` is whether the action's sign was positive."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(2, np.float32), {}

    def step(self, action):
        success = bool(action[0] > 0)
        return np.zeros(2, np.float32), float(success), True, False, {"success": success}


def _learn(log: EpisodeLog, timesteps: int):
    from stable_baselines3 import PPO

    model = PPO("MlpPolicy", OneStepEnv(), n_steps=16, batch_size=16, n_epochs=1, seed=0, verbose=0)
    model.learn(total_timesteps=timesteps, callback=log.callback())
    return model


def test_every_finished_episode_becomes_a_row_and_the_csv_holds_them(tmp_path):
    csv = tmp_path / "progress.csv"
    log = EpisodeLog(("timestep", "success"), lambda t, info: (t, info["success"]),
                     metric=("rollout/success_rate", "success"), window=10, csv=csv)
    _learn(log, 32)
    assert [r[0] for r in log.rows] == list(range(1, 33))  # one-step episodes: one row per step
    assert log.recent_mean("success") == pytest.approx(np.mean([r[1] for r in log.rows[-10:]]))
    assert len(log.load) == 2  # sampled at each of the two rollouts' ends
    lines = csv.read_text().splitlines()
    assert lines[0] == "timestep,success" and len(lines) == 33
    assert lines[1] == f"1,{int(log.rows[0][1])}"  # booleans are written as 0 / 1


def test_a_wall_clock_limit_stops_learning_early():
    log = EpisodeLog(("timestep", "success"), lambda t, info: (t, info["success"]),
                     metric=("rollout/success_rate", "success"), max_seconds=0.0)
    model = _learn(log, 64)
    assert log.stopped_early and model.num_timesteps < 64


def test_the_metric_column_must_be_one_of_the_columns():
    with pytest.raises(ValueError, match="metric column 'placed' is not one of the columns"):
        EpisodeLog(("timestep", "success"), lambda t, info: (t,), metric=("rollout/x", "placed"))
