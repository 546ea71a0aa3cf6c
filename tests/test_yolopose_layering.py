"""The import layering of the yolopose package, read from the source with ``ast``.

Every ``import`` and ``from ... import`` statement counts, those inside functions (deferred
imports) and ``if TYPE_CHECKING:`` blocks included. The layers, lowest first:

* the shared base: ``yolopose.config``, ``precision``, ``paths``, ``imaging``, ``box_ops``,
  ``pose_coding``, ``checkpoint_format``, ``visualize``, ``geometry`` and the YCB-V catalogue
  ``yolopose.data.ycbv``;
* ``yolopose.models`` (the network and its inference): the base only;
* ``yolopose.data`` (datasets, targets, caches) and ``yolopose.losses``: the base, not models;
* ``yolopose.engine`` (training, evaluation, checkpoints, runtimes) and ``yolopose.cli``: anything.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "yolopose"
CATALOGUE = "yolopose.data.ycbv"  # facts of the object set, no training code (moving to the neutral package ycbv)


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _imported(node: ast.AST, module: str, is_package: bool) -> list[str]:
    """Dotted names an import statement may load (``from a import b`` may load ``a.b``)."""
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    if isinstance(node, ast.ImportFrom):
        base = node.module or ""
        if node.level:  # relative: resolved against the importing module's package
            package = module.split(".") if is_package else module.split(".")[:-1]
            anchor = package[: len(package) - node.level + 1]
            base = ".".join(anchor + ([base] if base else []))
        return [base, *(f"{base}.{alias.name}" for alias in node.names)]
    return []


def import_graph() -> dict[str, set[str]]:
    """yolopose module -> the yolopose modules it imports anywhere in its source."""
    modules = _modules()
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        targets = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            for target in _imported(node, name, path.name == "__init__.py"):
                while target and target not in modules:  # "pkg.mod.attr" -> "pkg.mod"
                    target = target.rpartition(".")[0]
                if target.startswith("yolopose") and target != name:
                    targets.add(target)
        graph[name] = targets
    return graph


def _reachable(graph: dict[str, set[str]], start: str) -> dict[str, list[str]]:
    """Every module ``start`` imports directly or through others -> one import chain to it."""
    chains, todo = {start: [start]}, [start]
    while todo:
        current = todo.pop()
        for target in sorted(graph[current]):
            if target not in chains:
                chains[target] = [*chains[current], target]
                todo.append(target)
    return chains


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One import chain for every cycle found by depth-first search (``a -> b -> a``)."""
    found, state = [], {}

    def visit(node: str, stack: list[str]) -> None:
        state[node] = "open"
        for target in sorted(graph[node]):
            if state.get(target) == "open":
                found.append([*stack[stack.index(target):], target])
            elif target not in state:
                visit(target, [*stack, target])
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    return found


def _in(module: str, *packages: str) -> bool:
    return any(module == p or module.startswith(p + ".") for p in packages)


def _violations(graph, sources: tuple[str, ...], forbidden: tuple[str, ...], allowed: tuple[str, ...] = ()) -> list[str]:
    """Import chains from modules in ``sources`` to modules in ``forbidden`` (except ``allowed``)."""
    bad = []
    for module in sorted(m for m in graph if _in(m, *sources)):
        for target, chain in sorted(_reachable(graph, module).items()):
            if _in(target, *forbidden) and target not in allowed:
                bad.append(" -> ".join(chain))
    return bad


GRAPH = import_graph()
BASE = ("yolopose.config", "yolopose.precision", "yolopose.paths", "yolopose.imaging", "yolopose.box_ops",
        "yolopose.pose_coding", "yolopose.checkpoint_format", "yolopose.visualize", "yolopose.geometry", CATALOGUE)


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
