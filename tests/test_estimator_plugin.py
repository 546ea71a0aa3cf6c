"""A separately installed estimator package runs in the loop by name (entry-point group ycb_grasp.estimators)."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from ycb_grasp.estimators import BUILTIN_ESTIMATORS, estimator_names, make_estimator
from ycb_grasp.tools.evaluate_cli import parse_estimator_args

PLUGIN = Path(__file__).resolve().parents[1] / "examples" / "estimator_plugin"


def test_builtins_are_entry_points_and_arguments_parse():
    assert estimator_names()[:len(BUILTIN_ESTIMATORS)] == list(BUILTIN_ESTIMATORS)
    assert parse_estimator_args(["bias=0.02", "name=abc", "flag=true"]) == {"bias": 0.02, "name": "abc", "flag": True}
    with pytest.raises(ValueError, match="--estimator-arg expects KEY=VALUE"):
        parse_estimator_args(["0.02"])
    with pytest.raises(ValueError, match="installed: .*oracle"):
        make_estimator("depth-biased-oracle-not-installed")


@pytest.fixture(scope="module")
def plugin_path(tmp_path_factory) -> Path:
    """The example plugin installed (a real pip install, no dependencies) into a folder of its own."""
    target, source = tmp_path_factory.mktemp("plugin_site"), tmp_path_factory.mktemp("plugin_src") / "plugin"
    shutil.copytree(PLUGIN, source, ignore=shutil.ignore_patterns("build", "*.egg-info"))  # builds write beside the source
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
                    "--target", str(target), str(source)], check=True, capture_output=True, timeout=300)
    return target


def test_installed_plugin_runs_in_the_closed_loop_by_name(ycb_root, plugin_path, tmp_path):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(plugin_path), os.environ.get("PYTHONPATH", "")])}
    out = tmp_path / "results"
    done = subprocess.run(["ycb-grasp", "evaluate", "--estimator", "depth-biased-oracle", "--estimator-arg", "bias=0.03",
                           "--objects", "004_sugar_box", "--num-objects", "1", "1", "--episodes", "2", "--out", str(out),
                           "--no-progress"], env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    run = out / "depth-biased-oracle_30mm"
    records = [json.loads(line) for line in (run / "episodes.jsonl").read_text().splitlines()]
    assert len(records) == 2 and all(r["detected"] for r in records)
    assert all(r["add"] == pytest.approx(0.03, abs=1e-6) for r in records)  # every point moved 3 cm along the ray
    assert json.loads((run / "run.json").read_text())["estimator"] == {"name": "depth-biased-oracle",
                                                                        "kwargs": {"bias": 0.03}}
    listing = subprocess.run(["ycb-grasp", "evaluate", "--help"], env=env, capture_output=True, text=True, timeout=120)
    assert "depth-biased-oracle" in re.sub(r"-\s+", "-", listing.stdout)  # argparse may wrap at a hyphen
