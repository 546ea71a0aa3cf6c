"""A non-editable install works from any folder: the MJCF scene and the shipped checkpoint are package data."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_a_built_wheel_carries_the_assets_and_runs_the_loop_from_another_folder(ycb_root, tmp_path):
    source, wheels = tmp_path / "source", tmp_path / "wheels"  # build a copy: a build leaves build/ and *.egg-info
    shutil.copytree(REPO, source, ignore=shutil.ignore_patterns(".git", "build", "*.egg-info", "__pycache__", "results",
                                                                "benchmarks", "docs", "tests", "examples"))
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(wheels),
                    str(source)], check=True, cwd=tmp_path, capture_output=True)
    wheel = next(wheels.glob("ycb_grasp-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    assert {"ycb_grasp/assets/scene.xml", "ycb_grasp/assets/gripper.xml", "ycb_grasp/assets/table.xml",
            "ycb_grasp/assets/checkpoints/yolopose_cpu.safetensors",
            "ycb_grasp/assets/checkpoints/yolopose_cpu.json"} <= names
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)],
                   check=True, capture_output=True)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {**os.environ, "PYTHONPATH": str(target), "YCB_GRASP_MODELS": str(ycb_root)}
    probe = ("import ycb_grasp, yolopose; from ycb_grasp.sim.scene import SCENE_XML; "
             "from ycb_grasp.estimators.learned import DEFAULT_CHECKPOINT; "
             "print(ycb_grasp.__file__, yolopose.__file__, SCENE_XML.is_file(), DEFAULT_CHECKPOINT.is_file())")
    out = subprocess.run([sys.executable, "-c", probe], env=env, cwd=elsewhere, check=True, capture_output=True,
                         text=True).stdout.split()
    assert all(p.startswith(str(target)) for p in out[:2]) and out[2:] == ["True", "True"]
    for estimator in ("oracle", "yolopose"):
        run = subprocess.run([sys.executable, "-m", "ycb_grasp.cli", "evaluate", "--estimator", estimator, "--episodes", "1",
                              "--objects", "061_foam_brick", "--control-mode", "grasp", "--camera-size", "320", "240",
                              "--out", "results", "--no-progress"], env=env, cwd=elsewhere, capture_output=True, text=True)
        assert run.returncode == 0, run.stderr[-2000:]
        assert (elsewhere / "results" / estimator / "episodes.jsonl").is_file()


def test_an_oracle_pose_env_and_the_cli_do_not_import_torch(ycb_root):
    """yolopose's package API is lazy: the env side pulls in its torch-free modules (catalogue, metrics) only."""
    probe = ("import sys, gymnasium as gym, ycb_grasp, ycb_grasp.cli\n"
             "env = gym.make(ycb_grasp.ENV_ID, obs_mode='pose', objects=['061_foam_brick'], num_objects=1,"
             " camera_size=(64, 48))\n"
             "env.reset(seed=0)\nenv.step(env.action_space.sample())\n"
             "print('torch' in sys.modules)")
    env = {**os.environ, "YCB_GRASP_MODELS": str(ycb_root)}
    out = subprocess.run([sys.executable, "-c", probe], env=env, check=True, capture_output=True, text=True).stdout
    assert out.split()[-1] == "False"
