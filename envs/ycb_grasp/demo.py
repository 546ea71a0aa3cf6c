"""A short visible demo of YCBGrasp-v0 (``ycb-grasp demo``): grasp-mode episodes from ground-truth poses.

Each episode resets a seeded scene, plans a top-down grasp of the target from its ground-truth
pose (:func:`top_down_grasp`), executes it with one ``grasp``-mode step (open, approach from
above, descend, close, lift 0.2 m, hold 1 s) and saves the camera view before and after the
grasp as PNGs plus one animated GIF of all episodes. The result of each episode (success,
lift) is returned and printed.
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
from ycb_grasp.env import YCBGraspEnv

#: TCP height rules of the top-down grasp (metres above the table): pads at least 3.5 cm below the
#: object's top, at most half-way up plus 2 cm, never below the lowest reachable 2.2 cm.
MIN_TCP_HEIGHT, BELOW_TOP, ABOVE_MIDDLE = 0.022, 0.035, 0.02
GIF_FRAME_MS = 1000


def top_down_grasp(env: YCBGraspEnv) -> tuple[float, float, float, float]:
    """A vertical grasp of the target across its narrowest horizontal width, from its ground-truth pose.

    The model's vertices are moved to the world (= table) frame; the fingers close along the
    minor principal axis of their horizontal footprint, centred on the footprint's extent along
    that axis. Returns (x, y) of the TCP (m, table frame), yaw (rad; yaw 0 closes the fingers
    along world y) and the TCP height above the table (m), the arguments of
    ``env.grasp_action``.
    """
    i = env.target_index
    T = env.object_pose_world(i)  # (4, 4) model -> world
    pts = env.object_models[i].vertices @ T[:3, :3].T + T[:3, 3]  # (V, 3) world, m
    c = pts[:, :2].mean(0)
    _, vecs = np.linalg.eigh(np.cov((pts[:, :2] - c).T))
    minor = vecs[:, 0]  # eigenvalues ascend: the direction of the narrowest spread
    ext = (pts[:, :2] - c) @ minor
    centre = c + minor * (ext.max() + ext.min()) / 2
    top = pts[:, 2].max() - env.table_height
    height = max(MIN_TCP_HEIGHT, min(top - BELOW_TOP, top / 2 + ABOVE_MIDDLE))
    return float(centre[0]), float(centre[1]), float(np.arctan2(minor[1], minor[0]) - np.pi / 2), float(height)


@dataclass(frozen=True)
class DemoEpisode:
    """Result of one demo episode; ``images`` are the PNGs written (before, after)."""

    seed: int
    target: str
    objects: tuple[str, ...]
    success: bool
    lift: float  # target height gain at the end of the grasp, m
    images: tuple[Path, Path]


def _caption(image: np.ndarray, text: str) -> Image.Image:
    im = Image.fromarray(image)
    draw = ImageDraw.Draw(im)
    draw.rectangle((0, 0, im.width, 18), fill=(0, 0, 0))
    draw.text((4, 3), text, fill=(255, 255, 255))
    return im


def run_demo(out: str | os.PathLike, episodes: int = 3, objects: Sequence[str | int] | None = None,
             num_objects: int | tuple[int, int] | None = None, seed: int = 0,
             camera_size: tuple[int, int] = (640, 480), render_settings: str = "realistic",
             progressbar: bool = True) -> list[DemoEpisode]:
    """Run ``episodes`` grasp-mode episodes (seeds ``seed``, ``seed + 1``, ...) and save their frames in ``out``.

    Writes ``episode_<k>_before.png`` / ``episode_<k>_after.png`` per episode and ``demo.gif``
    (all frames, captioned with the target and the outcome).
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    env = gym.make(ENV_ID, objects=None if objects is None else list(objects), num_objects=num_objects,
                   control_mode="grasp", camera_size=camera_size, render_mode="rgb_array",
                   render_settings=render_settings)
    u: YCBGraspEnv = env.unwrapped
    results, gif = [], []
    try:
        for k in tqdm(range(episodes), desc="demo", unit="episode", disable=not progressbar):
            env.reset(seed=seed + k)
            target = u.object_models[u.target_index].name
            before = env.render()
            _, _, _, _, info = env.step(u.grasp_action(*top_down_grasp(u)))
            after = env.render()
            outcome = "success" if info["success"] else "failure"
            paths = (out / f"episode_{k:02d}_before.png", out / f"episode_{k:02d}_after.png")
            Image.fromarray(before).save(paths[0])
            Image.fromarray(after).save(paths[1])
            gif += [_caption(before, f"episode {k} (seed {seed + k}): grasp {target}"),
                    _caption(after, f"episode {k}: {target} {outcome}, lifted {info['lift'] * 100:.1f} cm")]
            results.append(DemoEpisode(seed=seed + k, target=target,
                                       objects=tuple(u.object_models[i].name for i in u.active),
                                       success=bool(info["success"]), lift=float(info["lift"]), images=paths))
    finally:
        env.close()
    gif[0].save(out / "demo.gif", save_all=True, append_images=gif[1:], duration=GIF_FRAME_MS, loop=0)
    return results
