"""The import layering of the yolopose package, read from the source with ``ast``.

Every ``import`` and ``from ... import`` statement counts, those inside functions (deferred
imports) and ``if TYPE_CHECKING:`` blocks included. The layers, lowest first:

* the shared base: ``yolopose.config``, ``precision``, ``paths``, ``imaging``, ``box_ops``,
  ``pose_coding``, ``checkpoint_format``, ``visualize``, ``geometry`` and the YCB-V catalogue
  ``the shared YCB-V catalogue ``ycbv``;
* ``yolopose.models`` (the network and its inference): the base only;
* ``yolopose.data`` (datasets, targets, caches) and ``yolopose.losses``: the base, not models;
* ``yolopose.engine`` (training, evaluation, checkpoints, runtimes) and ``yolopose.cli``: anything.
"""

from __future__ import annotations

import ast

import pytest

from import_graph import cycles as _cycles
from import_graph import imported_names as _imported
from import_graph import import_graph as _graph
from import_graph import inside as _in
from import_graph import modules
from import_graph import violations as _violations

CATALOGUE = "ycbv"  # the shared YCB-V catalogue (facts of the object set, no code of either package)


def _modules():
    return modules("yolopose")


def import_graph() -> dict[str, set[str]]:
    """yolopose module -> the yolopose modules it imports anywhere in its source."""
    return {m: {t for t in targets if _in(t, "yolopose")} for m, targets in _graph("yolopose").items()}


GRAPH = import_graph()
BASE = ("yolopose.config", "yolopose.precision", "yolopose.paths", "yolopose.imaging", "yolopose.box_ops",
        "yolopose.pose_coding", "yolopose.checkpoint_format", "yolopose.visualize", "yolopose.geometry")


def test_the_graph_sees_deferred_imports():
    """The parser reads function-level imports (the CLI imports each command's code when it runs)."""
    assert "yolopose.engine.train" in GRAPH["yolopose.cli"]
    assert len(GRAPH) > 40


def test_no_import_cycles():
    assert _cycles(GRAPH) == []


def test_package_inits_import_nothing():
    """Importing ``yolopose.x.y`` also runs ``yolopose/x/__init__.py``: those must add no imports of their own."""
    inits = [name for name, path in _modules().items() if path.name == "__init__.py"]
    assert {name: sorted(GRAPH[name]) for name in inits if GRAPH[name]} == {}


def test_models_import_neither_engine_nor_data_nor_losses():
    assert _violations(GRAPH, ("yolopose.models",), ("yolopose.engine", "yolopose.data", "yolopose.losses",
                                                      "yolopose.cli"), allowed=(CATALOGUE,)) == []


def test_data_does_not_import_models():
    assert _violations(GRAPH, ("yolopose.data",), ("yolopose.models", "yolopose.engine", "yolopose.losses",
                                                    "yolopose.cli")) == []


def test_losses_import_no_data_or_engine():
    assert _violations(GRAPH, ("yolopose.losses",), ("yolopose.engine", "yolopose.data", "yolopose.cli"),
                       allowed=(CATALOGUE,)) == []


@pytest.mark.parametrize("module", BASE)
def test_the_base_imports_only_the_base(module):
    assert any(_in(m, module) for m in GRAPH), module
    upper = ("yolopose.models", "yolopose.data", "yolopose.losses", "yolopose.engine", "yolopose.cli")
    assert _violations(GRAPH, (module,), upper, allowed=(CATALOGUE,)) == []


def test_geometry_does_not_import_torch():
    """The env side uses yolopose.geometry in torch-free processes (an oracle ``obs_mode="pose"`` env)."""
    for name, path in _modules().items():
        if _in(name, "yolopose.geometry"):
            tree = ast.parse(path.read_text())
            names = [n for node in ast.walk(tree) for n in _imported(node, name, path.name == "__init__.py")]
            assert not [n for n in names if n == "torch" or n.startswith("torch.")], name


def test_the_checks_catch_a_cycle_and_a_layer_violation():
    graph = {"yolopose.models.a": {"yolopose.engine.b"}, "yolopose.engine.b": {"yolopose.models.a"}}
    assert _cycles(graph) == [["yolopose.engine.b", "yolopose.models.a", "yolopose.engine.b"]]
    assert _violations(graph, ("yolopose.models",), ("yolopose.engine",)) == ["yolopose.models.a -> yolopose.engine.b"]
