"""One look against two looks: paired runs of ``ycb-grasp evaluate`` with and without ``--second-look``.

For every run folder ``<runs>/<label>+second_look...`` (or ``__second_look...``) whose one-look run ``<runs>/<label>`` holds the
same episodes (pick-style records: ``object``, ``seed``, ``target_visib_fract``), the episodes are
paired by (object, seed) and binned by the target's visible fraction in the fixed camera's image
(:data:`BINS`). Per bin and in total: episodes, successes with one look and with two, the paired wins
and losses of the second look (it succeeded where one look failed, and the reverse) with the exact
McNemar test's two-sided p of the total, the mean ADD (mm)
of the first estimate, of the first wrist look's own estimate and of the fused one the grasp was
planned on, and the mean visible fraction in the wrist image. A missed estimate has no ADD and is left
out of its mean. Clear runs (``<runs>/clear/<label>...``) are compared by objects placed, and their
attempts binned the same way (the two-look run records the fixed view's visible fraction per attempt).

Writes ``<out>/second_look.md`` and ``<out>/second_look.json``:

    python benchmarks/experiments/second_look_report.py RUNS benchmarks/results/second_look
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import binomtest

from ycb_grasp.tools.report import success_interval

#: Bins of the target's visible fraction in the fixed camera's image: [lo, hi). Clutter's piles keep the
#: target's top uncovered, so most targets are fully seen (visib_fract 1) and few below 0.9.
BINS = ((0.0, 0.9), (0.9, 0.999), (0.999, 1.01))


def load(run: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in (run / "episodes.jsonl").read_text().splitlines() if line.strip()]


def wilson(k: int, n: int) -> list[float]:
    """95 % Wilson interval of k / n in percent, one decimal (NaN for n = 0)."""
    if n == 0:
        return [float("nan"), float("nan")]
    return [round(100 * bound, 1) for bound in success_interval(k, n)]


def _mean_mm(values: list[float | None]) -> float | None:
    kept = [v for v in values if v is not None]
    return round(1000 * float(np.mean(kept)), 1) if kept else None


def _mean(values: list[float | None]) -> float | None:
    kept = [v for v in values if v is not None]
    return round(float(np.mean(kept)), 3) if kept else None


def _bin_label(lo: float, hi: float) -> str:
    return f"{lo:g}-{hi:g}" if hi < 1.0 else f">= {lo:g}"


def compare_pick(one: list[dict[str, Any]], two: list[dict[str, Any]]) -> dict[str, Any]:
    """The paired comparison of one pick run (one look) and one with the second look."""
    first = {(r["object"], r["seed"]): r for r in one}
    pairs = [(first[(r["object"], r["seed"])], r) for r in two if (r["object"], r["seed"]) in first]

    def row(sel: list[tuple[dict, dict]], name: str) -> dict[str, Any]:
        n, k1, k2 = len(sel), sum(a["success"] for a, _ in sel), sum(b["success"] for _, b in sel)
        wrist = [b["looks"][0]["target_visib_fract"] for _, b in sel if b.get("looks")]
        return {"bin": name, "episodes": n, "one_look": k1, "two_looks": k2,
                "wins": (wins := sum(b["success"] and not a["success"] for a, b in sel)),
                "losses": (losses := sum(a["success"] and not b["success"] for a, b in sel)),
                "mcnemar_p": round(binomtest(min(wins, losses), wins + losses).pvalue, 4) if wins + losses else None,
                "one_look_ci95": wilson(k1, n), "two_looks_ci95": wilson(k2, n),
                "add_first_mm": _mean_mm([b["add"] for _, b in sel]),
                "add_fused_mm": _mean_mm([b["fused_add"] if b.get("second_look") else b["add"] for _, b in sel]),
                "add_wrist_mm": _mean_mm([b["looks"][0]["add"] for _, b in sel if b.get("looks")]),
                "wrist_visib": _mean(wrist),
                "second_looks": sum(bool(b.get("second_look")) for _, b in sel),
                "relooks": sum(max(0, len(b.get("looks", [])) - 1) for _, b in sel)}

    rows = [row([p for p in pairs if lo <= p[1]["target_visib_fract"] < hi], _bin_label(lo, hi)) for lo, hi in BINS]
    return {"rows": rows, "total": row(pairs, "all")}


def compare_clear(one: list[dict[str, Any]], two: list[dict[str, Any]]) -> dict[str, Any]:
    """Objects placed with one look and with two; the two-look run's attempts binned by visible fraction."""
    key = lambda r: (r["scene"], r["ordering"], r["seed"])  # noqa: E731
    first = {key(r): r for r in one}
    pairs = [(first[key(r)], r) for r in two if key(r) in first]
    objects = sum(b["num_objects"] for _, b in pairs)
    p1, p2 = sum(a["placed"] for a, _ in pairs), sum(b["placed"] for _, b in pairs)
    attempts = [p for _, b in pairs for p in b["picks"]]

    def row(sel: list[dict[str, Any]], name: str) -> dict[str, Any]:
        return {"bin": name, "attempts": len(sel), "placed": sum(p["placed"] for p in sel),
                "add_first_mm": _mean_mm([p["add"] for p in sel]),
                "add_fused_mm": _mean_mm([p["fused_add"] if p.get("second_look") else p["add"] for p in sel]),
                "wrist_visib": _mean([p["looks"][0]["target_visib_fract"] for p in sel if p.get("looks")])}

    rows = [row([p for p in attempts if lo <= p["target_visib_fract"] < hi], _bin_label(lo, hi)) for lo, hi in BINS]
    return {"scenes": len(pairs), "objects": objects, "placed_one_look": p1, "placed_two_looks": p2,
            "one_look_ci95": wilson(p1, objects), "two_looks_ci95": wilson(p2, objects),
            "deferred": sum(len(b.get("deferred", [])) for _, b in pairs),
            "attempts": len(attempts), "rows": rows, "total": row(attempts, "all")}


#: How a two-look run's folder joins the estimator label and the policy label: ``ycb-grasp evaluate`` writes
#: ``+``; the copies under ``benchmarks/results/`` (plain file names only) use ``__``.
JOINERS = ("+", "__")


def find_pairs(runs: Path) -> list[tuple[str, Path, Path]]:
    """(kind, one-look run, two-look run) for every two-look run under ``runs`` with its one-look run beside it."""
    out = []
    for joiner in JOINERS:
        for two in sorted(runs.rglob(f"*{joiner}second_look*/episodes.jsonl")):
            one = two.parent.with_name(two.parent.name.split(f"{joiner}second_look")[0])
            if (one / "episodes.jsonl").is_file():
                out.append(("clear" if two.parent.parent.name == "clear" else "pick", one, two.parent))
    return out


def markdown(results: list[dict[str, Any]]) -> str:
    lines = ["# One look against two looks", ""]
    for res in results:
        lines += [f"## {res['two_looks_run']} against {res['one_look_run']}", ""]
        if res["kind"] == "pick":
            lines += ["| fixed-view visib_fract | episodes | one look | two looks | wins / losses | ADD first (mm) | "
                      "ADD wrist (mm) | ADD fused (mm) | wrist visib_fract |", "|---|---|---|---|---|---|---|---|---|"]
            for r in [*res["rows"], res["total"]]:
                lines.append(f"| {r['bin']} | {r['episodes']} | {r['one_look']} | {r['two_looks']} | {r['wins']} / "
                             f"{r['losses']} | {r['add_first_mm']} | {r['add_wrist_mm']} | {r['add_fused_mm']} | "
                             f"{r['wrist_visib']} |")
            t = res["total"]
            lines += ["", f"Success {t['one_look']}/{t['episodes']} ({t['one_look_ci95'][0]}-{t['one_look_ci95'][1]} %) with "
                      f"one look, {t['two_looks']}/{t['episodes']} ({t['two_looks_ci95'][0]}-{t['two_looks_ci95'][1]} %) "
                      f"with two (paired: exact McNemar p = {t['mcnemar_p']}); {t['second_looks']} second looks ran, "
                      f"{t['relooks']} further looks.", ""]
        else:
            lines += [f"Placed {res['placed_one_look']}/{res['objects']} with one look, {res['placed_two_looks']}/"
                      f"{res['objects']} with two ({res['scenes']} scenes; {res['deferred']} objects deferred).", "",
                      "| fixed-view visib_fract (two-look run) | attempts | placed | ADD first (mm) | ADD fused (mm) | "
                      "wrist visib_fract |", "|---|---|---|---|---|---|"]
            for r in [*res["rows"], res["total"]]:
                lines.append(f"| {r['bin']} | {r['attempts']} | {r['placed']} | {r['add_first_mm']} | "
                             f"{r['add_fused_mm']} | {r['wrist_visib']} |")
            lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", type=Path, help="the --out folder of the ycb-grasp evaluate runs")
    ap.add_argument("out", type=Path, help="where second_look.md and second_look.json go")
    args = ap.parse_args(argv)
    results = []
    for kind, one, two in find_pairs(args.runs):
        res = (compare_pick if kind == "pick" else compare_clear)(load(one), load(two))
        results.append({"kind": kind, "one_look_run": str(one.relative_to(args.runs)),
                        "two_looks_run": str(two.relative_to(args.runs)), **res})
    if not results:
        raise SystemExit(f"no pair of one-look and +second_look runs under {args.runs}")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "second_look.json").write_text(json.dumps(results, indent=2))
    (args.out / "second_look.md").write_text(markdown(results))
    print(markdown(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
