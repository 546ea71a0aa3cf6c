"""Control modes: one :class:`~ycb_grasp.control.base.Controller` class per mode, owning its
action space and its step (as ManiSkill's controllers per control mode).

* ``ee_delta`` (:class:`~ycb_grasp.control.ee_delta.EEDeltaController`): end-effector deltas at 10 Hz.
* ``grasp`` (:class:`~ycb_grasp.control.grasp.GraspController`): one action = one top-down grasp.

:data:`CONTROLLERS` holds one class per name of :data:`ycb_grasp.choices.CONTROL_MODES`.
"""

from __future__ import annotations

from ycb_grasp.choices import CONTROL_MODES
from ycb_grasp.control.base import Controller
from ycb_grasp.control.ee_delta import EEDeltaController
from ycb_grasp.control.grasp import GraspController

CONTROLLERS: dict[str, type[Controller]] = {c.mode: c for c in (EEDeltaController, GraspController)}
if tuple(CONTROLLERS) != CONTROL_MODES:
    raise ImportError(f"controllers {list(CONTROLLERS)} do not match ycb_grasp.choices.CONTROL_MODES {list(CONTROL_MODES)}")


def make_controller(mode: str) -> Controller:
    """The controller of ``mode`` (one of :data:`CONTROL_MODES`).

    Raises:
        ValueError: an unknown mode.
    """
    if mode not in CONTROLLERS:
        raise ValueError(f"control_mode={mode!r} is not supported; use one of {list(CONTROL_MODES)}")
    return CONTROLLERS[mode]()
