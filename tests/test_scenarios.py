"""Scenarios (pick, clutter, shift), piled layouts, the camera sensor's corruptions and failure causes."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import ycb_grasp  # noqa: F401  (registers the env)
from ycb_grasp.sim.randomization import DR_CAMERA_POS, DR_LIGHT_SCALE, ViewShift
from ycb_grasp.sim.sensor import CorruptedCamera, ImageCorruption, motion_kernel
from ycb_grasp.sim.spawn import CELL, SpawnArea, sample_pile
from ycb_grasp.tasks.outcome import FAILURES, ContactLog
from ycb_grasp.tasks.scenarios import REGISTRY, Scenario, make_scenario, scenario_names

OBJECTS = ["003_cracker_box", "005_tomato_soup_can", "006_mustard_bottle", "010_potted_meat_can", "011_banana",
           "019_pitcher_base", "024_bowl", "025_mug", "035_power_drill", "037_scissors", "061_foam_brick"]


def make(**kwargs):
    return gym.make("YCBGrasp-v0", objects=OBJECTS, **kwargs)


def test_builtin_scenarios_are_registered_and_unknown_names_are_refused():
    assert scenario_names()[:3] == ["pick", "clutter", "shift"]
    assert make_scenario(None).name == "pick"
    with pytest.raises(ValueError, match="unknown scenario 'nope'.*installed: \\['pick', 'clutter', 'shift'"):
        make_scenario("nope")
    with pytest.raises(TypeError, match="calls itself"):
        REGISTRY._check("mine", Scenario("other", "x"))


def test_pick_scenario_is_the_default_task():
    a, b = make(obs_mode="state"), make(obs_mode="state", scenario="pick")
    try:
        for seed in (0, 1):
            oa, _ = a.reset(seed=seed)
            ob, _ = b.reset(seed=seed)
            for key in oa:
                np.testing.assert_array_equal(oa[key], ob[key])
        assert a.unwrapped.num_slots == 5 and a.unwrapped.scenario == "pick"
    finally:
        a.close()
        b.close()


def test_clutter_piles_objects_around_a_free_target_and_grows_the_slots():
    env = make(obs_mode="state", control_mode="grasp", scenario="clutter", flat_slots=True)
    try:
        u = env.unwrapped
        assert u.num_objects == (6, 10) and u.num_slots == 10
        assert env.observation_space["obj_ids"].shape == (10,) and env.observation_space["obj_rot"].shape == (90,)
        for seed in (0, 1, 2):
            obs, _ = env.reset(seed=seed)
            assert 6 <= len(u.active) <= 10 and obs["obj_mask"].sum() == len(u.active)
            assert env.observation_space.contains(obs)
            # the target rests on the table: its lowest point is at the table, nothing lies on it
            T = u.object_pose_world(u.target_index)
            lowest = (u.object_models[u.target_index].vertices @ T[:3, :3].T + T[:3, 3])[:, 2].min()
            assert lowest < u.table_height + 0.004
            assert u.target_visible_fraction() > 0.0
        from stable_baselines3.common.env_checker import check_env

        check_env(env.unwrapped, warn=True)
    finally:
        env.close()


def test_scenario_presets_yield_to_explicit_keyword_arguments():
    env = make(obs_mode="state", scenario="clutter", num_objects=(6, 6))
    try:
        env.reset(seed=0)
        assert env.unwrapped.num_objects == (6, 6) and len(env.unwrapped.active) == 6
    finally:
        env.close()
    with pytest.raises(ValueError, match="1 <= lo <= hi <= 10"):
        make(obs_mode="state", num_objects=(6, 11))


def test_shift_moves_the_camera_and_lights_beyond_randomisation_and_corrupts_the_image():
    pick, shift = make(obs_mode="rgb"), make(obs_mode="rgb", scenario="shift")
    try:
        for seed in (0, 1, 2):
            op, _ = pick.reset(seed=seed)
            os_, _ = shift.reset(seed=seed)
            u = shift.unwrapped
            assert sorted(u.active) == sorted(pick.unwrapped.active)  # the same scene ...
            moved = np.linalg.norm(u.T_world_cam[:3, 3] - u.nominal_T_world_cam[:3, 3])
            assert 0.015 - 1e-6 <= moved <= 0.03 + 1e-6 and moved > np.sqrt(3) * DR_CAMERA_POS * 0.8
            scale = u.model.light_diffuse[:, 0] / u.world.look.light_diffuse[:, 0]
            assert np.all((scale < DR_LIGHT_SCALE[0]) | (scale > DR_LIGHT_SCALE[1]))
            assert np.abs(op["image"].astype(int) - os_["image"].astype(int)).mean() > 5  # ... seen otherwise
        first, _ = shift.reset(seed=5)
        again, _ = shift.reset(seed=5)
        np.testing.assert_array_equal(first["image"], again["image"])  # seeded
    finally:
        pick.close()
        shift.close()


def test_corruptions_are_seeded_and_validated():
    rgb = np.random.default_rng(0).integers(0, 256, (60, 80, 3), dtype=np.uint8)
    a, b = CorruptedCamera(ImageCorruption()), CorruptedCamera(ImageCorruption())
    assert a.reset(np.random.default_rng(3)) == b.reset(np.random.default_rng(3))
    np.testing.assert_array_equal(a(rgb), b(rgb))
    off = CorruptedCamera(ImageCorruption(None, None, None, None))
    off.reset(np.random.default_rng(0))
    np.testing.assert_array_equal(off(rgb), rgb)
    wb = CorruptedCamera(ImageCorruption(None, (1.2, 1.2), None, None))
    wb.reset(np.random.default_rng(0))
    np.testing.assert_allclose(wb(np.full((4, 4, 3), 100, np.uint8))[0, 0], [120, 100, 120])
    k = motion_kernel(7, 0.4)
    assert k.shape == (7, 7) and np.isclose(k.sum(), 1.0)
    with pytest.raises(ValueError, match="jpeg_quality"):
        ImageCorruption(jpeg_quality=(50, 120))
    with pytest.raises(ValueError, match="camera_offset"):
        ViewShift(camera_offset=(0.03, 0.01))
    with pytest.raises(RuntimeError, match="reset"):
        CorruptedCamera(ImageCorruption())(rgb)


def test_a_pile_keeps_the_targets_clearance_free():
    rng = np.random.default_rng(0)
    box = np.array([[x, y, z] for x in (-0.03, 0.03) for y in (-0.03, 0.03) for z in (-0.02, 0.02)])
    area = SpawnArea((-0.1, 0.1), (-0.1, 0.1), margin=0.003, pile=True, clearance=0.02)
    for _ in range(5):
        layout = sample_pile(rng, [box] * 12, area, 0.0, orientations=None)
        assert layout is not None
        target = layout[0]
        assert target.pos[2] < 0.06, "the target rests on the table"
        stacked = [p for p in layout[1:] if p.pos[2] > 0.06]
        assert stacked, "with no room left on the table, objects land on others"
        # no other footprint comes within the clearance: centres at least 0.02 m + two half-widths apart
        for p in layout[1:]:
            assert np.linalg.norm(p.pos[:2] - target.pos[:2]) > 0.02 + 2 * 0.03 - 2 * CELL


class FakeContacts:
    def __init__(self, left=(), right=(), gripper=()):
        self.left_pad, self.right_pad, self.gripper = frozenset(left), frozenset(right), frozenset(gripper)


class FakeWorld:
    def __init__(self, contacts):
        self.data, self._c = None, contacts
        self.gripper = self

    def contacts(self, data):
        return self._c


@pytest.mark.parametrize("sequence, cause", [
    ([FakeContacts(), FakeContacts(left=[0], right=[0], gripper=[0])], "slip"),
    ([FakeContacts(gripper=[3]), FakeContacts(left=[0], gripper=[0])], "collision"),
    ([FakeContacts(left=[0], gripper=[0]), FakeContacts()], "pose_off"),
    ([FakeContacts(left=[0], right=[0], gripper=[0]), FakeContacts(gripper=[3])], "slip"),
    ([FakeContacts(gripper=[3]), FakeContacts(left=[0], right=[0], gripper=[0, 3])], "collision"),  # touched, then held
])
def test_contact_log_names_one_cause(sequence, cause):
    log = ContactLog()
    log.reset(0)
    for c in sequence:
        log(FakeWorld(c))
    assert log.cause(False, None) == cause and cause in FAILURES
    assert log.cause(True, None) is None and log.cause(False, "nan qpos") == "physics_error"


def test_a_far_off_estimate_fails_for_a_cause_from_the_simulation():
    """5 cm along the table beside the object: the jaw closes on air (pose_off) or on a neighbour."""
    from ycb_grasp.policies.api import make_policy

    env = make(obs_mode="pose", control_mode="grasp", estimator="noisy",
               estimator_kwargs={"sigma_t": 0.05, "seed": 1}, num_objects=3)
    policy = make_policy("scripted")
    causes = []
    try:
        for seed in range(6):
            obs, _ = env.reset(seed=seed)
            u = env.unwrapped
            if u.target_estimate is None:
                continue
            try:
                policy.reset(env, obs)
            except Exception:
                continue
            _, _, _, _, info = env.step(policy.act(obs))
            causes.append(u.failure_cause() if not info["success"] else None)
    finally:
        env.close()
    failed = [c for c in causes if c is not None]
    assert failed and set(failed) <= {"pose_off", "collision", "slip"}


def test_evaluate_a_scenario_records_its_fields_replays_and_leaderboard(tmp_path):
    import json

    from ycb_grasp.cli import main

    args = ["evaluate", "--estimator", "noisy", "--noise-t", "0.02", "--scenario", "clutter", "--episodes", "2",
            "--control-mode", "grasp", "--objects", *OBJECTS, "--video", "1", "--out", str(tmp_path), "--no-progress"]
    assert main(args) == 0
    run = tmp_path / "clutter" / "noisy_t20mm_r5deg_m0"
    records = [json.loads(line) for line in (run / "episodes.jsonl").read_text().splitlines()]
    assert json.loads((run / "run.json").read_text())["episode_config"]["scenario"] == "clutter"
    for r in records:
        assert r["scenario"] == "clutter" and 6 <= r["num_objects"] <= 10 and 0.0 <= r["target_visib_fract"] <= 1.0
        assert (r["failure"] is None) == r["success"] and (r["failure"] is None or r["failure"] in FAILURES)
        if r["detected"]:
            assert len(r["err_t_table"]) == 3 and len(r["err_r_obj"]) == 3
            assert 0.001 < np.linalg.norm(r["err_t_table"]) < 0.15 and np.linalg.norm(r["err_r_obj"]) > 0.0
    assert sorted(p.name for p in (run / "videos").iterdir()) == ["episode_0000.mp4"]
    board = json.loads((tmp_path / "leaderboard.json").read_text())
    assert [s["scenario"] for s in board["scenarios"]] == ["clutter"]
    assert (tmp_path / "clutter" / "summary.md").is_file() and (tmp_path / "leaderboard.html").is_file()
    assert main(args[:-3] + ["--video", "-1", "--out", str(tmp_path / "x")]) == 2


def test_a_copied_env_keeps_its_contact_log_and_drops_other_observers():
    import pickle

    env = make(obs_mode="state", num_objects=2)
    try:
        u = env.unwrapped
        u.world.step_hooks.append(lambda world: None)  # e.g. a replay recorder of the original
        copy = pickle.loads(pickle.dumps(u))
        assert copy.world.step_hooks == [copy.task.contacts] and copy.task.contacts is not u.task.contacts
        copy.close()
    finally:
        env.close()


def test_a_collision_record_names_the_object_touched_and_its_estimate():
    """Seeded noisy neighbours in a small pile: the gripper touches one first; the record says which."""
    from ycb_grasp.tools.episodes import Episode, EpisodeConfig, EpisodeRunner, EstimatorSpec

    runner = EpisodeRunner(EpisodeConfig(objects=tuple(OBJECTS[:5]), scenario="clutter", control_mode="grasp",
                                         num_objects=(4, 5)), EstimatorSpec("noisy", {"sigma_t": 0.03, "seed": 1}))
    try:
        rec = runner.run(Episode(1, 1, OBJECTS[1]))
        u = runner.env.unwrapped
        touched = u.object_models[u.task.contacts.collided_with]
    finally:
        runner.close()
    assert rec["failure"] == "collision" and touched.name != rec["object"]
    assert rec["detail"].startswith(f"touched {touched.name} first; its estimate was ")
    assert rec["detail"].endswith(" mm off (ADD)")


def test_perception_errors_score_every_estimate_and_name_the_missed():
    env = make(obs_mode="pose", estimator="oracle", num_objects=(3, 3))
    try:
        env.reset(seed=3)
        u = env.unwrapped
        truths = {u.object_models[i].obj_id: (u.object_pose_cam(i), u.object_models[i]) for i in u.active}
        assert all(v is not None and v < 1e-9 for v in u.perception.errors(truths).values())
        dropped = u.perception.estimates.pop(0).obj_id
        errors = u.perception.errors(truths)
        assert errors[dropped] is None and sum(v is None for v in errors.values()) == 1
    finally:
        env.close()
    from ycb_grasp.tools.episodes import collision_detail

    model = u.object_models[u.active[0]]
    assert collision_detail(model, {model.obj_id: None}).endswith("the estimator missed it")
    assert collision_detail(model, {model.obj_id: 0.0123}) == f"touched {model.name} first; its estimate was 12 mm off (ADD)"
