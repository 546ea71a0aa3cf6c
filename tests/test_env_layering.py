"""The rooms of the env package and the arrows between them (docs/architecture.md), read from the source.

Imports inside functions and under ``if TYPE_CHECKING:`` count (:mod:`import_graph`).
"""

from __future__ import annotations

import pytest

from import_graph import cycles, external_imports, import_graph, violations

GRAPH = import_graph("ycb_grasp", "yolopose", "ycbv")
P = "ycb_grasp."


def test_the_graph_sees_deferred_and_type_only_imports():
    assert "yolopose.engine.checkpoint" in GRAPH["ycb_grasp.estimators.learned"]  # imported inside __init__
    assert "ycb_grasp.estimators.base" in GRAPH["ycb_grasp.observations"]  # TYPE_CHECKING and deferred


def test_no_import_cycles_in_any_package():
    assert cycles(GRAPH) == []


@pytest.mark.parametrize("room, forbidden", [
    ("sim", ("control", "tasks", "policies", "estimators", "bop", "tools", "env", "observations", "perception")),
    ("control", ("tasks", "policies", "estimators", "bop", "tools", "env", "observations", "perception")),
    ("tasks", ("control", "policies", "estimators", "bop", "tools", "env", "observations", "perception")),
    ("estimators", ("control", "tasks", "policies", "bop", "tools", "env", "observations", "perception")),
    ("policies", ("tasks", "bop", "tools", "env", "perception")),
    ("env", ("bop", "tools", "policies")),
    ("bop", ("policies", "tools")),  # the dataset writer's helpers work on a settled env
    ("choices", ("sim.world", "sim.scene", "control", "tasks", "policies", "estimators", "bop", "tools", "env")),
])
def test_rooms_import_only_downwards(room, forbidden):
    assert violations(GRAPH, (P + room,), tuple(P + f for f in forbidden)) == []


def test_only_tools_and_the_cli_import_tools():
    outside = tuple(m for m in GRAPH if m.startswith(P) and not m.startswith((P + "tools", P + "cli")))
    assert [m for m in outside if any(t.startswith(P + "tools") for t in GRAPH[m])] == []


def test_the_backends_import_no_runner():
    assert violations(GRAPH, (P + "tools.backends",), (P + "tools.evaluate", P + "tools.episodes",
                                                        P + "tools.render_dataset", P + "env")) == []


def test_report_reads_records_not_the_runner():
    assert violations(GRAPH, (P + "tools.report",), (P + "tools.evaluate", P + "tools.episodes", P + "env",
                                                      P + "tools.backends")) == []


def test_yolopose_and_the_catalogue_know_no_simulator():
    externals = {**external_imports("yolopose"), **external_imports("ycbv")}
    bad = {m: sorted(names & {"ycb_grasp", "mujoco", "gymnasium"}) for m, names in externals.items()}
    assert {m: v for m, v in bad.items() if v} == {}


def test_the_catalogue_imports_nothing_heavy():
    assert external_imports("ycbv") == {"ycbv": {"__future__", "numbers"}}


def test_the_checks_catch_a_cycle_and_a_wrong_way_import():
    graph = {"ycb_grasp.sim.a": {"ycb_grasp.control.b"}, "ycb_grasp.control.b": {"ycb_grasp.sim.a"}}
    assert cycles(graph) == [["ycb_grasp.control.b", "ycb_grasp.sim.a", "ycb_grasp.control.b"]]
    assert violations(graph, ("ycb_grasp.sim",), ("ycb_grasp.control",)) == ["ycb_grasp.sim.a -> ycb_grasp.control.b"]
