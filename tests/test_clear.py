"""YCBClear-v0: the stored scene set, orderings, pick-and-place attempts, and its evaluation."""

from __future__ import annotations

import json
from collections import Counter

import gymnasium as gym
import numpy as np
import pytest

import ycb_grasp  # noqa: F401  (registers the envs)
from ycb_grasp.sim.objects import NAMES
from ycb_grasp.tasks.clear_scenes import N_SCENES, load_scenes, select_diverse


def test_the_stored_scene_set_is_twenty_diverse_five_object_scenes():
    scenes = load_scenes()
    assert len(scenes) == N_SCENES and [s.index for s in scenes] == list(range(N_SCENES))
    uses = Counter(n for s in scenes for n in s.names)
    assert all(len(set(s.names)) == 5 for s in scenes)
    assert set(uses) == set(NAMES) and max(uses.values()) - min(uses.values()) <= 2
    assert len({tuple(sorted(s.names)) for s in scenes}) == N_SCENES


def test_greedy_selection_balances_objects_then_spreads_sets():
    cands = [["a", "b"], ["a", "b"], ["c", "d"], ["a", "c"], ["b", "d"]]
    chosen = select_diverse(cands, 2)
    assert chosen == [0, 2]  # the second covers two unused objects
    with pytest.raises(ValueError, match="cannot choose 6"):
        select_diverse(cands, 6)


@pytest.fixture(scope="module")
def clear_env():
    env = gym.make("YCBClear-v0", estimator="oracle")
    yield env
    env.close()


def _play(env, policy, seed, scene):
    from ycb_grasp.policies.api import PolicyFailure

    obs, info = env.reset(seed=seed, options={"scene": scene})
    u, done, order = env.unwrapped, False, []
    while not done:
        order.append(u.object_models[u.target_index].name)
        try:
            policy.reset(env, obs)
        except PolicyFailure as err:
            obs, _, term, trunc, info = u.skip(err.kind, err.detail)
        else:
            obs, r, term, trunc, info = env.step(policy.act(obs))
        done = term or trunc
    return order, info


def test_oracle_clears_a_scene_nearest_first_with_re_estimation(clear_env):
    from ycb_grasp.policies.api import make_policy

    u = clear_env.unwrapped
    obs, _ = clear_env.reset(seed=0, options={"scene": 0})
    scene = u.scene_set[0]
    for o in scene.objects:  # the stored layout is what the env shows (it was recorded at rest)
        i = u.index.object_names.index(o.name)
        assert np.linalg.norm(u.object_pose_world(i)[:3, 3] - np.array(o.pos)) < 0.003
    home = np.array(u.workspace.home[:2])
    dists = {u.object_models[i].name: np.linalg.norm(u.object_pose_world(i)[:2, 3] - home) for i in u.active}
    order, info = _play(clear_env, make_policy("scripted"), 0, 0)
    assert order[0] == min(dists, key=dists.get)
    assert info["cleared"] == 1.0 and len(info["picks"]) == 5 and all(p["placed"] for p in info["picks"])
    assert len(u.active) == 0 and sorted(info["placed"]) == sorted(scene.names)
    assert all(u.clear.zone.contains(u.object_pose_world(i)[:2, 3]) for i in u.clear.state.placed)
    assert all(p["detected"] and p["add"] == 0.0 for p in info["picks"])


def test_random_ordering_is_seeded_and_the_attempt_budget_ends_the_episode():
    env = gym.make("YCBClear-v0", estimator="oracle", ordering="random", retries=1)
    try:
        u = env.unwrapped
        orders = []
        for seed in (1, 1, 2):
            env.reset(seed=seed, options={"scene": 3})
            orders.append(list(u.clear.state.order))
        assert orders[0] == orders[1] and orders[0] != orders[2]
        env.reset(seed=1, options={"scene": 3})
        steps, done = 0, False
        while not done:
            *_, term, trunc, info = u.skip("missed")
            steps, done = steps + 1, term or trunc
        assert steps == 10 and info["cleared"] == 0.0 and all(p["failure"] == "missed" for p in info["picks"])
    finally:
        env.close()


def test_policy_ordering_chooses_by_slot():
    env = gym.make("YCBClear-v0", obs_mode="state", ordering="policy")
    try:
        obs, _ = env.reset(seed=0, options={"scene": 1})
        u = env.unwrapped
        assert env.action_space.shape == (5,)
        expected = u.object_models[u.active[4]].name  # slot 4 of the 5 objects, sorted by obj_id
        *_, info = env.step(np.array([0, 0, 0, 0, 1.0], np.float32))
        assert info["picks"][-1]["object"] == expected
        *_, info = env.step(np.array([0, 0, 0, 0, 1.0], np.float32))  # that object is placed or out of attempts
        assert info["picks"][-1]["failure"] == "no_target" and info["picks"][-1]["object"] is None
        assert sum(u.clear.state.attempts.values()) == 1  # a wasted attempt charges no object
        with pytest.raises(ValueError, match="shape"):
            env.step(np.zeros(4, np.float32))
    finally:
        env.close()
    with pytest.raises(ValueError, match="ordering="):
        gym.make("YCBClear-v0", ordering="far_first")
    with pytest.raises(ValueError, match="fixes 'objects'"):
        gym.make("YCBClear-v0", objects=["mug"])


def test_evaluate_clear_writes_scene_records_and_the_scenereplica_table(tmp_path):
    from ycb_grasp.cli import main

    args = ["evaluate", "--scenario", "clear", "--estimator", "noisy", "--noise-t", "0.005", "--scenes", "1",
            "--ordering", "nearest_first", "random", "--out", str(tmp_path), "--no-progress"]
    assert main(args) == 0
    run = tmp_path / "clear" / "noisy_t5mm_r5deg_m0"
    records = [json.loads(line) for line in (run / "episodes.jsonl").read_text().splitlines()]
    assert [(r["scene"], r["ordering"]) for r in records] == [(0, "nearest_first"), (0, "random")]
    for r in records:
        assert r["num_objects"] == 5 and 1 <= len(r["picks"]) <= 5 and r["placed"] <= r["grasped"] <= 5
        assert r["cleared"] == r["placed"] / 5 and all({"object", "add", "latency_s", "failure"} <= set(p) for p in r["picks"])
    table = json.loads((run / "clear_table.json").read_text())
    assert table["totals"]["nearest_first"]["objects"] == 5 and (run / "clear_table.png").is_file()
    assert "PoseRBPF" in (run / "clear_table.md").read_text()
    assert main(args + ["--resume"]) == 0  # nothing left to run
    assert len((run / "episodes.jsonl").read_text().splitlines()) == 2
    assert main(["evaluate", "--scenario", "clear", "--objects", "mug", "--out", str(tmp_path / "x")]) == 2


def test_the_stored_set_is_what_the_documented_procedure_builds():
    from ycb_grasp.tasks.clear_scenes import GENERATION_SEED, N_CANDIDATES, SCENES_FILE, generate_scenes, scenes_to_json
    from importlib import resources

    stored = json.loads(resources.files("ycb_grasp.assets").joinpath(SCENES_FILE).read_text())
    built = scenes_to_json(generate_scenes(progress=False), GENERATION_SEED, N_CANDIDATES)
    assert {k: v for k, v in built.items() if k != "scenes"} == {k: v for k, v in stored.items() if k != "scenes"}
    assert len(built["scenes"]) == len(stored["scenes"])
    for new, old in zip(built["scenes"], stored["scenes"]):  # the same scenes: objects, order and resting poses
        assert {k: v for k, v in new.items() if k != "objects"} == {k: v for k, v in old.items() if k != "objects"}
        assert [o["name"] for o in new["objects"]] == [o["name"] for o in old["objects"]]
        for a, b in zip(new["objects"], old["objects"]):  # settled by physics: CPUs differ in the last digits
            assert np.abs(np.subtract(a["pos"], b["pos"])).max() < 1e-3, (a, b)  # metres
            assert 2 * np.arccos(min(1.0, abs(float(np.dot(a["quat"], b["quat"]))))) < 0.01, (a, b)  # radians
