"""``yolopose recipe``: the data protocol, recipe files, the budget plan, the state file, and a
toy-scale recipe run end to end (render, backbone, probe, phases, calibration, release, test, report)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from yolopose.cli import main
from yolopose.engine.calibrate import threshold_table
from yolopose.engine.checkpoint import SCORE_THRESHOLD_KEY, load
from yolopose.engine.run_state import train_seconds
from yolopose.recipe import protocol
from yolopose.recipe.config import load_recipe, parse_recipe
from yolopose.checkpoint_format import latest_checkpoint
from yolopose.recipe.plan import Plan, make_plan, split_iterations
from yolopose.recipe.runner import Recipe, RecipeOptions
from yolopose.recipe.render import render_command
from yolopose.recipe.state import RecipeState, StepTimer


def test_protocol_splits_have_distinct_seeds_and_names():
    specs = list(protocol.SPLITS.values())
    assert len({s.seed for s in specs}) == len(specs) and len({s.name for s in specs}) == len(specs)
    assert {*protocol.TRAIN, "dev", *protocol.SCENARIO_DEV, "val", "val_wrist", *protocol.HELD_OUT,
            *protocol.SCENARIO_HELD_OUT} == set(protocol.SPLITS)
    with pytest.raises(ValueError, match="distinct seeds; repeated: \\[3000\\]"):
        protocol.check_disjoint([protocol.split("dev"), protocol.SplitSpec("more", 3000, "", "x")])
    with pytest.raises(ValueError, match="unknown data split 'train'"):
        protocol.split("train")


def _toy() -> dict:
    return load_recipe("toy").to_dict()


def test_built_in_recipes_parse_and_round_trip():
    for name in ("cpu", "finetune", "toy"):
        recipe = load_recipe(name)
        assert parse_recipe(recipe.to_dict()) == recipe
    cpu = load_recipe("cpu")
    assert cpu.train_data.images_for(120) == 18000 and cpu.train_data.images_for(30) == 4500
    assert cpu.train_data.images_for(480) == 72000 and cpu.train_data.images_for(600) == 80000  # clamped
    assert sum(cpu.train_data.split_images(120).values()) == 18000
    last = cpu.model_config(cpu.phases[-1]).loss
    assert last.cross_ratio > 0 and last.keypoint_l1 > 0 and last.pose > 0  # every term of the paper at the end
    model = cpu.model_config()
    assert model.query_selection and model.translation_anchor == "box" and cpu.rotest_steps == 300
    data = _toy()
    for key in ("warmup", "ema", "train_only"):  # off: not recorded, so folders recorded before the key still resume
        assert key not in data["phases"][0] and key not in parse_recipe(data).to_dict()["phases"][0]
    data["phases"][0]["ema"] = 0.99
    assert parse_recipe(data).phases[0].ema == 0.99 and parse_recipe(data).to_dict()["phases"][0]["ema"] == 0.99
    data["phases"][1]["warmup"] = 0.1  # a phase's warm-up: a share of its iterations
    phase = parse_recipe(data).phases[1]
    assert phase.warmup_iters(300) == 30 and phase.warmup_iters(4) == 0
    data["phases"][1]["train_only"] = ["heads.translation"]  # a phase that fits one head
    assert parse_recipe(data).phases[1].train_only == ("heads.translation",)
    assert parse_recipe(data).to_dict()["phases"][1]["train_only"] == ["heads.translation"]
    assert parse_recipe(parse_recipe(data).to_dict()) == parse_recipe(data)


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["phases"][0].update(fraction=0.9), "fractions must sum to 1"),
    (lambda d: d["phases"][0].update(colour="red"), "unknown keys \\['colour'\\]"),
    (lambda d: d["phases"][0]["set"].update({"loss.nope": 1}), "unknown config key 'loss.nope'"),
    (lambda d: d["model"]["set"].update(freeze_backbone=False), "freeze_backbone=true"),
    (lambda d: d["data"]["held_out"].update(val=0), "needs >= 1 image for each of \\['val'\\]"),
    (lambda d: d.pop("phases"), "missing key 'phases'"),
    (lambda d: d["data"]["train"].update(mix={"train_synt": 0.5, "dev": 0.5}), "names training splits"),
    (lambda d: d["data"]["train"].update(mix={"train_synt": 0.5}), "sum to 1"),
    (lambda d: d["phases"][0].update(warmup=1.0), "warmup must be in \\[0, lr_drop\\)"),
    (lambda d: d["phases"][0].update(ema=1.0), "ema must be in \\(0, 1\\)"),
    (lambda d: d["phases"][0].update(train_only="heads"), "train_only must be a list of parameter-name prefixes"),
    (lambda d: d.update(interpolate={"weights": [0.5], "splits": ["val"]}), "must be development splits"),
    (lambda d: d.update(interpolate={"weights": [0.5], "splits": ["dev_wrist"]}),
     "interpolate scores on \\['dev_wrist'\\]: list them in data.held_out"),
    (lambda d: d.update(interpolate={"weights": [0.0, 0.5]}), "weights must be trained shares in \\(0, 1\\]"),
    (lambda d: d.update(interpolate={"weights": [True]}), "weights must be trained shares in \\(0, 1\\]"),
    (lambda d: d.update(interpolate={"weights": [0.5], "alpha": 1}), "unknown keys \\['alpha'\\]"),
    (lambda d: d.update(interpolate={"weights": [], "soups": []}), "weights must be trained shares"),
    (lambda d: d.update(interpolate={"weights": [0.5], "soups": [[0.5, 0.5]]}), "at least 3 weights"),
    (lambda d: d.update(interpolate={"weights": [0.5], "soups": [[0.5, 0.3, 0.3]]}), "summing to 1"),
    (lambda d: d.update(interpolate={"weights": [0.5], "soups": [[0.5, 0.5, 0.0], [0.25, 0.25, 0.25, 0.25]]}),
     "must all have one length"),
    (lambda d: d.update(interpolate={"weights": [0.5], "soups": [0.5, 0.5]}), "soups must be a list of weight lists"),
])
def test_bad_recipes_say_what_is_wrong(edit, message):
    data = _toy()
    edit(data)
    with pytest.raises(ValueError, match=message):
        parse_recipe(data)


def test_unknown_recipe_name_lists_the_built_in_ones(tmp_path):
    with pytest.raises(ValueError, match="neither a built-in recipe \\(cpu, finetune, toy\\)"):
        load_recipe(tmp_path / "missing.json")


def test_render_commands_follow_the_protocol(tmp_path):
    recipe = load_recipe("cpu")
    wrist = render_command(tmp_path, protocol.split("train_wrist"), 40, recipe, (1, 2), images_per_scene=4)
    assert wrist[wrist.index("--seed") + 1] == "102" and wrist[wrist.index("--camera") + 1] == "wrist"
    assert wrist[wrist.index("--shard") + 1] == "1/2" and "--scenario" not in wrist
    clutter = render_command(tmp_path, protocol.split("test_clutter"), 300, recipe, (0, 1))
    assert clutter[clutter.index("--scenario") + 1] == "clutter" and "--camera" not in clutter
    nominal = render_command(tmp_path, protocol.split("test"), 300, recipe, (0, 1))
    assert "--randomize" not in nominal and nominal[nominal.index("--split") + 1] == "test"


def test_split_iterations_keeps_the_total_and_every_phase():
    assert split_iterations(100, [0.08, 0.52, 0.4]) == (8, 52, 40)
    assert sum(split_iterations(1001, [0.08, 0.52, 0.4])) == 1001
    assert split_iterations(2, [0.9, 0.05, 0.05]) == (1, 1, 1)  # at least one iteration each


def test_plan_fits_the_budget_and_refuses_one_too_small():
    recipe = load_recipe("cpu")
    plan = make_plan(recipe, budget_s=3600, elapsed_s=600, images_per_s=32.0, eval_s=10.0)
    train_s = 3600 - 600 - recipe.reserve_minutes * 60 - recipe.curve_points * 10
    assert plan.total_iters == int(train_s * 32 / recipe.batch)
    assert plan.curve_at[-1] == plan.total_iters and len(plan.curve_at) == recipe.curve_points
    assert plan.train_s <= train_s
    with pytest.raises(ValueError, match=f"too little for {len(recipe.phases)} phases"):
        make_plan(recipe, budget_s=600, elapsed_s=590, images_per_s=32.0, eval_s=10.0)


def test_plan_leaves_time_for_the_weight_interpolation():
    recipe = load_recipe("finetune")
    spec = recipe.interpolate
    assert spec.evaluations() == (4 + 3 + 1) * 4  # 4 blends, 3 soups and the base on 4 splits
    assert recipe.interpolation_s(10.0) == 32 * 10.0 * spec.images / recipe.dev_eval_images
    without = parse_recipe({k: v for k, v in recipe.to_dict().items() if k != "interpolate"})
    a, b = (make_plan(r, budget_s=7200, elapsed_s=600, images_per_s=30.0, eval_s=10.0) for r in (recipe, without))
    assert b.train_s - a.train_s == pytest.approx(320.0, abs=2 * recipe.batch / 30.0)


def test_plan_gives_a_faster_phase_its_share_of_iterations_and_fills_the_time():
    recipe = load_recipe("cpu")
    speeds = (1.0,) * (len(recipe.phases) - 1) + (2.0,)  # the head-only phase steps twice as fast
    even = make_plan(recipe, budget_s=3600, elapsed_s=600, images_per_s=32.0, eval_s=10.0)
    fast = make_plan(recipe, budget_s=3600, elapsed_s=600, images_per_s=32.0, eval_s=10.0, speeds=speeds)
    train_s = 3600 - 600 - recipe.reserve_minutes * 60 - recipe.curve_points * 10
    assert fast.total_iters > even.total_iters and fast.speeds == speeds
    assert train_s - 2 * recipe.batch / 32.0 < fast.train_s <= train_s  # filled to within an iteration or two
    fractions = [p.fraction for p in recipe.phases]
    assert [n / fast.total_iters for n in fast.phase_iters] == pytest.approx(fractions, abs=0.002)
    seconds = sum(n * recipe.batch / (32.0 * v) for n, v in zip(fast.phase_iters, speeds))
    assert fast.whole_network_rate(len(speeds), seconds, recipe.batch) == pytest.approx(32.0)
    legacy = {k: v for k, v in even.to_dict().items() if k != "speeds"}  # a folder planned before phase speeds
    assert type(even).from_dict(legacy).speeds == (1.0,) * len(recipe.phases)
    with pytest.raises(ValueError, match=f"2 phase speeds for the {len(recipe.phases)} phases"):
        make_plan(recipe, budget_s=3600, elapsed_s=600, images_per_s=32.0, eval_s=10.0, speeds=(1.0, 2.0))


def test_replan_keeps_the_phases_begun_and_resizes_the_rest():
    recipe = load_recipe("cpu")
    first = make_plan(recipe, budget_s=3600, elapsed_s=600, images_per_s=16.0, eval_s=10.0)
    done = first.phase_iters[0]
    kept_points = [c for c in first.curve_at if c <= done]
    faster = make_plan(recipe, budget_s=3600, elapsed_s=900, images_per_s=32.0, eval_s=10.0, previous=first,
                       from_phase=1)
    assert faster.phase_iters[0] == done and list(faster.curve_at[:len(kept_points)]) == kept_points
    left = 3600 - 900 - recipe.reserve_minutes * 60 - (recipe.curve_points - len(kept_points)) * 10
    assert sum(faster.phase_iters[1:]) == int(left * 32 / recipe.batch)
    pose, all_terms = (recipe.phases[k].fraction for k in (1, 2))
    assert faster.phase_iters[1] / faster.phase_iters[2] == pytest.approx(pose / all_terms, rel=0.01)
    assert faster.curve_at[-1] == faster.total_iters and len(faster.curve_at) == recipe.curve_points
    late = make_plan(recipe, budget_s=3600, elapsed_s=3590, images_per_s=32.0, eval_s=10.0, previous=first,
                     from_phase=1)  # out of time: the remaining phases still run, one iteration each
    assert late.phase_iters == (done,) + (1,) * (len(recipe.phases) - 1)


def test_state_refuses_other_settings_and_sums_the_clock(tmp_path):
    state = RecipeState.open(tmp_path, {"minutes": 30})
    state.finish("a", 1.5)
    state.finish("b", 2.0)
    state.finish("render_test", 4.0)  # the test steps are timed outside the recipe clock
    state.finish("test_test", 1.0)
    again = RecipeState.open(tmp_path, {"minutes": 30})
    assert again.elapsed_s == 3.5 and again.test_s == 5.0 and again.done("a") and not again.done("c")
    with pytest.raises(ValueError, match="other settings \\(minutes differ\\)"):
        RecipeState.open(tmp_path, {"minutes": 120})


def test_a_render_killed_midway_keeps_its_seconds_on_the_clock(tmp_path):
    """A heartbeat step (a render) saves its running seconds; a process killed inside it (no ``__exit__``)
    loses at most one heartbeat, a failing one none, and the rerun adds its own seconds to them."""
    import subprocess
    import sys

    killed = ("import os, signal, time; from yolopose.recipe.state import RecipeState, StepTimer\n"
              f"state = RecipeState.open({str(tmp_path)!r}, {{'minutes': 30}})\n"
              "with StepTimer(state, 'render_x', heartbeat_s=0.05):\n"
              "    time.sleep(0.5); os.kill(os.getpid(), signal.SIGKILL)\n")
    assert subprocess.run([sys.executable, "-c", killed]).returncode == -9
    state = RecipeState.open(tmp_path, {"minutes": 30})
    assert not state.done("render_x") and 0.4 <= state.running_s("render_x") < 2.0 and state.elapsed_s == 0
    kept = state.running_s("render_x")
    with pytest.raises(KeyboardInterrupt):
        with StepTimer(state, "render_x", heartbeat_s=10.0):
            time.sleep(0.2)
            raise KeyboardInterrupt
    assert 0.19 <= state.running_s("render_x") - kept < 1.0  # a failure keeps its exact seconds
    kept = state.running_s("render_x")
    with StepTimer(state, "render_x", heartbeat_s=10.0):
        time.sleep(0.1)
    again = RecipeState.open(tmp_path, {"minutes": 30})
    assert 0.09 <= again.elapsed_s - kept < 1.0 and again.running_s("render_x") == 0.0
    with pytest.raises(KeyboardInterrupt):  # a step without a heartbeat counts only its successful run
        with StepTimer(again, "dev_1"):
            raise KeyboardInterrupt
    assert again.running_s("dev_1") == 0.0 and not again.done("dev_1")


def test_mean_training_loss_reads_the_rows_between_two_points(tmp_path):
    from yolopose.recipe.report import mean_training_loss

    log = tmp_path / "log.jsonl"
    log.write_text("\n".join(json.dumps(r) for r in ({"iteration": 25, "loss": 4.0}, {"iteration": 50, "loss": 2.0},
                                                      {"iteration": 50, "eval": 1}, {"iteration": 75, "loss": 1.0})) + "\n")
    assert mean_training_loss(tmp_path, 0, 50) == 3.0 and mean_training_loss(tmp_path, 25, 75) == 1.5
    assert mean_training_loss(tmp_path, 75, 100) is None and mean_training_loss(tmp_path / "none", 0, 50) is None


def test_the_model_card_lists_clock_corrections():
    from yolopose.recipe.report import card_markdown

    card = {"recipe": "cpu", "minutes": 480, "elapsed_min": 470.0, "machine": "a CPU", "train_images": {"train_synt": 4},
            "images_seen": 64, "iterations": 2, "batch": 32, "precision": "bf16", "test": {},
            "calibration": {"best": {"threshold": 0.4, "precision": 0.9, "recall": 0.8, "f1": 0.85}, "objects": 10},
            "phases": [{"name": "pose", "iters": 2}], "steps": {"train_pose_2": 180.0}}
    assert "Clock corrections" not in card_markdown(card)
    card["clock_corrections"] = [{"step": "train_pose_2", "added_s": 120.0, "why": "an interrupted process"}]
    assert "* `train_pose_2`: +2.0 min, an interrupted process" in card_markdown(card)


def test_threshold_table_picks_the_best_f1():
    scored = [(0.9, True), (0.8, True), (0.3, False), (0.2, True), (0.1, False)]
    table = threshold_table(scored, objects=4)
    assert table.best["threshold"] == 0.1  # above 0.1: 3 of 4 found, one false positive (the lowest best)
    assert table.best["precision"] == 0.75 and table.best["recall"] == 0.75


def test_toy_recipe_runs_end_to_end_and_resumes(tmp_path, ycb_root, capsys):
    out = tmp_path / "recipe"
    assert main(["recipe", "--out", str(out), "--minutes", "30", "--config", "toy", "--no-progress"]) == 0
    card = json.loads((out / "model_card.json").read_text())
    assert set(card["test"]) == set(protocol.HELD_OUT)
    assert all(0.0 <= v <= 100.0 for row in card["test"].values() for v in row.values() if v is not None)
    assert [p["iters"] for p in card["phases"]] == [2, 2, 2] and card["images_seen"] == 12
    plan = json.loads((out / "recipe.json").read_text())["plan"]  # the head-only phase timed on its own
    rates = [json.loads((run / "log.jsonl").read_text().splitlines()[-1])["images_per_s"]
             for run in (out / "probe", out / "probe" / "only_translation")]
    assert plan["speeds"][:2] == [1.0, 1.0] and plan["speeds"][2] == pytest.approx(rates[1] / rates[0])
    steps = list(card["steps"])
    assert steps.index("render_test") > steps.index("convert") and card["test_min"] > 0  # rendered after the clock
    assert steps.index("backbone") < steps.index("rotest") < steps.index("probe")  # RotEst pretrained on the clock
    rotest = json.loads((out / "rotest" / "rotest.json").read_text())
    assert rotest["settings"]["steps"] == 2 and rotest["settings"]["dev"] == "dev"
    assert len(card["curve"]) == 2 and card["curve"][0]["elapsed_s"] < card["curve"][1]["elapsed_s"]
    for k, entry in zip((2, 3), card["curve"]):  # one point per phase: the mean loss of its logged iterations
        rows = [json.loads(line) for line in (out / "train" / f"{k}_{entry['phase']}" / "log.jsonl").read_text().splitlines()]
        losses = [r["loss"] for r in rows if "loss" in r]
        assert losses and entry["train_loss"] == pytest.approx(sum(losses) / len(losses), rel=1e-3)
    for k, phase in enumerate(card["phases"]):  # one chunk per phase: its time is its run's training seconds
        run_seconds = train_seconds(out / "train" / f"{k + 1}_{phase['name']}")
        assert run_seconds > 0 and card["steps"][f"train_{phase['name']}_{phase['iters']}"] == pytest.approx(run_seconds, abs=0.01)
    assert not json.loads((out / "recipe.json").read_text())["chunk_start_s"]
    assert (out / "curve.png").stat().st_size > 0 and (out / "model_card.md").read_text().startswith("# `yolopose recipe`")
    release = load(out / "release" / "yolopose")
    assert release.metadata[SCORE_THRESHOLD_KEY] == card["calibration"]["best"]["threshold"]
    assert sorted(p.name for p in (out / "data" / "train_synt").iterdir()) == ["000000", "000001"]  # 4 images, 2 a scene
    steps = json.loads((out / "recipe.json").read_text())["steps"]
    assert main(["recipe", "--out", str(out), "--minutes", "30", "--config", "toy", "--no-progress"]) == 0
    assert json.loads((out / "recipe.json").read_text())["steps"] == steps  # nothing ran again
    capsys.readouterr()
    assert main(["recipe", "--out", str(out), "--minutes", "31", "--config", "toy", "--no-progress"]) == 2
    assert "other settings (minutes differ)" in capsys.readouterr().err
    recipe = Recipe(RecipeOptions(out, 30, "toy"))  # the last phase's deadline: where the budget's clock ends
    plan = Plan.from_dict(recipe.state.data["plan"])
    expected = time.time() + 30 * 60 - recipe.state.elapsed_s - plan.eval_s  # the final dev point still to come
    assert recipe._deadline(plan, plan.total_iters) == pytest.approx(expected, abs=1.0)


def test_an_interrupted_training_chunk_keeps_its_time_up_to_its_checkpoint(tmp_path, ycb_root, monkeypatch):
    """The first process trains one iteration of the second phase's chunk, checkpoints and dies; the rerun
    resumes there, and the chunk's time on the clock includes the first process's."""
    import dataclasses

    import yolopose.engine.train as engine_train

    real_train, calls = engine_train.train, []

    def dying_train(options):
        calls.append(options.out)
        if Path(options.out).name == "2_all_terms" and calls.count(options.out) == 1:
            real_train(dataclasses.replace(options, stop_at=1))
            raise RuntimeError("the process died")
        return real_train(options)

    out = tmp_path / "recipe"
    monkeypatch.setattr(engine_train, "train", dying_train)
    with pytest.raises(RuntimeError, match="the process died"):
        main(["recipe", "--out", str(out), "--minutes", "30", "--config", "toy", "--no-progress"])
    run = out / "train" / "2_all_terms"
    first = train_seconds(run)
    assert latest_checkpoint(run).name == "iter_0000001" and first > 0
    assert json.loads((out / "recipe.json").read_text())["chunk_start_s"] == {"train_all_terms_2": 0.0}
    assert main(["recipe", "--out", str(out), "--minutes", "30", "--config", "toy", "--no-progress"]) == 0
    steps = json.loads((out / "recipe.json").read_text())["steps"]
    assert steps["train_all_terms_2"] == pytest.approx(train_seconds(run), abs=0.01) and steps["train_all_terms_2"] > first


def test_toy_recipe_stops_its_last_phase_where_the_budget_ends(tmp_path, ycb_root, monkeypatch):
    """A host slower than planned: the last phase stops at the deadline, is scored there, and a rerun
    does not train it further."""
    out = tmp_path / "late"
    monkeypatch.setattr(Recipe, "_deadline", lambda self, plan, chunk_end: time.time() - 1)  # already past
    assert main(["recipe", "--out", str(out), "--minutes", "30", "--config", "toy", "--no-progress"]) == 0
    card = json.loads((out / "model_card.json").read_text())
    assert card["phases"][-1] == {"name": "translation", "iters": 1, "planned": 2}
    assert card["iterations"] == 5 and card["images_seen"] == 10 and card["curve"][-1]["iteration"] == 5
    assert latest_checkpoint(out / "train" / "3_translation").name == "iter_0000001"
    assert "| translation | 1 of 2 planned (the budget ended) |" in (out / "model_card.md").read_text()
    steps = json.loads((out / "recipe.json").read_text())["steps"]
    assert main(["recipe", "--out", str(out), "--minutes", "30", "--config", "toy", "--no-progress"]) == 0
    assert json.loads((out / "recipe.json").read_text())["steps"] == steps  # the stop is kept: nothing ran again


def _stored(tmp_path, name, tensors, config=None):
    from yolopose.checkpoint_format import StoredCheckpoint
    from yolopose.config import load_config

    return StoredCheckpoint(config=config or load_config("cpu", []), class_names=("a",), models_hash="h", metadata={},
                            dtype="float32", weights_path=tmp_path / f"{name}.safetensors",
                            json_path=tmp_path / f"{name}.json", tensors=tensors)


def test_a_blend_mixes_float_tensors_and_keeps_the_trained_integers(tmp_path):
    import torch

    from yolopose.checkpoint_format import CheckpointError
    from yolopose.config import load_config
    from yolopose.recipe.interpolate import blend

    init = _stored(tmp_path, "init", {"w": torch.zeros(2, 3), "n": torch.tensor([1])})
    trained = _stored(tmp_path, "trained", {"w": torch.full((2, 3), 4.0), "n": torch.tensor([7])},
                      load_config("cpu", ["loss.cross_ratio=1.0"]))  # the loss settings may differ
    half = blend(init, trained, 0.25)
    assert torch.equal(half["w"], torch.full((2, 3), 1.0)) and half["n"].item() == 7
    assert torch.equal(blend(init, trained, 0.0)["w"], init.tensors["w"])
    assert torch.equal(blend(init, trained, 1.0)["w"], trained.tensors["w"])
    other = _stored(tmp_path, "other", trained.tensors, load_config("cpu", ["d_model=128"]))
    with pytest.raises(CheckpointError, match="different networks \\(d_model differ\\)"):
        blend(init, other, 0.5)
    with pytest.raises(CheckpointError, match="tensor w is \\(2, 3\\)"):
        blend(init, _stored(tmp_path, "wide", {"w": torch.zeros(2, 4), "n": torch.tensor([1])}), 0.5)


def test_a_soup_weighs_every_member_and_refuses_bad_weights(tmp_path):
    import torch

    from yolopose.checkpoint_format import CheckpointError, read_checkpoint, write_checkpoint
    from yolopose.recipe.interpolate import blend, soup, write_soup

    members = [_stored(tmp_path, f"m{i}", {"w": torch.full((2, 3), float(v)), "n": torch.tensor([i])})
               for i, v in enumerate((0.0, 4.0, 8.0))]
    mixed = soup(members, [0.5, 0.25, 0.25])
    assert torch.equal(mixed["w"], torch.full((2, 3), 3.0)) and mixed["n"].item() == 2  # integers: the last member's
    assert torch.equal(soup(members[:2], [0.75, 0.25])["w"], blend(members[0], members[1], 0.25)["w"])
    for weights, match in (([0.5, 0.5], "one weight per member"), ([0.5, 0.6, -0.1], ">= 0 and sum to 1"),
                           ([0.2, 0.2, 0.2], ">= 0 and sum to 1")):
        with pytest.raises(ValueError, match=match):
            soup(members, weights)
    with pytest.raises(CheckpointError, match="hold different tensors"):
        soup([members[0], _stored(tmp_path, "x", {"v": torch.zeros(1)})], [0.5, 0.5])
    names = tuple(f"obj{i}" for i in range(members[0].config.num_classes))
    for i, m in enumerate(members):
        write_checkpoint(tmp_path / f"c{i}", m.tensors, m.config, names, m.models_hash, {})
    prefix = write_soup([tmp_path / f"c{i}" for i in range(3)], [0.5, 0.25, 0.25], tmp_path / "soup" / "yolopose")
    written = read_checkpoint(prefix)
    assert torch.equal(written.tensors["w"], torch.full((2, 3), 3.0))
    assert [m["weight"] for m in written.metadata["soup"]] == [0.5, 0.25, 0.25]


def test_the_chosen_blend_is_the_best_mean_that_loses_little_anywhere():
    from yolopose.recipe.interpolate import choose, eligible

    def row(dev, clutter):
        return {"dev": dict(zip(("auc_add_s", "auc_add_or_s"), dev)),
                "dev_clutter": dict(zip(("auc_add_s", "auc_add_or_s"), clutter))}

    scores = {0.0: row((90.0, 79.0), (69.0, 50.0)), 0.5: row((89.9, 79.1), (70.3, 51.6)),
              0.75: row((89.8, 78.6), (71.0, 52.3)), 1.0: row((89.4, 77.8), (71.8, 52.9))}
    assert eligible(scores, 0.3) == [0.0, 0.5]  # 0.75 loses 0.4 on dev ADD(-S); 1.0 more
    assert choose(scores, 0.3) == 0.5 and choose(scores, 0.5) == 0.75 and choose(scores, 2.0) == 1.0
    assert choose({0.0: row((1, 1), (1, 1)), 0.5: row((1, 1), (1, 1))}, 0.3) == 0.0  # a tie keeps more of the init
    with pytest.raises(ValueError, match="weights \\[0.5\\] were not scored on the init's splits"):
        choose({0.0: row((1, 1), (1, 1)), 0.5: {"dev": scores[0.5]["dev"]}}, 0.3)


@pytest.fixture(scope="module")
def toy_run(tmp_path_factory, ycb_root) -> Path:
    """A finished toy recipe run that the fine-tune tests start from (read only)."""
    first = tmp_path_factory.mktemp("toy_run") / "first"
    assert main(["recipe", "--out", str(first), "--minutes", "30", "--config", "toy", "--no-progress"]) == 0
    return first


def test_a_toy_fine_tune_releases_the_blend_it_chose_on_dev(tmp_path, toy_run, capsys):
    from yolopose.recipe.interpolate import choose

    first = toy_run
    data = _toy()
    data["interpolate"] = {"weights": [0.5, 1.0], "splits": ["dev"], "images": 2}
    config = tmp_path / "toy_finetune.json"
    config.write_text(json.dumps(data))
    out = tmp_path / "finetune"
    assert main(["recipe", "--out", str(out), "--minutes", "30", "--config", str(config), "--no-progress"]) == 2
    assert "give the checkpoint to fine-tune with --init-from" in capsys.readouterr().err
    init = first / "release" / "yolopose"
    args = ["recipe", "--out", str(out), "--minutes", "30", "--config", str(config), "--init-from", str(init),
            "--no-progress"]
    assert main(args) == 0
    record = json.loads((out / "recipe.json").read_text())["interpolation"]
    assert set(record["scores"]) == {"0", "0.5", "1"} and all(set(r) == {"dev"} for r in record["scores"].values())
    assert record["chosen"] == choose({float(w): r for w, r in record["scores"].items()}, 0.3)
    blended = load(out / "interpolate" / "w0.5" / "yolopose")
    assert blended.metadata["interpolation"]["weight"] == 0.5
    release = load(out / "release" / "yolopose")
    source = {0.0: str(init.with_suffix(".safetensors")), 0.5: str(out / "interpolate" / "w0.5" / "yolopose"),
              1.0: str(latest_checkpoint(out / "train" / "3_translation"))}[record["chosen"]]
    assert release.metadata["converted_from"] == source
    card = (out / "model_card.md").read_text()
    assert f"with w = {record['chosen']:g}, chosen on dev" in card and "| 0 (the base" in card
    steps = json.loads((out / "recipe.json").read_text())["steps"]
    assert "interpolate" in steps and main(args) == 0
    assert json.loads((out / "recipe.json").read_text())["steps"] == steps  # nothing ran again
    assert main([*args, "--blend-with", str(first / "train" / "3_translation")]) == 2  # another base: another run
    assert "other settings (blend_with differ)" in capsys.readouterr().err
    other = latest_checkpoint(first / "train" / "3_translation")
    recipe = Recipe(RecipeOptions(tmp_path / "continued", 30, str(config), init_from=init, blend_with=other))
    assert recipe.blend_base == (other / "yolopose.safetensors").resolve() and recipe.init_from != recipe.blend_base
    assert main(["recipe", "--out", str(tmp_path / "toy"), "--minutes", "30", "--config", "toy", "--init-from",
                 str(init), "--blend-with", str(init), "--no-progress"]) == 2
    assert "recipe toy has none" in capsys.readouterr().err
    assert main([*args, "--soup-with", str(init)]) == 2 and "has no interpolate.soups" in capsys.readouterr().err


def test_a_toy_fine_tune_chain_releases_a_soup_of_its_members(tmp_path, toy_run, capsys):
    """A third fine-tune scores soups of the base, an earlier fine-tune and its trained weights."""
    import torch

    from yolopose.checkpoint_format import read_checkpoint

    first = toy_run
    init, earlier = first / "release" / "yolopose", latest_checkpoint(first / "train" / "2_all_terms")
    data = _toy()
    data["interpolate"] = {"weights": [1.0], "splits": ["dev"], "images": 2, "max_drop": 100.0,
                           "soups": [[0.4, 0.3, 0.3], [0.0, 0.0, 1.0]]}
    config = tmp_path / "toy_chain.json"
    config.write_text(json.dumps(data))
    out = tmp_path / "chain"
    args = ["recipe", "--out", str(out), "--minutes", "30", "--config", str(config), "--init-from", str(init),
            "--no-progress"]
    assert main([*args, "--soup-with", str(earlier), str(init)]) == 2
    assert "soups weigh 1 --soup-with checkpoint(s)" in capsys.readouterr().err
    assert main([*args, "--soup-with", str(earlier)]) == 0
    record = json.loads((out / "recipe.json").read_text())["interpolation"]
    assert set(record["scores"]) == {"0", "1", "soup_0.4_0.3_0.3", "soup_0_0_1"}
    soup = read_checkpoint(out / "interpolate" / "soup_0.4_0.3_0.3" / "yolopose")
    assert [m["weight"] for m in soup.metadata["soup"]] == [0.4, 0.3, 0.3]
    members = [read_checkpoint(p) for p in (init, earlier, latest_checkpoint(out / "train" / "3_translation"))]
    name = next(k for k, t in soup.tensors.items() if t.is_floating_point())
    expected = sum(m.tensors[name].float() * w for m, w in zip(members, (0.4, 0.3, 0.3)))
    assert torch.allclose(soup.tensors[name], expected, atol=1e-6)
    card = (out / "model_card.md").read_text()
    assert "| soup_0.4_0.3_0.3" in card and "| 0 (the base" in card
