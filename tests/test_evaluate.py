"""Closed-loop evaluation: records, resume of interrupted runs, tables, report and plots, CLI."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from ycb_grasp.cli import main
from ycb_grasp.tools.episodes import EpisodeConfig, EpisodeRunner, EstimatorSpec
from ycb_grasp.tools.evaluate import evaluate
from ycb_grasp.tools.records import RECORDS, load_records
from ycb_grasp.tools.report import object_table, write_report

OBJECTS = ("004_sugar_box", "061_foam_brick")
CONFIG = EpisodeConfig(objects=OBJECTS, num_objects=(1, 2), seed=100, camera_size=(160, 120))
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _lines(path):
    return path.read_text().splitlines()


def test_episode_plan_cycles_targets_with_consecutive_seeds():
    assert [(e.index, e.seed, e.target) for e in map(CONFIG.episode, range(3))] == [
        (0, 100, "004_sugar_box"), (1, 101, "061_foam_brick"), (2, 102, "004_sugar_box")]
    assert EstimatorSpec("noisy", {"sigma_t": 0.02}).label == "noisy_t20mm_r5deg_m0"
    with pytest.raises(ValueError, match="unknown estimator"):
        EstimatorSpec("gt")
    with pytest.raises(ValueError, match="no parameters"):
        EstimatorSpec("noisy", {"sigma": 1})
    with pytest.raises(ValueError, match="control_mode"):
        EpisodeConfig(objects=OBJECTS, control_mode="joint")


def test_oracle_evaluation_writes_records_tables_summary_and_plots(ycb_root, tmp_path):
    records = evaluate(CONFIG, EstimatorSpec("oracle"), 2, tmp_path, progress=False)
    assert [(r["object"], r["seed"]) for r in sorted(records, key=lambda r: r["episode"])] == [
        ("004_sugar_box", 100), ("061_foam_brick", 101)]
    for r in records:
        assert r["estimator"] == "oracle" and r["detected"] and r["add"] == 0.0 and r["add_s"] == 0.0
        assert r["latency_s"] > 0 and r["steps"] > 0
        assert r["success"] == (r["failure"] is None)
    assert any(r["success"] for r in records)  # the scripted policy lifts an easy object from its true pose
    table = json.loads((tmp_path / "oracle" / "table.json").read_text())
    assert table == object_table(records)
    assert [row["object"] for row in table["objects"]] == ["004_sugar_box", "061_foam_brick"]
    assert table["total"]["successes"] == sum(r["success"] for r in records)
    assert "| **ALL** | 2 |" in (tmp_path / "oracle" / "table.md").read_text()

    # a second estimator on the same episodes: the miss is recorded as a failure, without executing a grasp
    missed = evaluate(CONFIG, EstimatorSpec("noisy", {"miss_rate": 1.0}), 2, tmp_path, progress=False)
    for r in missed:
        assert not r["detected"] and r["add"] is None and r["failure"] == "missed" and not r["success"]
        assert r["steps"] == 0
    assert {(r["object"], r["seed"], r["num_objects"]) for r in missed} == {
        (r["object"], r["seed"], r["num_objects"]) for r in records}

    summary = write_report(tmp_path)
    assert summary["common_episodes"] == 2
    assert [r["label"] for r in summary["runs"]] == ["oracle", "noisy_t10mm_r5deg_m1"]
    assert summary["runs"][1]["success_rate"] == 0.0 and summary["runs"][1]["detection_rate"] == 0.0
    for name in ("summary.md", "summary.json", "success_by_estimator.png", "success_vs_add.png"):
        assert (tmp_path / name).is_file(), name
    for name in ("success_by_estimator.png", "success_vs_add.png"):
        assert (tmp_path / name).read_bytes()[:8] == PNG_MAGIC
    assert not (tmp_path / "noise_sweep.png").exists()  # needs two translation levels of one noisy setting
    assert "| oracle |" in (tmp_path / "summary.md").read_text()


def test_interrupted_evaluation_resumes_without_repeating_episodes(ycb_root, tmp_path):
    config = EpisodeConfig(objects=OBJECTS, num_objects=(1, 2), seed=100, control_mode="grasp", camera_size=(160, 120))
    spec = EstimatorSpec("noisy", {"sigma_t": 0.002, "sigma_r": 1.0})
    path = tmp_path / spec.label / RECORDS
    evaluate(config, spec, 2, tmp_path, workers=2, progress=False)  # two spawned worker processes
    first = _lines(path)
    assert len(first) == 2
    with pytest.raises(ValueError, match="--resume"):
        evaluate(config, spec, 4, tmp_path, progress=False)
    with pytest.raises(ValueError, match="different run.*episode_config"):
        evaluate(CONFIG, spec, 4, tmp_path, resume=True, progress=False)
    with path.open("a") as f:
        f.write('{"object": "004_sugar_box", "se')  # a kill in the middle of writing a record
    records = evaluate(config, spec, 4, tmp_path, resume=True, progress=False)
    lines = _lines(path)
    assert len(lines) == 4 and lines[:2] == first  # kept, cut-off line dropped, 2 new episodes only
    assert sorted((r["object"], r["seed"]) for r in records) == sorted(
        (e.target, e.seed) for e in map(config.episode, range(4)))
    assert len(load_records(path)) == 4


def test_parallel_workers_record_what_one_process_records_in_any_order(ycb_root, tmp_path):
    config = EpisodeConfig(objects=OBJECTS, num_objects=(1, 2), seed=7, control_mode="grasp", camera_size=(160, 120))
    spec = EstimatorSpec("noisy", {"sigma_t": 0.005, "sigma_r": 2.0})
    parallel = evaluate(config, spec, 2, tmp_path, workers=2, progress=False)
    runner = EpisodeRunner(config, spec)  # one env plays episode 1 before episode 0
    try:
        serial = [runner.run(config.episode(i)) for i in (1, 0)]
    finally:
        runner.close()

    def strip(records):  # latency is wall-clock; every other field is determined by the episode
        return sorted(({k: v for k, v in r.items() if k != "latency_s"} for r in records), key=lambda r: r["episode"])

    assert strip(parallel) == strip(serial)
    assert all(r["detected"] and r["add"] > 0 for r in parallel)


def test_a_record_cut_off_just_before_its_newline_is_kept_on_resume(ycb_root, tmp_path):
    config = EpisodeConfig(objects=OBJECTS, num_objects=(1, 1), seed=100, control_mode="grasp", camera_size=(160, 120))
    spec = EstimatorSpec("oracle")
    path = tmp_path / spec.label / RECORDS
    evaluate(config, spec, 1, tmp_path, progress=False)
    first = _lines(path)
    path.write_text(path.read_text().rstrip("\n"))  # the kill came after the record, before its newline
    records = evaluate(config, spec, 2, tmp_path, resume=True, progress=False)
    lines = _lines(path)
    assert len(lines) == 2 and lines[0] == first[0] and path.read_text().endswith("\n")
    assert sorted(r["seed"] for r in records) == [100, 101]


_FAILING_WORKERS = """
import sys
from ycb_grasp.tools.episodes import EpisodeConfig, EstimatorSpec
from ycb_grasp.tools.evaluate import evaluate
config = EpisodeConfig(objects={objects!r}, num_objects=(1, 1), control_mode="grasp", camera_size=(160, 120))
try:
    evaluate(config, EstimatorSpec("noisy", {{"miss_rate": 1.5}}), 2, {out!r}, workers=2, progress=False)
except ValueError as err:
    print(err)
    sys.exit(3)
"""


def test_a_worker_that_cannot_start_fails_the_run_with_its_error(ycb_root, tmp_path):
    # a Pool initializer that raises is respawned forever: the error must reach the parent instead
    code = _FAILING_WORKERS.format(objects=OBJECTS, out=str(tmp_path))
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    try:
        out, err = proc.communicate(timeout=90)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)  # the child's session: it and its respawning workers
        proc.communicate()
        pytest.fail("evaluate with 2 workers hung on an estimator that cannot be built")
    assert proc.returncode == 3, err.decode()[-2000:]
    assert "miss_rate must be a probability" in out.decode()


def test_a_killed_cli_run_keeps_finished_episodes_and_resume_completes_it(ycb_root, tmp_path):
    args = ["evaluate", "--estimator", "oracle", "--objects", *OBJECTS, "--num-objects", "1", "2", "--seed", "100",
            "--camera-size", "160", "120", "--control-mode", "grasp", "--out", str(tmp_path), "--no-progress"]
    path = tmp_path / "oracle" / RECORDS
    proc = subprocess.Popen([sys.executable, "-c", "import sys; from ycb_grasp.cli import main; sys.exit(main())",
                             *args, "--episodes", "6"], env={**os.environ}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and (not path.is_file() or len(_lines(path)) < 1):
            assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
            time.sleep(0.2)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=60)
    kept = load_records(path, repair=True)
    assert 1 <= len(kept) < 6
    assert main([*args, "--episodes", "6", "--resume"]) == 0
    done = load_records(path)
    assert len(done) == 6 and len({(r["object"], r["seed"]) for r in done}) == 6
    assert done[:len(kept)] == kept


def test_cli_reports_inconsistent_flags_and_a_missing_checkpoint(tmp_path, capsys):
    assert main(["evaluate", "--estimator", "oracle", "--noise-t", "0.01", "--out", str(tmp_path)]) == 2
    assert "--noise-t (of noisy) does not apply to --estimator oracle" in capsys.readouterr().err
    assert main(["evaluate", "--estimator", "noisy", "--checkpoint", "x", "--out", str(tmp_path)]) == 2
    assert "--checkpoint (of yolopose, yolopose-epnp) does not apply to --estimator noisy" in capsys.readouterr().err
    assert main(["evaluate", "--estimator", "oracle", "--sweep", "--out", str(tmp_path)]) == 2
    assert "--sweep needs an estimator that declares a swept argument (noisy, offset); oracle declares none" in capsys.readouterr().err
    assert main(["evaluate", "--estimator", "yolopose", "--checkpoint", str(tmp_path / "none"), "--out",
                 str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "no YOLOPose checkpoint at" in err and "yolopose train" in err


def test_estimator_flags_come_from_the_estimators_own_declarations():
    """No estimator is named by the CLI: each flag maps to the declaring estimator's keyword argument."""
    import argparse

    from ycb_grasp.tools.evaluate_cli import add_subcommand, estimator_specs

    parser = argparse.ArgumentParser()
    add_subcommand(parser.add_subparsers())
    args = parser.parse_args(["evaluate", "--estimator", "noisy", "--noise-t", "0.02", "--miss", "0.1", "--sweep",
                              "--sweep-levels", "0.01", "0.005"])
    specs = estimator_specs(args)
    assert [s.kwargs for s in specs] == [{"sigma_t": t, "sigma_r": 5.0, "miss_rate": 0.1, "seed": 0} for t in (0.005, 0.01)]
    args = parser.parse_args(["evaluate", "--estimator", "yolopose-epnp", "--no-support-plane", "--score-threshold", "0.3"])
    (spec,) = estimator_specs(args)
    assert spec.kwargs["support_plane"] is False and spec.kwargs["score_threshold"] == 0.3
    assert spec.kwargs["checkpoint"].endswith("yolopose_cpu.safetensors") and spec.label == "yolopose-epnp-noplane-thr0.3"
    (spec,) = estimator_specs(parser.parse_args(["evaluate", "--estimator", "yolopose", "--estimator-arg", "precision=int8"]))
    assert spec.label == "yolopose-int8"  # runs that differ in their settings get their own folders


def test_run_into_resumes_a_probes_records_and_labels_the_new_ones(ycb_root, tmp_path):
    config = EpisodeConfig(objects=OBJECTS, num_objects=(1, 1), seed=300, control_mode="grasp", camera_size=(160, 120))
    runner = EpisodeRunner(config, EstimatorSpec("oracle"))
    played = []
    run = runner.run
    runner.run = lambda episode: played.append(episode.index) or run(episode)
    try:
        path = tmp_path / "probe" / "episodes.jsonl"
        first = runner.run_into(path, [config.episode(i) for i in range(2)], label="oracle[probe]")
        both = runner.run_into(path, [config.episode(i) for i in range(3)], label="oracle[probe]")
    finally:
        runner.close()
    assert played == [0, 1, 2] and len(first) == 2 and both[:2] == first  # episodes 0 and 1 were not played again
    assert [r["episode"] for r in both] == [0, 1, 2] and {r["estimator"] for r in both} == {"oracle[probe]"}
