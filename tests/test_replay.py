"""Replay videos (ycb_grasp.tools.replay): one seeded grasp-mode episode recorded and read back.

The MP4 is decoded with imageio's ffmpeg reader, independently of the writer. The overlays are
checked against the simulator: the green outline must trace the target's un-occluded segmentation
mask (``env.segmentation(only=...)``), and with 3 cm translation noise the magenta estimate must sit
away from it, shifted the way the estimate's projected origin is.
"""

from __future__ import annotations

import math
import shutil
import subprocess

import cv2
import gymnasium as gym
import imageio.v2 as imageio
import numpy as np
import pytest
from PIL import Image

import ycb_grasp
from ycb_grasp.policies.api import make_policy
from ycb_grasp.tools.replay import ReplayRecorder, project, video_path

SEED = 3
FPS, EVERY_S, HOLD_S = 10.0, 0.1, 1.0


def greenish(frame: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels of the truth overlay's colour after H.264 yuv420p."""
    f = frame.astype(np.int16)
    return f[..., 1] - np.maximum(f[..., 0], f[..., 2]) > 60


def magentaish(frame: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels of the estimate overlay's colour after H.264 yuv420p."""
    f = frame.astype(np.int16)
    return np.minimum(f[..., 0], f[..., 2]) - f[..., 1] > 60


def boundary(mask: np.ndarray) -> np.ndarray:
    """(H, W) bool: the one-pixel boundary of a bool mask."""
    m = mask.astype(np.uint8)
    return (m - cv2.erode(m, np.ones((3, 3), np.uint8))).astype(bool)


def near(pixels: np.ndarray, radius: int) -> np.ndarray:
    """``pixels`` (bool mask) dilated by ``radius`` px."""
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    return cv2.dilate(pixels.astype(np.uint8), k).astype(bool)


def coverage(line_pixels: np.ndarray, outline: np.ndarray, radius: int = 3) -> float:
    """Fraction of ``outline``'s pixels that have a ``line_pixels`` pixel within ``radius`` px."""
    return float((near(line_pixels, radius) & outline).sum() / max(1, outline.sum()))


def read_frames(path) -> tuple[list[np.ndarray], dict]:
    reader = imageio.get_reader(str(path), format="FFMPEG")
    try:
        return [np.asarray(f) for f in reader], reader.get_meta_data()
    finally:
        reader.close()


@pytest.fixture(scope="module")
def recorded(ycb_root, tmp_path_factory):
    """One recorded grasp-mode episode of the scripted policy on 3 cm noisy estimates."""
    env = gym.make(ycb_grasp.ENV_ID, obs_mode="pose", control_mode="grasp", estimator="noisy",
                   estimator_kwargs={"sigma_t": 0.03, "sigma_r": 5.0, "seed": 1},
                   objects=["mug", "sugar_box", "tomato_soup_can"], num_objects=2)
    u = env.unwrapped
    obs, info = env.reset(seed=SEED, options={"target": "mug"})
    assert u.target_estimate is not None
    first = u.render_camera()
    truth_mask = u.segmentation(only=[u.target_obj_id]) == u.target_obj_id
    T = u.target_pose_cam()
    shift = (project(u.target_estimate.t, u.K) - project(T[:3, 3], u.K))[0]

    path = video_path(tmp_path_factory.mktemp("run"), 0)
    recorder = ReplayRecorder(path, fps=FPS, every_s=EVERY_S, hold_s=HOLD_S)
    hooks_before = list(u.world.step_hooks)
    t0 = u.world.data.time
    recorder.start(env)
    hooks_during = list(u.world.step_hooks)
    policy = make_policy("scripted")
    policy.reset(env, obs)
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(policy.act(obs))
        done = terminated or truncated
    elapsed = u.world.data.time - t0
    record = {"success": bool(info["success"]), "failure": None if info["success"] else "not_lifted",
              "lift": info["lift"], "add": info["target_add"], "add_s": info["target_add_s"]}
    written = recorder.finish(record)
    frames, meta = read_frames(written)
    yield dict(env=env, path=path, written=written, recorder=recorder, frames=frames, meta=meta, first=first,
               truth_mask=truth_mask, shift=shift, elapsed=elapsed, hooks_before=hooks_before,
               hooks_during=hooks_during, hooks_after=list(u.world.step_hooks))
    env.close()


def test_video_path_layout(tmp_path):
    assert video_path(tmp_path, 7) == tmp_path / "videos" / "episode_0007.mp4"
    with pytest.raises(ValueError, match="episode_index"):
        video_path(tmp_path, -1)


def test_the_video_is_h264_at_the_camera_size_with_a_frame_per_step_of_simulated_time(recorded):
    frames, meta = recorded["frames"], recorded["meta"]
    assert recorded["written"] == recorded["path"] and recorded["path"].is_file()
    assert not recorded["recorder"].partial_path.exists()
    assert meta["codec"] == "h264" and meta["pix_fmt"].startswith("yuv420p") and meta["fps"] == FPS
    data = recorded["path"].read_bytes()
    assert 0 <= data.find(b"moov") < data.find(b"mdat")  # +faststart: a browser plays it while loading
    assert all(f.shape == (480, 640, 3) for f in frames)
    held = round(HOLD_S * FPS)
    expected = 2 * held + math.floor(recorded["elapsed"] / EVERY_S + 1e-6)
    assert recorded["elapsed"] > 1.0  # a grasp primitive: approach, close, lift, hold
    assert abs(len(frames) - expected) <= 1, (len(frames), expected)
    # the estimator's image is held, then the scene moves (the gripper comes in)
    first = [f.astype(np.int16) for f in frames[:held]]
    assert max(np.abs(f - first[0]).mean() for f in first) < 1.0
    assert np.abs(frames[len(frames) // 2].astype(np.int16) - first[0]).mean() > 2.0
    # the held first frame is the camera image the estimator saw, under the overlays
    clean = ~near(greenish(frames[0]) | magentaish(frames[0]), 4)
    clean[:60, :160] = clean[-80:, :] = False  # legend and caption
    assert np.abs(frames[0].astype(np.int16) - recorded["first"])[clean].mean() < 4.0
    # the end card's caption (outcome, errors) is three lines tall; the running caption one
    band = slice(480 - 56, 480 - 40)
    assert frames[-1][band].mean() < 0.7 * frames[held + 2][band].mean()


def test_the_truth_outline_traces_the_target_and_the_noisy_estimate_sits_elsewhere(recorded):
    frame, truth = recorded["frames"][0], boundary(recorded["truth_mask"])
    green, magenta = greenish(frame), magentaish(frame)
    assert truth.sum() > 100
    assert coverage(greenish(recorded["first"]), truth) < 0.1  # not in the scene itself
    assert coverage(green, truth) > 0.7
    assert (near(truth, 3) & green).sum() > 0.5 * green.sum()  # the rest: the axes, inside
    # the estimate is 3 cm off: its outline leaves the target's, shifted like its projected origin
    shift = recorded["shift"]
    assert np.linalg.norm(shift) > 15.0, shift
    assert magenta.sum() > 0.5 * green.sum()
    assert coverage(magenta, truth) < 0.5
    centroid = lambda m: np.array(np.nonzero(m)[::-1], dtype=np.float64).mean(axis=1)  # noqa: E731 (u, v)
    moved = centroid(magenta) - centroid(green)
    assert np.linalg.norm(moved - shift) < 0.5 * np.linalg.norm(shift), (moved, shift)


def test_the_hook_is_registered_while_recording_and_removed_after(recorded, tmp_path):
    before, during, after = recorded["hooks_before"], recorded["hooks_during"], recorded["hooks_after"]
    assert len(during) == len(before) + 1 and after == before
    env = recorded["env"]
    recorder = ReplayRecorder(tmp_path / "aborted.mp4")
    recorder.start(env)
    assert recorder.recording and recorder.partial_path.exists()
    with pytest.raises(RuntimeError, match="already recording"):
        recorder.start(env)
    recorder.abort()
    assert env.unwrapped.world.step_hooks == before
    assert not recorder.partial_path.exists() and not (tmp_path / "aborted.mp4").exists()
    with pytest.raises(RuntimeError, match="not recording"):
        recorder.finish()
    with pytest.raises(ValueError, match="boom"), ReplayRecorder(tmp_path / "ctx.mp4") as rec:
        rec.start(env)
        raise ValueError("boom")
    assert env.unwrapped.world.step_hooks == before and not rec.partial_path.exists()


@pytest.mark.parametrize("kwargs, message", [
    ({"path": "replay.avi"}, r"\.mp4"),
    ({"fps": 0}, "fps"),
    ({"fps": float("nan")}, "fps"),
    ({"fps": "fast"}, "fps"),
    ({"every_s": -0.1}, "every_s"),
    ({"hold_s": -1}, "hold_s"),
    ({"scale": 1.5}, "scale"),
])
def test_bad_arguments_are_refused(tmp_path, kwargs, message):
    kwargs = {"path": tmp_path / "v.mp4", **kwargs}
    with pytest.raises(ValueError, match=message):
        ReplayRecorder(**kwargs)


def test_bad_paths_and_envs_are_refused(recorded, tmp_path):
    (tmp_path / "folder.mp4").mkdir()
    with pytest.raises(ValueError, match="is a folder"):
        ReplayRecorder(tmp_path / "folder.mp4")
    (tmp_path / "file").write_text("not a folder")
    recorder = ReplayRecorder(tmp_path / "file" / "v.mp4")
    with pytest.raises(RuntimeError, match="cannot create the folder"):
        recorder.start(recorded["env"])
    assert not recorder.recording and recorded["env"].unwrapped.world.step_hooks == recorded["hooks_before"]
    with pytest.raises(ValueError, match="YCBGrasp-v0"):
        ReplayRecorder(tmp_path / "v.mp4").start(object())


def test_a_reduced_scale_writes_smaller_even_frames(recorded, tmp_path):
    recorder = ReplayRecorder(tmp_path / "small.mp4", hold_s=0.2, scale=0.33)
    recorder.start(recorded["env"])
    frames, _ = read_frames(recorder.finish(None))
    assert len(frames) == 4 and all(f.shape == (158, 212, 3) for f in frames)


def test_a_frame_for_every_interval_of_simulated_time_however_the_physics_is_chunked(recorded, tmp_path):
    """Two 0.1 s simulate() calls at every_s=0.05 give two frames each; 20 ms calls one per 0.05 s."""
    world = recorded["env"].unwrapped.world
    steps = lambda seconds: round(seconds / world.model.opt.timestep)  # noqa: E731
    recorder = ReplayRecorder(tmp_path / "chunks.mp4", fps=20, every_s=0.05, hold_s=0.05, scale=0.25)
    recorder.start(recorded["env"])
    for seconds in (0.1, 0.1, 0.02, 0.02, 0.02):  # the last crosses 0.25 s
        world.simulate(steps(seconds))
    assert recorder.frames == 1 + 2 + 2 + 1
    frames, meta = read_frames(recorder.finish(None))
    assert len(frames) == 1 + 2 + 2 + 1 + 1 and meta["fps"] == 20


PAGE = ('<html><body style="margin:0;background:#fff">'
        '<video src="{src}" preload="auto" muted style="display:block"></video></body></html>')


def test_chromium_shows_the_first_frame(recorded, tmp_path):
    """A browser decodes the MP4: headless Chromium's screenshot of a page with the video is its first frame."""
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("chromium is not installed (the CI script installs Debian's package)")
    page, shot = tmp_path / "page.html", tmp_path / "shot.png"
    page.write_text(PAGE.format(src=recorded["path"].as_uri()))
    result = subprocess.run(
        [chromium, "--headless", "--no-sandbox", "--allow-file-access-from-files", "--hide-scrollbars",
         f"--user-data-dir={tmp_path / 'profile'}", "--window-size=640,480", "--virtual-time-budget=3000",
         f"--screenshot={shot}", page.as_uri()], capture_output=True, text=True, timeout=90)
    assert shot.is_file(), result.stderr[-2000:]
    seen = np.asarray(Image.open(shot).convert("RGB"), dtype=np.int16)
    assert seen.shape == (480, 640, 3)
    assert np.abs(seen - recorded["frames"][0]).mean() < 6.0  # a page without the video is white: ~150


def test_the_end_caption_reads_the_record():
    from ycb_grasp.tools.replay import outcome_lines

    assert outcome_lines({"success": True, "lift": 0.2, "add": 0.0151, "add_s": 0.0074}) == [
        "SUCCESS | lift 200 mm", "ADD 15.1 mm | ADD-S 7.4 mm"]
    assert outcome_lines({"success": False, "failure": "missed", "add": None, "add_s": None}) == [
        "FAILED: missed", "target not detected"]
    assert outcome_lines({"success": False, "failure": "no_grasp", "detail": "no candidate fits"}) == [
        "FAILED: no_grasp (no candidate fits)"]
    assert outcome_lines(None) == [] and outcome_lines({"add": 0.01}) == ["ADD 10.0 mm"]
