"""Why a pick failed, read from the simulation: what the gripper touched, and when.

:class:`ContactLog` is a :attr:`World.step_hooks <ycb_grasp.sim.world.World.step_hooks>`
observer: after every ``simulate`` call (each 0.1 s control step in ``ee_delta`` mode, every
20 ms of the grasp primitive) it reads the gripper's contacts and remembers whether the target
has been held (both pads on it) and whether the gripper touched another object before that.
:meth:`ContactLog.cause` turns this into one of :data:`FAILURES`.

Causes (a record's ``failure``; null on success):

* ``missed``: the estimator did not return the target;
* ``no_grasp``: the planner found no grasp on the estimate that it considers collision-free;
* ``unreachable``: the planned grasp lies outside the gripper's range (e.g. grasp mode's box);
* ``collision``: before the target was ever held, the gripper touched another object;
* ``pose_off``: the jaw closed without holding the target and touched nothing else first
  (the estimate put the grasp beside the object, or the object moved away);
* ``slip``: the target was held, and touched nothing else first, but was lost during the lift or
  hold, or never lifted high enough (a finger that stalls on a neighbour while descending and then
  closes on the target too high is a ``collision``);
* ``physics_error``: the simulation went unstable (the episode was truncated).

The first three are decided before the gripper moves (by the runner), the rest from the log.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ycb_grasp.sim.world import World

FAILURES = ("missed", "no_grasp", "unreachable", "collision", "pose_off", "slip", "physics_error")


class ContactLog:
    """The gripper's contacts over one episode with ``target`` (an object index)."""

    keep_on_copy = True  # a pickled env's world keeps observing for its task

    def __init__(self) -> None:
        self.reset(-1)

    def reset(self, target: int) -> None:
        """Start an episode with the target object index ``target``."""
        self.target = target
        self.held = False  # both pads touched the target at some point
        self.collided_with: int | None = None  # first other object the gripper touched before a hold

    def __call__(self, world: World) -> None:
        c = world.gripper.contacts(world.data)
        if self.target in c.left_pad and self.target in c.right_pad:
            self.held = True
        elif not self.held and self.collided_with is None:
            others = sorted(c.gripper - {self.target})
            if others:
                self.collided_with = others[0]

    def cause(self, success: bool, physics_error: str | None) -> str | None:
        """The failure cause of the episode so far (None on success)."""
        if success:
            return None
        if physics_error is not None:
            return "physics_error"
        if self.collided_with is not None:  # touched before any hold: the hold that may follow is not clean
            return "collision"
        return "slip" if self.held else "pose_off"
