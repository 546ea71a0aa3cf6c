"""Statistics, tables and plots of closed-loop evaluations, in one place.

Per run (``<out>/<label>/``): ``table.md`` / ``table.json``, success per target object
(:func:`write_object_table`). Over every run in one ``--out`` folder (:func:`write_report`):

Runs are the ``<out>/<label>/`` folders written by :func:`ycb_grasp.tools.evaluate.evaluate`. They
must share one episode configuration (objects, scene sizes, seed, control mode, camera), and
the summary compares them on the (object, seed) episodes that all of them finished, so every
estimator is scored on the same scenes.

Files written into ``<out>``:

* ``summary.json`` / ``summary.md``: per run the success rate (95 % Wilson interval), detection
  rate, median ADD / ADD-S of the estimates used and mean estimator latency;
* ``success_by_estimator.png``: success rate per run, with the interval;
* ``success_vs_add.png``: success rate in bins of the ADD error of the estimate used (all runs
  pooled; missed targets in their own bin);
* ``noise_sweep.png`` (when ``noisy`` runs with two or more translation-noise levels exist):
  success against the translation noise sigma, one line per (rotation noise, miss rate),
  other estimators as horizontal references.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from scipy.stats import binomtest

from ycb_grasp.tasks.outcome import FAILURES
from ycb_grasp.tools.records import RECORDS, RUN_FILE, load_records

#: ADD bin edges of ``success_vs_add.png``, millimetres
ADD_BINS_MM = (0.0, 5.0, 10.0, 20.0, 40.0, 80.0, np.inf)
ESTIMATOR_ORDER = ("oracle", "noisy", "yolopose", "yolopose-epnp")


# ---------------------------------------------------------------------- statistics and per-run tables
def success_interval(successes: int, n: int) -> tuple[float, float]:
    """95 % Wilson score interval of a success rate (fractions)."""
    ci = binomtest(successes, n).proportion_ci(confidence_level=0.95, method="wilson")
    return float(ci.low), float(ci.high)


def median_mm(values: Iterable[float | None]) -> float | None:
    """Median of errors in metres, in millimetres; None values (missed targets) are left out, None if all are."""
    v = [x for x in values if x is not None]
    return float(np.median(v) * 1000.0) if v else None


def group_stats(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Episodes, successes, rates (%), 95 % interval (%), detection rate, median ADD / ADD-S (mm), latency (ms)."""
    n = len(records)
    k = sum(bool(r["success"]) for r in records)
    lo, hi = success_interval(k, n)
    return {"episodes": n, "successes": k, "success_rate": 100.0 * k / n, "ci95": [100.0 * lo, 100.0 * hi],
            "detection_rate": 100.0 * sum(bool(r["detected"]) for r in records) / n,
            "median_add_mm": median_mm(r["add"] for r in records),
            "median_add_s_mm": median_mm(r["add_s"] for r in records),
            "mean_latency_ms": 1000.0 * float(np.mean([r["latency_s"] for r in records])),
            "failures": {f: sum(r["failure"] == f for r in records) for f in FAILURES}}


def object_table(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Per-object success (rows in obj_id order) and the total, as a JSON-able dict."""
    if not records:
        raise ValueError("no episode records to tabulate")
    by_obj: dict[tuple[int, str], list[dict[str, Any]]] = {}
    for r in records:
        by_obj.setdefault((r["obj_id"], r["object"]), []).append(r)
    rows = [{"obj_id": oid, "object": name, **group_stats(rs)} for (oid, name), rs in sorted(by_obj.items())]
    return {"estimator": records[0]["estimator"], "objects": rows, "total": group_stats(records)}


def _fmt(v: float | None, digits: int = 1) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def object_table_markdown(table: dict[str, Any]) -> str:
    lines = [f"Closed-loop grasp success with estimator `{table['estimator']}`", "",
             "| Object | Episodes | Success % | Detected % | Median ADD (mm) | Median ADD-S (mm) |",
             "|---|---:|---:|---:|---:|---:|"]
    for r in [*table["objects"], {"object": "**ALL**", **table["total"]}]:
        lines.append(f"| {r['object']} | {r['episodes']} | {r['success_rate']:.1f} | {r['detection_rate']:.1f} | "
                     f"{_fmt(r['median_add_mm'])} | {_fmt(r['median_add_s_mm'])} |")
    t = table["total"]
    lines += ["", f"Success {t['successes']}/{t['episodes']} = {t['success_rate']:.1f} % "
              f"(95 % CI {t['ci95'][0]:.1f}-{t['ci95'][1]:.1f}); mean estimator latency {t['mean_latency_ms']:.1f} ms; "
              "failures: " + ", ".join(f"{k} {v}" for k, v in t["failures"].items())]
    return "\n".join(lines) + "\n"


def write_object_table(records: list[dict[str, Any]], run_dir: str | os.PathLike) -> dict[str, Any]:
    """Write ``table.json`` and ``table.md`` into ``run_dir``; returns the table."""
    table = object_table(records)
    run_dir = Path(run_dir)
    (run_dir / "table.json").write_text(json.dumps(table, indent=2))
    (run_dir / "table.md").write_text(object_table_markdown(table))
    return table


# ---------------------------------------------------------------------- the report over runs
def load_runs(out: str | os.PathLike) -> dict[str, dict[str, Any]]:
    """label -> {"info": run.json, "records": [...]} for every finished-episode run folder in ``out``."""
    runs = {}
    for run_file in sorted(Path(out).glob(f"*/{RUN_FILE}")):
        records = load_records(run_file.parent / RECORDS)
        if records:
            runs[run_file.parent.name] = {"info": json.loads(run_file.read_text()), "records": records}
    if not runs:
        raise ValueError(f"{out} holds no evaluation runs (<label>/{RUN_FILE} with {RECORDS}); run ycb-grasp evaluate first")
    configs = {label: r["info"]["episode_config"] for label, r in runs.items()}
    first = next(iter(configs))
    differ = [label for label, c in configs.items() if c != configs[first]]
    if differ:
        raise ValueError(f"runs in {out} used different episode configurations ({first}: {configs[first]} vs "
                         f"{differ[0]}: {configs[differ[0]]}); use one --out folder per configuration")
    return runs


def run_sort_key(label_run: tuple[str, dict[str, Any]]) -> tuple:
    """Order of runs in tables: oracle, noisy by (sigma_t, sigma_r, miss_rate), yolopose, yolopose-epnp, then
    other estimators; ties by label. ``label_run`` is (label, {"info": run.json, ...})."""
    label, run = label_run
    est = run["info"]["estimator"]
    kw = est["kwargs"]
    rank = ESTIMATOR_ORDER.index(est["name"]) if est["name"] in ESTIMATOR_ORDER else len(ESTIMATOR_ORDER)
    return (rank, kw.get("sigma_t", 0.0), kw.get("sigma_r", 0.0), kw.get("miss_rate", 0.0), label)


def common_episodes(runs: dict[str, dict[str, Any]]) -> set[tuple[str, int]]:
    """(object, seed) pairs recorded by every run."""
    common = set.intersection(*({(r["object"], r["seed"]) for r in run["records"]} for run in runs.values()))
    if not common:
        raise ValueError(f"the runs {sorted(runs)} share no (object, seed) episode; run them with the same --seed")
    return common


def summarize(runs: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Per-run statistics (runs of :func:`load_runs`) on the episodes common to all of them."""
    runs = dict(sorted(runs.items(), key=run_sort_key))
    common = common_episodes(runs)
    rows = []
    for label, run in runs.items():
        recs = [r for r in run["records"] if (r["object"], r["seed"]) in common]
        rows.append({"label": label, "estimator": run["info"]["estimator"], **group_stats(recs)})
    return {"episode_config": next(iter(runs.values()))["info"]["episode_config"], "common_episodes": len(common),
            "runs": rows}


def summary_markdown(summary: dict[str, Any]) -> str:
    def mm(v: float | None) -> str:
        return "-" if v is None else f"{v:.1f}"

    cfg = summary["episode_config"]
    lines = ["| Estimator | Success % (95 % CI) | Detected % | Median ADD (mm) | Median ADD-S (mm) | Latency (ms/frame) |",
             "|---|---:|---:|---:|---:|---:|"]
    for r in summary["runs"]:
        lines.append(f"| {r['label']} | {r['success_rate']:.1f} ({r['ci95'][0]:.0f}-{r['ci95'][1]:.0f}) | "
                     f"{r['detection_rate']:.1f} | {mm(r['median_add_mm'])} | {mm(r['median_add_s_mm'])} | "
                     f"{r['mean_latency_ms']:.1f} |")
    lines += ["", f"{summary['common_episodes']} episodes common to all runs; {len(cfg['objects'])} target objects, "
              f"control mode {cfg['control_mode']}, seed {cfg['seed']}, camera {cfg['camera_size'][0]}x"
              f"{cfg['camera_size'][1]} ({cfg['render_settings']})."]
    return "\n".join(lines) + "\n"


def pyplot():
    """matplotlib.pyplot on the non-interactive Agg backend (imported on first use)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_success_by_estimator(summary: dict[str, Any], path: Path) -> None:
    plt = pyplot()
    rows = summary["runs"]
    rates = np.array([r["success_rate"] for r in rows])
    err = np.array([[r["success_rate"] - r["ci95"][0], r["ci95"][1] - r["success_rate"]] for r in rows]).T
    fig, ax = plt.subplots(figsize=(max(4.0, 1.1 * len(rows) + 1.5), 4.0))
    ax.bar(range(len(rows)), rates, yerr=err, capsize=4, color="tab:blue")
    for i, r in enumerate(rows):  # above the bar (inside it a 0 % bar would draw white on white)
        ax.text(i, min(r["ci95"][1], 100.0) + 1.5, f"{r['successes']}/{r['episodes']}", ha="center",
                color="black", fontsize=8)
    ax.set_xticks(range(len(rows)), [r["label"] for r in rows], rotation=30, ha="right", fontsize=8)
    ax.set_ylim(0, 112)
    ax.set_ylabel("grasp success (%)")
    ax.set_title(f"Closed-loop success per estimator\n({summary['common_episodes']} episodes, 95 % CI)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_success_vs_add(runs: dict[str, dict[str, Any]], common: set, path: Path) -> None:
    plt = pyplot()
    recs = [r for run in runs.values() for r in run["records"] if (r["object"], r["seed"]) in common]
    edges = np.array(ADD_BINS_MM)
    labels = [f"{a:g}-{b:g}" if np.isfinite(b) else f">{a:g}" for a, b in zip(edges[:-1], edges[1:])] + ["missed"]
    groups: list[list[bool]] = [[] for _ in labels]
    for r in recs:
        k = len(labels) - 1 if r["add"] is None else int(np.searchsorted(edges, r["add"] * 1000.0, side="right") - 1)
        groups[k].append(bool(r["success"]))
    rates, err = [], []
    for g in groups:
        rate = 100.0 * sum(g) / len(g) if g else 0.0
        lo, hi = success_interval(sum(g), len(g)) if g else (0.0, 0.0)
        rates.append(rate)
        err.append([rate - 100.0 * lo, 100.0 * hi - rate] if g else [0.0, 0.0])
    err = np.array(err).T
    fig, ax = plt.subplots(figsize=(6.5, 4.0))
    ax.bar(range(len(labels)), rates, yerr=err, capsize=4, color="tab:green")
    for i, g in enumerate(groups):
        ax.text(i, 2, f"n={len(g)}", ha="center", fontsize=8)
    ax.set_xticks(range(len(labels)), labels)
    ax.set_xlabel("ADD of the target estimate used (mm)")
    ax.set_ylabel("grasp success (%)")
    ax.set_ylim(0, 110)
    ax.set_title("Success against pose error (all runs pooled, 95 % CI)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_noise_sweep(summary: dict[str, Any], path: Path) -> bool:
    """Success against noisy's sigma_t; returns False (no file) with fewer than two levels in a group."""
    groups: dict[tuple[float, float], list[dict[str, Any]]] = {}
    for r in summary["runs"]:
        if r["estimator"]["name"] == "noisy":
            kw = r["estimator"]["kwargs"]
            groups.setdefault((kw["sigma_r"], kw["miss_rate"]), []).append(r)
    groups = {k: v for k, v in groups.items() if len({r["estimator"]["kwargs"]["sigma_t"] for r in v}) >= 2}
    if not groups:
        return False
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    for (sigma_r, miss), rows in sorted(groups.items()):
        rows = sorted(rows, key=lambda r: r["estimator"]["kwargs"]["sigma_t"])
        x = [1000.0 * r["estimator"]["kwargs"]["sigma_t"] for r in rows]
        y = np.array([r["success_rate"] for r in rows])
        err = np.array([[r["success_rate"] - r["ci95"][0], r["ci95"][1] - r["success_rate"]] for r in rows]).T
        ax.errorbar(x, y, yerr=err, marker="o", capsize=3, label=f"noisy, rotation {sigma_r:g} deg, miss {miss:g}")
    for r, style in zip((r for r in summary["runs"] if r["estimator"]["name"] != "noisy"), ("--", ":", "-.", "-")):
        ax.axhline(r["success_rate"], linestyle=style, color="gray", label=r["label"])
    ax.set_xlabel("translation noise sigma per axis (mm)")
    ax.set_ylabel("grasp success (%)")
    ax.set_ylim(0, 105)
    ax.set_title(f"Noise sweep ({summary['common_episodes']} episodes per point, 95 % CI)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def write_report(out: str | os.PathLike) -> dict[str, Any]:
    """Write the summary files and plots into ``out``; returns the summary (with the names of the written ``files``)."""
    out = Path(out)
    runs = load_runs(out)
    summary = summarize(runs)
    common = common_episodes(runs)
    files = [out / "summary.json", out / "summary.md", out / "success_by_estimator.png", out / "success_vs_add.png"]
    (out / "summary.md").write_text(summary_markdown(summary))
    plot_success_by_estimator(summary, files[2])
    plot_success_vs_add(runs, common, files[3])
    if plot_noise_sweep(summary, out / "noise_sweep.png"):
        files.append(out / "noise_sweep.png")
    summary["files"] = [f.name for f in files]  # inside out
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary
