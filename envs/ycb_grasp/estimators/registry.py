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
(``oracle``, ``noisy``, ``yolopose``, ``yolopose-epnp``) are registered the same way in this
project's ``pyproject.toml``. Entry points load lazily, so listing names imports no estimator
(and no torch).
"""

from __future__ import annotations

import inspect
from importlib.metadata import EntryPoint, entry_points
from typing import Any

from ycb_grasp.estimators.base import PoseEstimator

ENTRY_POINT_GROUP = "ycb_grasp.estimators"
BUILTIN_ESTIMATORS = ("oracle", "noisy", "yolopose", "yolopose-epnp")


def registered() -> dict[str, EntryPoint]:
    """Name -> entry point of every installed estimator; a clear error if even the built-ins are missing."""
    found = {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}
    if "oracle" not in found:
        raise RuntimeError(f"the built-in estimators are not registered (entry-point group {ENTRY_POINT_GROUP!r} "
                           "has no 'oracle'): the ycb-grasp package metadata is missing or stale; reinstall it "
                           "with `pip install -e .` (or `pip install .`) from the repository")
    return found


def estimator_names() -> list[str]:
    """Installed estimator names: the built-ins first, then plugins in alphabetical order."""
    names = registered()
    return [n for n in BUILTIN_ESTIMATORS if n in names] + sorted(set(names) - set(BUILTIN_ESTIMATORS))


def estimator_factory(name: str):
    """The class or factory registered as ``name``; ``ValueError`` naming the installed ones if unknown."""
    eps = registered()
    if name not in eps:
        raise ValueError(f"unknown estimator {name!r}; installed: {estimator_names()}. Third-party estimators "
                         f"register in the entry-point group {ENTRY_POINT_GROUP!r} (see docs/estimators.md)")
    try:
        return eps[name].load()
    except Exception as err:  # a plugin that fails to import: say which one
        raise ImportError(f"estimator {name!r} ({eps[name].value}) failed to import: {err}") from err


def estimator_parameters(name: str) -> dict[str, inspect.Parameter]:
    """Keyword parameters the estimator ``name`` takes (for validation and help)."""
    return dict(inspect.signature(estimator_factory(name)).parameters)


def run_label(name: str, kwargs: dict[str, Any]) -> str:
    """The run name of an estimator and its arguments: its ``run_label`` classmethod, else ``name``."""
    factory = estimator_factory(name)
    label = getattr(factory, "run_label", None)
    return label(kwargs) if callable(label) else name


def make_estimator(name: str, **kwargs: Any) -> PoseEstimator:
    """Build the registered estimator ``name`` with its keyword arguments.

    Raises:
        ValueError: for an unknown name, or arguments the estimator does not take.
        FileNotFoundError: for the YOLOPose estimators when the checkpoint is missing.
    """
    factory = estimator_factory(name)
    try:
        inspect.signature(factory).bind(**kwargs)
    except TypeError as err:
        raise ValueError(f"bad arguments for estimator {name!r} ({err}); it takes "
                         f"{list(inspect.signature(factory).parameters)}") from err
    estimator = factory(**kwargs)
    if not isinstance(estimator, PoseEstimator):
        raise TypeError(f"estimator {name!r} built a {type(estimator).__name__}, not a ycb_grasp PoseEstimator")
    return estimator
