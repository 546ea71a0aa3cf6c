"""The estimator registry: every estimator, built-in or third-party, is an entry point.

An estimator is registered in the entry-point group :data:`ENTRY_POINT_GROUP`
(``ycb_grasp.estimators``) of its package's metadata, name -> a :class:`PoseEstimator` subclass
(or a factory returning one) that takes keyword arguments::

    # pyproject.toml of a plugin package
    [project.entry-points."ycb_grasp.estimators"]
    my-estimator = "my_package.estimator:MyEstimator"

After ``pip install`` of that package, ``make_estimator("my-estimator", **kwargs)``,
``YCBGraspEnv(obs_mode="pose", estimator="my-estimator")`` and
``ycb-grasp evaluate --estimator my-estimator --estimator-arg KEY=VALUE`` find it. The built-ins
(``oracle``, ``noisy``, ``offset``, ``yolopose``, ``yolopose-epnp``) are registered the same way in this
project's ``pyproject.toml``. Entry points load lazily, so listing names imports no estimator
(and no torch).
"""

from __future__ import annotations

import inspect
from typing import Any

from ycb_grasp.estimators.base import PoseEstimator
from ycb_grasp.plugins import PluginRegistry

ENTRY_POINT_GROUP = "ycb_grasp.estimators"
BUILTIN_ESTIMATORS = ("oracle", "noisy", "offset", "yolopose", "yolopose-epnp")


def _check(name: str, built: Any) -> None:
    if not isinstance(built, PoseEstimator):
        raise TypeError(f"estimator {name!r} built a {type(built).__name__}, not a ycb_grasp PoseEstimator")


REGISTRY = PluginRegistry(ENTRY_POINT_GROUP, "estimator", BUILTIN_ESTIMATORS, _check, "docs/estimators.md")
registered = REGISTRY.registered
estimator_names = REGISTRY.names
estimator_factory = REGISTRY.factory


def estimator_parameters(name: str) -> dict[str, inspect.Parameter]:
    """Keyword parameters the estimator ``name`` takes (for validation and help)."""
    return REGISTRY.parameters(name)


def run_label(name: str, kwargs: dict[str, Any]) -> str:
    """The run name of an estimator and its arguments: its ``run_label`` classmethod, else ``name``."""
    return REGISTRY.run_label(name, kwargs)


def make_estimator(name: str, **kwargs: Any) -> PoseEstimator:
    """Build the registered estimator ``name`` with its keyword arguments.

    Raises:
        ValueError: for an unknown name, or arguments the estimator does not take.
        FileNotFoundError: for the YOLOPose estimators when the checkpoint is missing.
    """
    return REGISTRY.make(name, **kwargs)
