"""The second look's fields of a pick record or a clear attempt entry (``ycb-grasp evaluate --second-look``).

From the policy's :attr:`~ycb_grasp.policies.api.ScriptedPolicy.look_report` (what it did, no ground
truth) and the env's look scores (:attr:`ycb_grasp.perception.Perception.looks`, ground truth):

* ``second_look``: a wrist look ran in this attempt;
* ``looks``: one entry per wrist look: ``camera``, ``target_visib_fract`` (the target's visible
  fraction in that image), ``detected``, ``score``, ``add``, ``add_s`` (m, of that look's own estimate of
  the target, null when missed), ``fused`` (that estimate entered the fusion: detected and consistent
  with the fixed camera's) and ``latency_s``;
* ``fused_add``, ``fused_add_s`` (m): the fused target estimate the grasp was planned on, against the
  truth at the last look; ``fused_score``; ``first_score``: the fixed camera's estimate's score;
* ``look_decision``: ``grasp``, ``defer``, ``kept_plan`` (no grasp fit the fused pose), ``physics_error``,
  or a rescue's ``missed`` / ``no_grasp`` (:class:`~ycb_grasp.policies.api.ScriptedPolicy`); null when no
  look ran;
* ``look_reason``: why the wrist looked: ``pre_grasp`` (the second look), or a rescue's ``missed`` /
  ``no_grasp`` (the fixed camera's estimates gave no plan); null when no look ran.

The first estimate's ``add`` / ``add_s`` and the fixed view's ``target_visib_fract`` keep their usual
fields. JSON has no inf: a missed estimate's error is null.
"""

from __future__ import annotations

import math
from typing import Any


def _m(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def look_fields(env: Any, report: dict[str, Any] | None) -> dict[str, Any]:
    """The fields of the module docstring for the attempt the policy just planned (call it before the env
    moves on to another target); ``env`` is the (wrapped or unwrapped) env, ``report`` the policy's."""
    u = env.unwrapped
    if report is None or not report["looks"]:
        return {"second_look": False, "looks": [], "fused_add": None, "fused_add_s": None, "fused_score": None,
                "first_score": None, "look_decision": None, "look_reason": None}
    looks = []
    for i, fused_in in zip(report["looks"], report["target_fused"]):
        s = u.perception.looks[i]
        looks.append({"camera": s.camera, "target_visib_fract": round(s.target_visib_fract, 4), "detected": s.detected,
                      "score": None if s.score is None else round(s.score, 4), "add": _m(s.add), "add_s": _m(s.add_s),
                      "fused": fused_in, "latency_s": s.latency_s})
    fused = report["fused"]
    add, add_s = u.perception.score_world(report["looks"][-1], None if fused is None else fused.T_world_obj)
    return {"second_look": True, "looks": looks, "fused_add": _m(add), "fused_add_s": _m(add_s),
            "fused_score": None if fused is None else round(fused.score, 4),
            "first_score": None if report["first_score"] is None else round(report["first_score"], 4),
            "look_decision": report["decision"], "look_reason": report["reason"]}
