"""Render the YCBGrasp camera view to a PNG and time both render presets.

    MUJOCO_GL=egl python examples/camera_view.py                                # -> ./camera_view.png
    MUJOCO_GL=egl python examples/camera_view.py --out assets/camera_view.png   # the README's picture

Saves the view of a seeded 5-object scene with the "realistic" preset and prints the mean
ms/frame of ``env.render()`` (640x480, RGB) for the "fast" and "realistic" presets on the
same scene.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from PIL import Image

from ycb_grasp.env import YCBGraspEnv

SCENE = ["003_cracker_box", "006_mustard_bottle", "025_mug", "035_power_drill", "061_foam_brick",
         "005_tomato_soup_can", "011_banana", "024_bowl"]


def time_render(env: YCBGraspEnv, frames: int) -> float:
    """Mean ms per rendered frame (after one warm-up frame that creates the GL context)."""
    env.render()
    t0 = time.perf_counter()
    for _ in range(frames):
        env.render()
    return (time.perf_counter() - t0) / frames * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="camera_view.png",
                    help="PNG path for the realistic view (default: camera_view.png in the current folder)")
    ap.add_argument("--seed", type=int, default=6)
    ap.add_argument("--frames", type=int, default=20, help="frames timed per preset")
    args = ap.parse_args()
    for preset in ("fast", "realistic"):
        env = YCBGraspEnv(objects=SCENE, num_objects=5, render_mode="rgb_array", render_settings=preset)
        env.reset(seed=args.seed)
        ms = time_render(env, args.frames)
        print(f"{preset:>9}: {ms:6.1f} ms/frame (640x480, {len(env.active)} objects, {env.render_settings})")
        if preset == "realistic":
            image = env.render()
            assert image.dtype == np.uint8 and image.shape == (480, 640, 3)
            Image.fromarray(image).save(args.out)
            print(f"saved {args.out}: " + ", ".join(env.object_models[i].name for i in env.active))
        env.close()


if __name__ == "__main__":
    main()
