"""Render the wrist camera's view at a pre-grasp pose to a PNG and time its frames.

    MUJOCO_GL=egl python examples/wrist_view.py                              # -> ./wrist_view.png
    MUJOCO_GL=egl python examples/wrist_view.py --out assets/wrist_view.png  # the picture of docs/env.md

Drives the open hand (yaw 0, jaw 0.12 m) to 0.2 m above the target's centre in a seeded 5-object scene,
then saves the fixed camera's view (left) beside the wrist camera's (right), both 320x240, "realistic"
preset, as a 256-colour PNG. It prints the median ms/frame of the fixed camera (640x480) and of the
wrist camera at 640x480 and 320x240 with the "fast" preset, timed in turns on the same scene.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from PIL import Image

from ycb_grasp.env import YCBGraspEnv

SCENE = ["003_cracker_box", "005_tomato_soup_can", "006_mustard_bottle", "010_potted_meat_can", "061_foam_brick"]


def pregrasp(env: YCBGraspEnv, height: float = 0.2, steps: int = 30) -> None:
    """Drive the open hand to ``height`` m above the target's centre (ee_delta steps, yaw 0)."""
    centre = env.object_pose_world(env.target_index)[:3, 3]
    for _ in range(steps):
        env.step(env.action_towards(centre + [0.0, 0.0, height], 0.0, 0.12))


def median_ms(render, frames: int) -> float:
    render()  # warm-up: creates the GL context
    times = []
    for _ in range(frames):
        t0 = time.perf_counter()
        render()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="wrist_view.png", help="PNG path (default: wrist_view.png in the current folder)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--frames", type=int, default=30, help="frames timed per camera")
    args = ap.parse_args()

    env = YCBGraspEnv(objects=SCENE, num_objects=5, camera_size=(320, 240), render_settings="realistic",
                      wrist_camera=True, target="005_tomato_soup_can")
    env.reset(seed=args.seed)
    pregrasp(env)
    picture = Image.fromarray(np.concatenate([env.render_camera(), env.render_wrist()], axis=1))
    picture.quantize(256, dither=Image.Dither.NONE).save(args.out, optimize=True)  # a 256-colour PNG, ~40 kB
    print(f"saved {args.out}: target {env.object_models[env.target_index].name}, "
          f"TCP {np.round(env.gripper_state().pos, 3).tolist()} m")
    env.close()

    for wrist_size in ((640, 480), (320, 240)):
        env = YCBGraspEnv(objects=SCENE, num_objects=5, wrist_camera=True, wrist_camera_size=wrist_size)
        env.reset(seed=args.seed)
        pregrasp(env)
        main_ms, wrist_ms = [], []
        for _ in range(3):  # in turns, so both see the same load
            main_ms.append(median_ms(env.render_camera, args.frames // 3))
            wrist_ms.append(median_ms(env.render_wrist, args.frames // 3))
        print(f"fast preset, {len(env.active)} objects: fixed camera 640x480 {np.median(main_ms):.1f} ms/frame, "
              f"wrist camera {wrist_size[0]}x{wrist_size[1]} {np.median(wrist_ms):.1f} ms/frame")
        env.close()


if __name__ == "__main__":
    main()
