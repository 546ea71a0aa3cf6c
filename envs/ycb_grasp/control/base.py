"""The controller interface: one class per control mode, owning its action space and its step.

A controller turns a (clipped, finite) action into gripper commands and physics steps on a
:class:`~ycb_grasp.sim.world.World`, and reports the simulated time it ran to the task
(:meth:`Task.track`), which keeps the success clock. It returns the physics error that ended
the step, or None. Controllers are registered by mode in :data:`ycb_grasp.control.CONTROLLERS`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar, Protocol

import numpy as np
from gymnasium import spaces

from ycb_grasp.sim.world import World


class Task(Protocol):
    """What a controller needs of the task: the target and the success clock."""

    target_index: int
    success: bool
    hold_time_required: float

    def track(self, dt: float) -> bool:
        """Count ``dt`` s of simulated time towards success; True once succeeded."""
        ...


class Controller(ABC):
    """One control mode. Subclasses set ``mode``, ``action_space`` (a Box in [-1, 1]) and
    ``ends_episode`` (True when one step is the whole episode, as a grasp primitive)."""

    mode: ClassVar[str]
    ends_episode: ClassVar[bool] = False
    action_space: spaces.Box

    @abstractmethod
    def step(self, world: World, task: Task, action: np.ndarray) -> str | None:
        """Apply ``action`` (shape ``action_space.shape``, in [-1, 1]); the physics error or None."""
