"""The import graph of the project's packages, read from the source with ``ast`` (for the layering tests).

Every ``import`` and ``from ... import`` statement counts, those inside functions (deferred imports)
and ``if TYPE_CHECKING:`` blocks included.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: package name -> its folder in the repository
PACKAGES = {"ycb_grasp": ROOT / "envs" / "ycb_grasp", "yolopose": ROOT / "yolopose", "ycbv": ROOT / "ycbv"}


def modules(package: str) -> dict[str, Path]:
    """Dotted module name -> source file, for every module of ``package``."""
    root = PACKAGES[package]
    out = {}
    for path in sorted(root.rglob("*.py")):
        parts = [package, *path.relative_to(root).with_suffix("").parts]
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def imported_names(node: ast.AST, module: str, is_package: bool) -> list[str]:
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


def external_imports(package: str) -> dict[str, set[str]]:
    """Module -> the top-level names of everything it imports (``torch``, ``mujoco``, ``yolopose``, ...)."""
    out = {}
    for name, path in modules(package).items():
        tree = ast.parse(path.read_text(), str(path))
        out[name] = {n.split(".")[0] for node in ast.walk(tree)
                     for n in imported_names(node, name, path.name == "__init__.py") if n}
    return out


def import_graph(*packages: str) -> dict[str, set[str]]:
    """Module -> the modules of ``packages`` it imports anywhere in its source."""
    known = {name: path for p in packages for name, path in modules(p).items()}
    graph: dict[str, set[str]] = {}
    for name, path in known.items():
        targets = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            for target in imported_names(node, name, path.name == "__init__.py"):
                while target and target not in known:  # "pkg.mod.attr" -> "pkg.mod"
                    target = target.rpartition(".")[0]
                if target and target != name:
                    targets.add(target)
        graph[name] = targets
    return graph


def reachable(graph: dict[str, set[str]], start: str) -> dict[str, list[str]]:
    """Every module ``start`` imports directly or through others -> one import chain to it."""
    chains, todo = {start: [start]}, [start]
    while todo:
        current = todo.pop()
        for target in sorted(graph.get(current, ())):
            if target not in chains:
                chains[target] = [*chains[current], target]
                todo.append(target)
    return chains


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One import chain for every cycle found by depth-first search (``a -> b -> a``)."""
    found, state = [], {}

    def visit(node: str, stack: list[str]) -> None:
        state[node] = "open"
        for target in sorted(graph.get(node, ())):
            if state.get(target) == "open":
                found.append([*stack[stack.index(target):], target])
            elif target not in state:
                visit(target, [*stack, target])
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    return found


def inside(module: str, *packages: str) -> bool:
    """``module`` is one of ``packages`` or inside one of them."""
    return any(module == p or module.startswith(p + ".") for p in packages)


def violations(graph: dict[str, set[str]], sources: tuple[str, ...], forbidden: tuple[str, ...],
               allowed: tuple[str, ...] = ()) -> list[str]:
    """Import chains from modules in ``sources`` to modules in ``forbidden`` (except ``allowed``)."""
    bad = []
    for module in sorted(m for m in graph if inside(m, *sources)):
        for target, chain in sorted(reachable(graph, module).items()):
            if inside(target, *forbidden) and not inside(target, *allowed):
                bad.append(" -> ".join(chain))
    return bad
