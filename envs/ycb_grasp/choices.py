"""The names of the env's choices, in one place: the env validates against them, the CLIs offer
them and the docs list them. Cheap to import (no MuJoCo, no torch), so ``--help`` stays fast.

The implementations are keyed by these names: controllers in :mod:`ycb_grasp.control`, render
presets in :class:`ycb_grasp.sim.scene.RenderSettings`, observation builders in
:mod:`ycb_grasp.observations`, rewards in :mod:`ycb_grasp.tasks.pick`, scenarios in
:mod:`ycb_grasp.tasks.scenarios`.
"""

from __future__ import annotations

from ycb_grasp.sim.camera import YCBV_WH

#: ``control_mode``: end-effector deltas at 10 Hz, or one top-down grasp primitive per episode.
CONTROL_MODES: tuple[str, ...] = ("ee_delta", "grasp")
#: ``obs_mode``: ground-truth object slots, the camera image, or a pose estimator's slots.
OBS_MODES: tuple[str, ...] = ("state", "rgb", "pose")
#: ``reward_mode``.
REWARD_MODES: tuple[str, ...] = ("sparse", "dense")
#: ``render_settings`` presets: no shadows or MSAA (fast software rendering), or both.
RENDER_PRESETS: tuple[str, ...] = ("fast", "realistic")
#: ``spawn_orientation``: resting poses with a uniform yaw, or random orientations that tumble to rest.
SPAWN_ORIENTATIONS: tuple[str, ...] = ("resting", "random")
#: Built-in ``scenario`` presets (:mod:`ycb_grasp.tasks.scenarios`; plugins add more).
SCENARIOS: tuple[str, ...] = ("pick", "clutter", "shift")
#: ``ordering`` of ``YCBClear-v0`` (:mod:`ycb_grasp.tasks.clear`): which object each attempt targets.
CLEAR_ORDERINGS: tuple[str, ...] = ("nearest_first", "random", "policy")
#: The env's cameras: the fixed one that ``obs_mode`` reads (``"scene"``) and the hand's (``"wrist"``).
CAMERAS: tuple[str, ...] = ("scene", "wrist")
#: Default camera image (W, H), pixels: the YCB-Video camera's.
CAMERA_WH: tuple[int, int] = YCBV_WH
