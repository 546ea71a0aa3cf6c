"""``ycb-grasp bench`` and ``ycb-grasp demo`` end to end, with tiny settings."""

import math
import re

import numpy as np
import pytest
from PIL import Image

from ycb_grasp.cli import USER_ERROR_EXIT, main

BENCH_ROWS = ["physics steps/s", "env steps/s (state obs)", "reset ms (median)", "env steps/s (rgb obs 160x120)",
              "render ms/frame (fast)", "render ms/frame (realistic)"]


def _table_rows(text):
    """{measurement: cells} of the Markdown table's body rows."""
    lines = [ln for ln in text.splitlines() if ln.startswith("| ") and not ln.startswith("| measurement")]
    return {cells[0]: cells[1:] for cells in ([c.strip() for c in ln.strip("|").split("|")] for ln in lines)}


def test_bench_prints_and_writes_the_table(ycb_root, tmp_path, capsys):
    out = tmp_path / "results" / "speed.md"
    rc = main(["bench", "--episodes", "1", "--steps", "2", "--frames", "2", "--objects", "061_foam_brick",
               "004_sugar_box", "--camera-size", "160", "120", "--out", str(out), "--no-progress"])
    assert rc == 0
    text = out.read_text()
    assert text in capsys.readouterr().out
    rows = _table_rows(text)
    assert list(rows) == BENCH_ROWS
    for name, (env, bare, ratio, load) in rows.items():
        env_value, bare_value = float(env.split()[0]), float(bare.split()[0])
        assert env_value > 0 and bare_value > 0, name
        assert math.isfinite(float(ratio)) and float(ratio) > 0, name
        assert float(load) >= 0, name
    assert "Load average (1/5/15 min)" in text and "`realistic` costs" in text


def test_bench_rejects_bad_settings(ycb_root, capsys):
    assert main(["bench", "--frames", "0", "--no-progress"]) == USER_ERROR_EXIT
    assert "frames must be >= 1" in capsys.readouterr().err


@pytest.mark.parametrize("control", ["ee_delta", "grasp"])
def test_demo_writes_frames_and_reports_success(ycb_root, tmp_path, capsys, control):
    rc = main(["demo", "--episodes", "1", "--objects", "061_foam_brick", "--num-objects", "1", "1",
               "--camera-size", "160", "120", "--render-quality", "fast", "--control", control, "--frame-every", "10",
               "--out", str(tmp_path), "--no-progress"])
    assert rc == 0
    stdout = capsys.readouterr().out
    match = re.search(r"episode 0 \(seed 0\): target 061_foam_brick among 1 objects: success, lifted ([0-9.]+) cm "
                      r"in (\d+) steps", stdout)
    assert match, stdout
    assert float(match.group(1)) >= 10.0  # the success rule: lifted >= 0.10 m
    steps = int(match.group(2))
    assert "success 1/1" in stdout
    frames = []
    for name in ("episode_00_before.png", "episode_00_after.png"):
        with Image.open(tmp_path / name) as im:
            assert im.size == (160, 120) and im.mode == "RGB"
            frames.append(np.asarray(im))
    assert np.abs(frames[0].astype(int) - frames[1]).max() > 50  # the brick was lifted off the table
    with Image.open(tmp_path / "demo.gif") as gif:
        # first frame + every 10th step + the last step (ee_delta); before + after (grasp mode). Pillow merges
        # identical consecutive frames (e.g. while the gripper is out of view) and adds up their durations.
        expected = 2 if control == "grasp" else 1 + steps // 10 + (steps % 10 != 0)
        frame_ms = 1000  # ee_delta: 10 steps of 0.1 s per frame; grasp mode: 1 s per frame (GRASP_MODE_FRAME_MS)
        durations = []
        for i in range(gif.n_frames):
            gif.seek(i)
            durations.append(gif.info["duration"])
        assert 2 <= gif.n_frames <= expected and gif.size == (80, 60)
        assert sum(durations) == (expected - 1) * frame_ms + 1000  # the last frame shows for at least 1 s


@pytest.mark.parametrize("argv", [["evaluate", "--estimator", "oracle", "--episodes", "1"],
                                  ["render-dataset", "--images", "1"], ["demo", "--episodes", "1"]],
                         ids=["evaluate", "render-dataset", "demo"])
def test_an_unusable_out_folder_is_named_by_its_flag(tmp_path, capsys, argv):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    assert main([*argv, "--out", str(blocker / "results")]) == 2
    err = capsys.readouterr().err
    assert f"--out {blocker / 'results'}" in err and "is a file" in err
    assert main([*argv, "--out", str(blocker)]) == 2
    assert "a file is there, not a folder" in capsys.readouterr().err
