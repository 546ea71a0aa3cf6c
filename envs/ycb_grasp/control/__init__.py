"""Control modes: one :class:`~ycb_grasp.control.base.Controller` class per mode, owning its
action space and its step (as ManiSkill's controllers per control mode).

* ``ee_delta`` (:class:`~ycb_grasp.control.ee_delta.EEDeltaController`): end-effector deltas at 10 Hz.
* ``grasp`` (:class:`~ycb_grasp.control.grasp.GraspController`): one action = one top-down grasp.

:data:`CONTROL_MODES` is the one list of modes the env, the CLIs and the docs read.
"""

from __future__ import annotations

from ycb_grasp.control.base import Controller
from ycb_grasp.control.ee_delta import EEDeltaController
from ycb_grasp.control.grasp import GraspController

CONTROLLERS: dict[str, type[Controller]] = {c.mode: c for c in (EEDeltaController, GraspController)}
CONTROL_MODES: tuple[str, ...] = tuple(CONTROLLERS)


def make_controller(mode: str) -> Controller:
    """The controller of ``mode`` (one of :data:`CONTROL_MODES`).

    Raises:
        ValueError: an unknown mode.
    """
    if mode not in CONTROLLERS:
        raise ValueError(f"control_mode={mode!r} is not supported; use one of {list(CONTROL_MODES)}")
    return CONTROLLERS[mode]()
