"""Plans screened by the target's visibility (``--target-visibility-below``): the first qualifying episodes of the
scenario's own plan, in order with any worker count, kept beside the runs and resumed, and the runs' records
agree with the screening."""

import json

import pytest

import ycb_grasp.tools.screening as screening
from ycb_grasp.cli import main
from ycb_grasp.tools.episodes import EpisodeConfig, EstimatorSpec
from ycb_grasp.tools.evaluate import evaluate
from ycb_grasp.tools.leaderboard import leaderboard
from ycb_grasp.tools.screening import VisibilityScreen, plan_file, screened_plan

CONFIG = EpisodeConfig(scenario="clutter", seed=0, control_mode="grasp", camera_size=(160, 120),
                       target_visibility_below=0.9)


def test_the_plan_is_the_first_qualifying_episodes_of_the_scenarios_plan(ycb_root, tmp_path):
    plan = screened_plan(CONFIG, 2, tmp_path, progress=False)
    state = json.loads(plan_file(CONFIG, tmp_path).read_text())
    screen = VisibilityScreen(CONFIG)  # every candidate up to the last kept one, screened again here
    try:
        seen = [screen.visibility(i)[1] for i in range(state["screened"])]
    finally:
        screen.close()
    kept = [i for i, v in enumerate(seen) if v < 0.9]
    assert len(kept) == 2 and kept[-1] == state["screened"] - 1  # it stopped at the second one
    assert [(e.index, e.seed, e.target) for e in plan] == [
        (n, CONFIG.episode(i).seed, CONFIG.episode(i).target) for n, i in enumerate(kept)]
    assert [k["target_visib_fract"] for k in state["kept"]] == [seen[i] for i in kept]

    # two workers finish candidates out of order: the same plan
    assert screened_plan(CONFIG, 2, tmp_path / "two", workers=2, progress=False) == plan

    # a longer plan screens on from where this one stopped; a shorter one screens nothing
    longer = screened_plan(CONFIG, 3, tmp_path, progress=False)
    assert longer[:2] == plan and json.loads(plan_file(CONFIG, tmp_path).read_text())["screened"] > state["screened"]

    def no_screening(*args, **kwargs):
        raise AssertionError("screened again")

    original, screening.map_workers = screening.map_workers, no_screening
    try:
        assert screened_plan(CONFIG, 2, tmp_path, progress=False) == plan
    finally:
        screening.map_workers = original


def test_a_screened_run_records_the_screened_episodes_in_its_own_folder(ycb_root, tmp_path):
    records = evaluate(CONFIG, EstimatorSpec("oracle"), 2, tmp_path, progress=False)
    run_dir = tmp_path / "clutter-visib0.9" / "oracle"
    assert (run_dir / "episodes.jsonl").is_file() and plan_file(CONFIG, run_dir.parent).is_file()
    kept = json.loads(plan_file(CONFIG, run_dir.parent).read_text())["kept"]
    assert sorted((r["seed"], r["object"], r["target_visib_fract"]) for r in records) == sorted(
        (k["seed"], k["target"], k["target_visib_fract"]) for k in kept)
    assert json.loads((run_dir / "run.json").read_text())["episode_config"]["target_visibility_below"] == 0.9
    assert [t["scenario"] for t in leaderboard(tmp_path)["scenarios"]] == ["clutter-visib0.9"]
    # unscreened configurations keep the run.json they always had
    assert "target_visibility_below" not in EpisodeConfig(scenario="clutter").to_dict()


def test_bad_visibility_bounds_and_too_few_occluded_targets_are_refused(ycb_root, tmp_path, monkeypatch, capsys):
    for bad in (0.0, 1.5, -0.2):
        with pytest.raises(ValueError, match="not a visible fraction in \\(0, 1\\]"):
            EpisodeConfig(scenario="clutter", target_visibility_below=bad)
    # one object on the table is never hidden: the screening gives up after its candidate budget
    lone = EpisodeConfig(objects=("004_sugar_box",), num_objects=(1, 1), seed=5, camera_size=(160, 120),
                         target_visibility_below=0.5)
    monkeypatch.setattr(screening, "MAX_CANDIDATES_PER_EPISODE", 2)
    with pytest.raises(ValueError, match="only 0 of the first 2 pick episodes .* less than 0.5 visible"):
        screened_plan(lone, 1, tmp_path, progress=False)
    assert main(["evaluate", "--scenario", "clear", "--target-visibility-below", "0.9", "--out",
                 str(tmp_path / "c")]) == 2
    assert "--target-visibility-below does not apply to --scenario clear" in capsys.readouterr().err


def test_a_candidate_whose_layout_does_not_settle_is_listed_and_never_kept(ycb_root, tmp_path, monkeypatch):
    from ycb_grasp.sim.world import World
    from ycb_grasp.tasks.pick import LayoutError

    screen = VisibilityScreen(CONFIG)
    try:
        assert screen.visibility(0)[1] is not None
        with monkeypatch.context() as m:  # no draw settles (as for seed 10854 of clutter's 10-object piles)
            m.setattr(World, "spawn", lambda self, *args, **kwargs: False)
            assert screen.visibility(0) == (0, None)
            with pytest.raises(LayoutError, match="could not settle"):
                screen.env.reset(seed=CONFIG.episode(0).seed, options={"target": CONFIG.episode(0).target})
    finally:
        screen.close()

    seen = VisibilityScreen.visibility

    def unsettled_first(self, index):
        return (index, None) if index == 0 else seen(self, index)

    monkeypatch.setattr(VisibilityScreen, "visibility", unsettled_first)
    plan = screened_plan(CONFIG, 1, tmp_path, progress=False)
    state = json.loads(plan_file(CONFIG, tmp_path).read_text())
    assert state["unsettled"] == [0] and plan[0].seed != CONFIG.episode(0).seed
