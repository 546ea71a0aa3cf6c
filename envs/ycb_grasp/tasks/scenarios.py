"""Scenarios: named, registered presets of the pick task that make the benchmark discriminate.

A :class:`Scenario` fixes what a plain ``YCBGrasp-v0`` leaves open: how many objects, how they
are packed (:class:`~ycb_grasp.sim.spawn.SpawnArea`), how the camera and lights depart from the
training renders (:class:`~ycb_grasp.sim.randomization.ViewShift`) and what the camera sensor
adds (:class:`~ycb_grasp.sim.sensor.ImageCorruption`). ``gym.make("YCBGrasp-v0", scenario=NAME)``
and ``ycb-grasp evaluate --scenario NAME`` apply one; the env's own keyword arguments override it.

Built in (entry-point group :data:`ENTRY_POINT_GROUP`, like estimators and policies):

* ``pick``: the default task: 1-5 resting objects on the full spawn box, nominal camera, clean
  images (the same episodes as an env made without a scenario).
* ``clutter``: 6-10 objects piled into a 0.20 x 0.24 m area: the target rests on the table with
  2 cm around its footprint free of other footprints when dropped, the others fill the table and
  land on each other (:func:`~ycb_grasp.sim.spawn.sample_pile`); a settled pile in which an
  object lies on or leans over the target is drawn again, so the target stays uncovered from
  above but is often partly hidden from the camera, and the grasp must avoid its neighbours.
* ``shift``: the ``pick`` scenes seen by a camera moved 1.5-3 cm and turned 1.5-3 degrees from
  its nominal pose, under lights at 0.3-0.5x or 1.5-2x intensity moved 0.3-0.5 m (training:
  1 cm, 1 degree, 0.6-1.3x, 0.25 m), with motion blur (3-9 px), white balance (R, B gains
  0.8-1.2), sensor noise (sigma 3-8 grey levels) and JPEG artefacts (quality 25-60).

A third-party scenario registers a factory returning a :class:`Scenario`::

    [project.entry-points."ycb_grasp.scenarios"]
    my-scenario = "my_package.scenarios:my_scenario"
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ycb_grasp.choices import SCENARIOS
from ycb_grasp.plugins import PluginRegistry
from ycb_grasp.sim.randomization import ViewShift
from ycb_grasp.sim.sensor import ImageCorruption
from ycb_grasp.sim.spawn import SpawnArea

ENTRY_POINT_GROUP = "ycb_grasp.scenarios"
#: The clutter scenario's packing (table frame, metres).
CLUTTER_AREA = SpawnArea(x=(-0.12, 0.08), y=(-0.12, 0.12), margin=0.003, pile=True, clearance=0.02)


@dataclass(frozen=True)
class Scenario:
    """A preset of the pick task. Fields left None keep the env's defaults.

    Attributes:
        name: the registered name (recorded with every episode).
        description: one line for listings.
        num_objects: inclusive (lo, hi) objects per scene (at most
            :data:`ycb_grasp.tasks.pick.MAX_OBJECTS`).
        spawn_area: where and how the objects are dropped.
        view_shift: the camera and lights beyond domain randomisation's ranges, per episode.
        image_corruption: the camera sensor's corruptions, per episode.
    """

    name: str
    description: str
    num_objects: tuple[int, int] | None = None
    spawn_area: SpawnArea | None = None
    view_shift: ViewShift | None = None
    image_corruption: ImageCorruption | None = None


def pick() -> Scenario:
    return Scenario("pick", "1-5 resting objects, nominal camera, clean images (the default task)")


def clutter() -> Scenario:
    return Scenario("clutter", "6-10 objects piled into a 0.20 x 0.24 m area; the target rests on the table",
                    num_objects=(6, 10), spawn_area=CLUTTER_AREA)


def shift() -> Scenario:
    return Scenario("shift", "pick scenes under a moved camera, lights out of the training range and a corrupted image",
                    view_shift=ViewShift(), image_corruption=ImageCorruption())


def _check(name: str, built: Any) -> None:
    if not isinstance(built, Scenario):
        raise TypeError(f"scenario {name!r} built a {type(built).__name__}, not a ycb_grasp Scenario")
    if built.name != name:
        raise TypeError(f"scenario registered as {name!r} calls itself {built.name!r}; register it under its name")


REGISTRY = PluginRegistry(ENTRY_POINT_GROUP, "scenario", SCENARIOS, _check, "docs/scenarios.md")
scenario_names = REGISTRY.names


def make_scenario(scenario: str | Scenario | None) -> Scenario:
    """The registered scenario ``scenario`` (a name; None = ``pick``), or ``scenario`` itself."""
    if isinstance(scenario, Scenario):
        return scenario
    if scenario is not None and not isinstance(scenario, str):
        raise ValueError(f"scenario must be a registered name or a Scenario, got {type(scenario).__name__}")
    return REGISTRY.make(scenario or "pick")
