"""Entry-point registries: estimators and policies, built-in or third-party, are found the same way.

A plugin package registers a class or factory under a name in an entry-point group::

    [project.entry-points."ycb_grasp.estimators"]      # or "ycb_grasp.policies"
    my-estimator = "my_package.estimator:MyEstimator"

Entry points load lazily, so listing names imports no plugin (and no torch).

A plugin declares its own command-line options, so no tool names a plugin:

* ``cli_options``: a tuple of :class:`Option`, flags of ``ycb-grasp evaluate`` mapped to its
  keyword arguments (flags may be shared by plugins that map them to the same argument);
* ``sweep_argument``: the keyword argument ``--sweep`` varies (``--sweep-levels``), if any;
* ``run_kwargs(kwargs)`` (classmethod): the arguments a run records, completed (defaults that
  name the run filled in, paths resolved), so that equal runs get equal ``run.json`` files;
* ``run_label(kwargs)`` (classmethod): the run's folder name.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import EntryPoint, entry_points
from typing import Any


@dataclass(frozen=True)
class Option:
    """A command-line flag of a plugin: ``--flag VALUE`` (``type`` parses it) sets the keyword argument
    ``kwarg``; with ``const`` set, the flag is a switch that sets ``kwarg = const``."""

    flag: str
    kwarg: str
    help: str
    type: Callable[[str], Any] | None = None
    metavar: str | None = None
    const: Any = None

    def add_to(self, parser: Any, owners: list[str], default: Any = None) -> None:
        """Add the flag to an argparse parser (its value is None when not given; ``default`` is the
        plugin's own default, shown in the help)."""
        text = f"{', '.join(owners)}: {self.help}" + ("" if default is None else f" (default: {default})")
        if self.const is not None:
            parser.add_argument(self.flag, dest=self.dest, action="store_const", const=self.const, default=None,
                                help=text)
        else:
            parser.add_argument(self.flag, dest=self.dest, type=self.type, default=None, metavar=self.metavar,
                                help=text)

    @property
    def dest(self) -> str:
        return "plugin_" + self.flag.lstrip("-").replace("-", "_")


class PluginRegistry:
    """The plugins of one entry-point ``group`` (``kind`` names them in messages, e.g. "estimator").

    Args:
        builtins: names this project registers itself (listed first; the first one must exist,
            else the package metadata is stale).
        check: validates a built object (raises TypeError naming what is wrong).
    """

    def __init__(self, group: str, kind: str, builtins: tuple[str, ...], check: Callable[[str, Any], None],
                 docs: str) -> None:
        self.group, self.kind, self.builtins, self._check, self.docs = group, kind, builtins, check, docs

    def registered(self) -> dict[str, EntryPoint]:
        """Name -> entry point of every installed plugin; a clear error if even the built-ins are missing."""
        found = {ep.name: ep for ep in entry_points(group=self.group)}
        if self.builtins[0] not in found:
            raise RuntimeError(f"the built-in {self.kind}s are not registered (entry-point group {self.group!r} has no "
                               f"{self.builtins[0]!r}): the ycb-grasp package metadata is missing or stale; reinstall "
                               "it with `pip install -e .` (or `pip install .`) from the repository")
        return found

    def names(self) -> list[str]:
        """Installed names: the built-ins first, then plugins in alphabetical order."""
        names = self.registered()
        return [n for n in self.builtins if n in names] + sorted(set(names) - set(self.builtins))

    def factory(self, name: str):
        """The class or factory registered as ``name``; ``ValueError`` naming the installed ones if unknown."""
        eps = self.registered()
        if name not in eps:
            raise ValueError(f"unknown {self.kind} {name!r}; installed: {self.names()}. Third-party {self.kind}s "
                             f"register in the entry-point group {self.group!r} (see {self.docs})")
        try:
            return eps[name].load()
        except Exception as err:  # a plugin that fails to import: say which one
            raise ImportError(f"{self.kind} {name!r} ({eps[name].value}) failed to import: {err}") from err

    def parameters(self, name: str) -> dict[str, inspect.Parameter]:
        """Keyword parameters the plugin ``name`` takes (for validation and help)."""
        return dict(inspect.signature(self.factory(name)).parameters)

    def check_kwargs(self, name: str, kwargs: dict[str, Any]) -> dict[str, inspect.Parameter]:
        """The parameters of ``name``; ValueError if ``kwargs`` names one it does not take (unknown names raise too)."""
        params = self.parameters(name)
        unknown = set(kwargs) - set(params)
        if unknown and not any(p.kind is p.VAR_KEYWORD for p in params.values()):
            raise ValueError(f"{self.kind} {name!r} has no parameters {sorted(unknown)}; it takes {list(params)}")
        return params

    def run_label(self, name: str, kwargs: dict[str, Any]) -> str:
        """The run name of a plugin and its arguments: its ``run_label`` classmethod, else ``name``."""
        label = getattr(self.factory(name), "run_label", None)
        return label(kwargs) if callable(label) else name

    def make(self, name: str, **kwargs: Any):
        """Build the plugin ``name`` with its keyword arguments (ValueError for arguments it does not take)."""
        factory = self.factory(name)
        try:
            inspect.signature(factory).bind(**kwargs)
        except TypeError as err:
            raise ValueError(f"bad arguments for {self.kind} {name!r} ({err}); it takes "
                             f"{list(inspect.signature(factory).parameters)}") from err
        built = factory(**kwargs)
        self._check(name, built)
        return built

    def options(self, name: str) -> tuple[Option, ...]:
        """The command-line options the plugin ``name`` declares (``cli_options``)."""
        return tuple(getattr(self.factory(name), "cli_options", ()))

    def all_options(self) -> dict[str, tuple[Option, list[str]]]:
        """flag -> (option, names of the plugins that declare it), over every installed plugin.

        Raises:
            ValueError: two plugins map one flag to different keyword arguments.
        """
        found: dict[str, tuple[Option, list[str]]] = {}
        for name in self.names():
            for option in self.options(name):
                known, owners = found.setdefault(option.flag, (option, []))
                if known.kwarg != option.kwarg:
                    raise ValueError(f"{self.kind}s {owners[0]!r} and {name!r} both declare {option.flag}, for different "
                                     f"arguments ({known.kwarg} vs {option.kwarg}); rename one of the flags")
                owners.append(name)
        return found

    def sweep_argument(self, name: str) -> str | None:
        """The keyword argument ``--sweep`` varies for the plugin ``name``, or None."""
        return getattr(self.factory(name), "sweep_argument", None)

    def run_kwargs(self, name: str, kwargs: dict[str, Any]) -> dict[str, Any]:
        """The arguments a run of ``name`` records: its ``run_kwargs`` classmethod, else ``kwargs``."""
        complete = getattr(self.factory(name), "run_kwargs", None)
        return dict(complete(dict(kwargs))) if callable(complete) else dict(kwargs)


def kwargs_with_defaults(factory: Callable[..., Any], kwargs: dict[str, Any]) -> dict[str, Any]:
    """``kwargs`` completed with the defaults of ``factory``'s other parameters (for ``run_kwargs``:
    a run that names every setting gets the same ``run.json`` whether a default was given or not)."""
    defaults = {k: p.default for k, p in inspect.signature(factory).parameters.items()
                if p.default is not inspect.Parameter.empty}
    return {**defaults, **kwargs}
