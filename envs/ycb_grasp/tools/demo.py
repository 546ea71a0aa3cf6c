"""A short visible demo of YCBGrasp-v0 (``ycb-grasp demo``): the scripted grasp from ground-truth poses.

Each episode resets a seeded scene, hands the target's ground-truth pose in the camera frame
(and the other objects', for a clutter-aware choice) to
:class:`ycb_grasp.policies.scripted.ScriptedGraspPolicy`, and runs it:

* ``control_mode="ee_delta"`` (default): the policy drives the gripper step by step (approach,
  descend, close, lift, hold) until the episode ends; every ``frame_every``-th camera frame
  goes into the GIF, at the simulated speed.
* ``control_mode="grasp"``: the planned grasp is one grasp-mode step (open, approach from
  above, descend, close, lift 0.2 m, hold 1 s); the GIF shows the view before and after it.

Per episode the first and the last frame are saved as PNGs, and all episodes go into one
half-size animated GIF (captioned with the target and the outcome). The results (success, lift, steps)
are returned.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
from PIL import Image, ImageDraw
from tqdm import tqdm

from ycb_grasp import ENV_ID
from ycb_grasp.choices import CAMERA_WH, CONTROL_MODES
from ycb_grasp.env import YCBGraspEnv
from ycb_grasp.policies.planner import NoGraspError
from ycb_grasp.policies.scripted import ScriptedGraspPolicy
from ycb_grasp.sim.robot import MAX_OPENING

#: How long the before/after frames of a grasp-mode episode are shown in the GIF.
GRASP_MODE_FRAME_MS = 1000
#: GIF frames are the camera frames scaled by this (keeps demo.gif around 1-2 MB); PNGs are full size.
GIF_SCALE = 0.5


@dataclass(frozen=True)
class DemoEpisode:
    """Result of one demo episode; ``images`` are the PNGs written (first frame, last frame)."""

    seed: int
    target: str
    objects: tuple[str, ...]
    success: bool
    lift: float  # target height gain at the end of the episode, m
    steps: int  # env steps taken (0 when no grasp was found)
    images: tuple[Path, Path]
    note: str = ""  # why nothing was tried (no grasp found), else empty


def _caption(image: np.ndarray, text: str) -> Image.Image:
    """A GIF frame: the image scaled by GIF_SCALE with a caption bar on top."""
    im = Image.fromarray(image)
    im = im.resize((max(1, round(im.width * GIF_SCALE)), max(1, round(im.height * GIF_SCALE))), Image.LANCZOS)
    draw = ImageDraw.Draw(im)
    draw.rectangle((0, 0, im.width, 18), fill=(0, 0, 0))
    draw.text((4, 3), text, fill=(255, 255, 255))
    return im


def _plan(policy: ScriptedGraspPolicy, u: YCBGraspEnv, control_mode: str) -> None:
    """Plan the episode's grasp from the ground-truth poses (camera frame) of the target and the others."""
    T = u.target_pose_cam()  # (4, 4) model -> camera
    others = [(P[:3, :3], P[:3, 3], u.object_models[i]) for i in u.active if i != u.target_index
              for P in [u.object_pose_cam(i)]]
    policy.reset(T[:3, :3], T[:3, 3], u.object_models[u.target_index], others,
                 opening=MAX_OPENING if control_mode == "grasp" else None)


def _run_episode(env: gym.Env, obs: dict, policy: ScriptedGraspPolicy, control_mode: str,
                 frame_every: int) -> tuple[list[np.ndarray], dict, int]:
    """(frames (H, W, 3) uint8, last info, steps) of one planned episode from its first observation."""
    frames = [env.render()]
    if control_mode == "grasp":
        _, _, _, _, info = env.step(policy.grasp_mode_action())
        return frames + [env.render()], info, 1
    steps, done = 0, False
    while not done:
        obs, _, terminated, truncated, info = env.step(policy.act(obs))
        steps += 1
        done = terminated or truncated
        if steps % frame_every == 0 or done:
            frames.append(env.render())
    return frames, info, steps


def run_demo(out: str | os.PathLike, episodes: int = 3, objects: Sequence[str | int] | None = None,
             num_objects: int | tuple[int, int] | None = None, seed: int = 0,
             camera_size: tuple[int, int] = CAMERA_WH, render_settings: str = "realistic",
             control_mode: str = "ee_delta", frame_every: int = 2, progressbar: bool = True) -> list[DemoEpisode]:
    """Run ``episodes`` episodes (seeds ``seed``, ``seed + 1``, ...) and save their frames in ``out``.

    Writes ``episode_<k>_before.png`` / ``episode_<k>_after.png`` (first and last frame) per
    episode and ``demo.gif`` (all kept frames, captioned). An episode whose target has no
    parallel-jaw grasp in its pose is reported (``note``) and counts as a failure.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if frame_every < 1:
        raise ValueError(f"frame_every must be >= 1, got {frame_every}")
    if control_mode not in CONTROL_MODES:
        raise ValueError(f"control_mode={control_mode!r} is not supported; use one of {list(CONTROL_MODES)}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    env = gym.make(ENV_ID, objects=None if objects is None else list(objects), num_objects=num_objects,
                   control_mode=control_mode, camera_size=camera_size, render_mode="rgb_array",
                   render_settings=render_settings)
    u: YCBGraspEnv = env.unwrapped
    policy = ScriptedGraspPolicy(env)
    results, gif, durations = [], [], []
    frame_ms = GRASP_MODE_FRAME_MS if control_mode == "grasp" else round(1000 * u.control_dt * frame_every)
    try:
        for k in tqdm(range(episodes), desc="demo", unit="episode", disable=not progressbar):
            obs, _ = env.reset(seed=seed + k)
            target = u.object_models[u.target_index].name
            note = ""
            try:
                _plan(policy, u, control_mode)
                frames, info, steps = _run_episode(env, obs, policy, control_mode, frame_every)
                success, lift = bool(info["success"]), float(info["lift"])
            except NoGraspError as err:
                frames, steps, success, lift, note = [env.render()] * 2, 0, False, 0.0, str(err)
            paths = (out / f"episode_{k:02d}_before.png", out / f"episode_{k:02d}_after.png")
            Image.fromarray(frames[0]).save(paths[0])
            Image.fromarray(frames[-1]).save(paths[1])
            outcome = "success" if success else "failure"
            gif += [_caption(f, f"episode {k} (seed {seed + k}): grasp {target}") for f in frames[:-1]]
            gif.append(_caption(frames[-1], f"episode {k}: {target} {outcome}, lifted {lift * 100:.1f} cm"))
            durations += [frame_ms] * (len(frames) - 1) + [max(frame_ms, GRASP_MODE_FRAME_MS)]
            results.append(DemoEpisode(seed=seed + k, target=target,
                                       objects=tuple(u.object_models[i].name for i in u.active),
                                       success=success, lift=lift, steps=steps, images=paths, note=note))
    finally:
        env.close()
    gif[0].save(out / "demo.gif", save_all=True, append_images=gif[1:], duration=durations, loop=0)
    return results
