"""The leaderboard of an evaluation folder: one table per scenario over every run in it.

A run is a folder holding ``run.json`` and a non-empty ``episodes.jsonl`` (:mod:`ycb_grasp.tools.records`),
one or two levels under ``out``: pick runs are ``<out>/<label>/``, other scenarios may be
``<out>/<scenario>/<label>/``. A run's scenario is its ``episode_config["scenario"]`` (``"pick"`` when absent),
``<scenario>-visib<V>`` for a plan screened to targets less than V visible (:mod:`ycb_grasp.tools.screening`).

Per scenario, one row per run, ordered as :func:`ycb_grasp.tools.report.run_sort_key` orders them (oracle,
noisy by increasing sigma, the yolopose variants, then other estimators by label), with: episodes, success
rate with its 95 % Wilson interval, success relative to the oracle's on the episodes both ran, detection rate,
median ADD / ADD-S (mm), mean / median estimator latency (ms), and one count column per failure cause seen.
When the records carry ``target_visib_fract``, success per visibility bin (:data:`VISIBILITY_EDGES`) too.

Files written into ``out`` (:func:`write_leaderboard`):

* ``leaderboard.md`` / ``leaderboard.json``: the tables;
* ``leaderboard_<scenario>.png``: success with its interval, and the outcome of the episodes stacked by cause;
* ``leaderboard.html``: one static page (no server, no external resources) with the tables, the plots, the
  tolerance map of ``tolerance_dir`` when there is one, and ``<video>`` players for the replay videos found at
  ``<run>/videos/episode_<index:04d>.mp4``. It links the PNGs and videos by relative paths inside ``out``.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import quote

import numpy as np

from ycb_grasp.tasks.outcome import FAILURES
from ycb_grasp.tools.records import RECORDS, RUN_FILE, load_records, plan_name
from ycb_grasp.tools.report import group_stats, pyplot, run_sort_key, success_interval

DEFAULT_SCENARIO = "pick"
#: Failure causes in the order their columns appear; causes not listed here follow alphabetically.
FAILURE_ORDER = (*FAILURES, "out_of_range", "not_lifted")  # the last two: runs recorded before the causes
#: Inner edges of the ``target_visib_fract`` bins (fraction of the target visible, 0..1): < 0.5, 0.5-0.9, >= 0.9.
VISIBILITY_EDGES = (0.5, 0.9)
#: Replay videos shown as players per run; the rest are linked.
MAX_VIDEOS_PER_RUN = 24
TOLERANCE_FILES = ("tolerance.json", "tolerance.png", "tolerance.md")
REQUIRED_FIELDS = ("object", "seed", "detected", "add", "add_s", "latency_s", "success", "failure")
_VIDEO = re.compile(r"episode_(\d+)\.mp4")


@dataclass
class Run:
    """One run folder: ``path`` relative to the evaluation folder (POSIX), its ``run.json`` and records."""

    path: str
    label: str
    scenario: str
    info: dict[str, Any]
    records: list[dict[str, Any]]
    videos: dict[int, str] = field(default_factory=dict)  # episode index -> video path relative to out (POSIX)


# ---------------------------------------------------------------------- reading the runs
def find_runs(out: str | os.PathLike) -> list[Run]:
    """Every run with at least one record at depth 1 or 2 under ``out``, in path order.

    Raises:
        ValueError: ``out`` is not a folder, holds no run, or a ``run.json`` or record is malformed.
    """
    out = Path(out)
    if not out.is_dir():
        raise ValueError(f"{out} is not a folder; pass the --out folder of ycb-grasp evaluate")
    runs = []
    for run_file in sorted([*out.glob(f"*/{RUN_FILE}"), *out.glob(f"*/*/{RUN_FILE}")]):
        run_dir = run_file.parent
        records = load_records(run_dir / RECORDS)
        if not records:
            continue
        try:
            info = json.loads(run_file.read_text())
        except json.JSONDecodeError as err:
            raise ValueError(f"{run_file}: not JSON ({err})") from err
        if not isinstance(info, dict) or not isinstance(info.get("estimator"), dict) or "name" not in info["estimator"]:
            raise ValueError(f"{run_file}: no estimator name; is it a run.json of ycb-grasp evaluate?")
        if info.get("task") == "clear":
            continue  # clear-the-table runs have their own table (clear_table.md in the run folder)
        info["estimator"].setdefault("kwargs", {})
        for n, r in enumerate(records, 1):
            missing = [k for k in REQUIRED_FIELDS if k not in r]
            if missing:
                raise ValueError(f"{run_dir / RECORDS}:{n}: record lacks {', '.join(missing)}")
        rel = run_dir.relative_to(out).as_posix()
        config = info.get("episode_config") or {}
        scenario = plan_name(str(config.get("scenario") or records[0].get("scenario") or DEFAULT_SCENARIO),
                             config.get("target_visibility_below"))
        runs.append(Run(path=rel, label=str(info.get("label") or run_dir.name), scenario=scenario, info=info,
                        records=records, videos=_videos(run_dir, rel)))
    if not runs:
        raise ValueError(f"{out} holds no evaluation runs (<label>/{RUN_FILE} or <scenario>/<label>/{RUN_FILE} "
                         f"with {RECORDS}); run ycb-grasp evaluate first")
    return runs


def _videos(run_dir: Path, rel: str) -> dict[int, str]:
    found = {}
    for p in sorted((run_dir / "videos").glob("episode_*.mp4")):
        m = _VIDEO.fullmatch(p.name)
        if m:
            found[int(m.group(1))] = f"{rel}/videos/{p.name}"
    return found


# ---------------------------------------------------------------------- statistics
def _key(r: dict[str, Any]) -> tuple[str, int]:
    return r["object"], r["seed"]


def _oracle(runs: list[Run]) -> Run | None:
    """The reference run: an oracle run with the default policy if there is one, else the first oracle run."""
    oracles = [r for r in runs if r.info["estimator"].get("name") == "oracle"]
    default = [r for r in oracles if (r.info.get("policy") or {}).get("name", "scripted") == "scripted"
               and not (r.info.get("policy") or {}).get("kwargs")]
    return (default or oracles or [None])[0]


def versus_oracle(run: Run, oracle: Run | None) -> dict[str, Any] | None:
    """Success of ``run`` over the oracle's on the (object, seed) episodes both ran.

    Returns {"ratio" (None when the oracle had no success), "common_episodes", "successes", "oracle_successes"},
    or None without an oracle run or a common episode.
    """
    if oracle is None:
        return None
    mine = {_key(r): bool(r["success"]) for r in run.records}
    ref = {_key(r): bool(r["success"]) for r in oracle.records}
    common = mine.keys() & ref.keys()
    if not common:
        return None
    k, k_ref = sum(mine[e] for e in common), sum(ref[e] for e in common)
    return {"ratio": k / k_ref if k_ref else None, "common_episodes": len(common), "successes": k,
            "oracle_successes": k_ref}


def visibility_bin(fract: float | None) -> str:
    """The label of the visibility bin of a ``target_visib_fract`` (0..1), ``"unknown"`` for None."""
    if fract is None:
        return "unknown"
    lo, hi = VISIBILITY_EDGES
    return f"< {lo:g}" if fract < lo else (f"{lo:g}-{hi:g}" if fract < hi else f">= {hi:g}")


def _visibility_labels() -> list[str]:
    lo, hi = VISIBILITY_EDGES
    return [f"< {lo:g}", f"{lo:g}-{hi:g}", f">= {hi:g}", "unknown"]


def _rate(records: list[dict[str, Any]]) -> dict[str, Any]:
    n, k = len(records), sum(bool(r["success"]) for r in records)
    if not n:
        return {"episodes": 0, "successes": 0, "success_rate": None, "ci95": None}
    lo, hi = success_interval(k, n)
    return {"episodes": n, "successes": k, "success_rate": 100.0 * k / n, "ci95": [100.0 * lo, 100.0 * hi]}


def failure_causes(records: list[dict[str, Any]]) -> list[str]:
    """The failure causes that occur in ``records``, in column order (:data:`FAILURE_ORDER`, then alphabetical)."""
    seen = {str(r["failure"]) for r in records if not r["success"] and r["failure"] is not None}
    return sorted(seen, key=lambda c: (FAILURE_ORDER.index(c) if c in FAILURE_ORDER else len(FAILURE_ORDER), c))


def run_row(run: Run, label: str, oracle: Run | None, causes: list[str], bins: list[str] | None) -> dict[str, Any]:
    """One leaderboard row: :func:`~ycb_grasp.tools.report.group_stats` of the run's episodes, plus the oracle
    ratio, median latency (ms), failure counts per cause in ``causes``, success per visibility bin in ``bins``
    and the replay videos."""
    recs = run.records
    row = {"label": label, "path": run.path, "estimator": run.info["estimator"],
           "policy": run.info.get("policy"), **group_stats(recs)}
    row["median_latency_ms"] = 1000.0 * float(np.median([r["latency_s"] for r in recs]))
    counts = Counter(str(r["failure"]) for r in recs if not r["success"] and r["failure"] is not None)
    row["failures"] = {c: counts.get(c, 0) for c in causes}
    row["vs_oracle"] = versus_oracle(run, oracle)
    if bins is not None:
        row["visibility"] = {b: _rate([r for r in recs if visibility_bin(r.get("target_visib_fract")) == b])
                             for b in bins}
    by_episode = {r.get("episode"): r for r in recs}
    row["videos"] = [{"episode": i, "path": p, "object": by_episode.get(i, {}).get("object"),
                      "success": by_episode.get(i, {}).get("success"), "failure": by_episode.get(i, {}).get("failure")}
                     for i, p in sorted(run.videos.items())]
    return row


def scenario_file_stem(scenario: str) -> str:
    """``leaderboard_<scenario>`` with every character outside [A-Za-z0-9_.-] replaced by ``_``."""
    return "leaderboard_" + re.sub(r"[^A-Za-z0-9_.-]+", "_", scenario)


def scenario_table(scenario: str, runs: list[Run]) -> dict[str, Any]:
    """The table of one scenario's runs (JSON-able); a label that two runs share is shown as their paths."""
    runs = sorted(runs, key=lambda r: (run_sort_key((r.label, {"info": r.info})), r.path))
    repeated = {k for k, n in Counter(r.label for r in runs).items() if n > 1}
    records = [rec for r in runs for rec in r.records]
    causes = failure_causes(records)
    bins = None
    if any(rec.get("target_visib_fract") is not None for rec in records):
        present = {visibility_bin(rec.get("target_visib_fract")) for rec in records}
        bins = [b for b in _visibility_labels() if b in present]
    oracle = _oracle(runs)
    configs = {json.dumps(r.info.get("episode_config"), sort_keys=True) for r in runs}
    notes = []
    if len(configs) > 1:
        notes.append(f"the runs used {len(configs)} different episode configurations: compare them on the "
                     "episodes they share (the oracle ratio does)")
    if oracle is None:
        notes.append("no oracle run, so no success relative to the oracle")
    rows = [run_row(r, r.path if r.label in repeated else r.label, oracle, causes, bins) for r in runs]
    return {"scenario": scenario, "plot": scenario_file_stem(scenario) + ".png", "failure_causes": causes,
            "visibility_bins": bins, "oracle": next((row["label"] for row, r in zip(rows, runs) if r is oracle), None),
            "notes": notes, "runs": rows}


def tolerance_folder(out: str | os.PathLike, tolerance_dir: str | os.PathLike | None = None) -> Path | None:
    """``tolerance_dir``, checked, or ``<out>/tolerance`` when it is a folder, else None.

    Raises:
        ValueError: a given ``tolerance_dir`` is not a folder.
    """
    if tolerance_dir is None:
        default = Path(out) / "tolerance"
        return default if default.is_dir() else None
    if not Path(tolerance_dir).is_dir():
        raise ValueError(f"tolerance folder {tolerance_dir} is not a folder "
                         f"(it should hold {', '.join(TOLERANCE_FILES)})")
    return Path(tolerance_dir)


def _inside(path: Path, folder: Path) -> str | None:
    try:
        return path.resolve().relative_to(folder.resolve()).as_posix()
    except ValueError:
        return None


def _tolerance(out: Path, tdir: Path | None) -> dict[str, Any] | None:
    """What the leaderboard shows of a tolerance map: its files, Markdown, and the PNG / JSON paths relative to
    ``out`` (``leaderboard_tolerance.*``, the copies :func:`write_leaderboard` makes, when outside ``out``)."""
    if tdir is None:
        return None
    files = [f for f in TOLERANCE_FILES if (tdir / f).is_file()]
    tol = {"dir": _inside(tdir, out) or tdir.name, "files": files,
           "markdown": (tdir / "tolerance.md").read_text() if "tolerance.md" in files else None}
    for name, key in (("tolerance.png", "png"), ("tolerance.json", "json")):
        tol[key] = (_inside(tdir / name, out) or "leaderboard_" + name) if name in files else None
    return tol


def leaderboard(out: str | os.PathLike, tolerance_dir: str | os.PathLike | None = None) -> dict[str, Any]:
    """The leaderboard data of ``out`` (JSON-able): {"scenarios": [table per scenario, ``"pick"`` first],
    "tolerance": see :func:`_tolerance`, or None}; ``tolerance_dir`` as in :func:`tolerance_folder`.

    Raises:
        ValueError: as :func:`find_runs` and :func:`tolerance_folder`.
    """
    runs = find_runs(out)
    by_scenario: dict[str, list[Run]] = {}
    for r in runs:
        by_scenario.setdefault(r.scenario, []).append(r)
    order = sorted(by_scenario, key=lambda s: (s != DEFAULT_SCENARIO, s))
    return {"scenarios": [scenario_table(s, by_scenario[s]) for s in order],
            "tolerance": _tolerance(Path(out), tolerance_folder(out, tolerance_dir))}


# ---------------------------------------------------------------------- markdown
def _num(v: float | None, digits: int = 1) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def success_cell(stats: dict[str, Any]) -> str:
    """``"rate (lo-hi)"`` in %, one decimal, e.g. ``"92.1 (82.7-96.6)"``; ``"-"`` for no episodes."""
    if not stats["episodes"]:
        return "-"
    return f"{stats['success_rate']:.1f} ({stats['ci95'][0]:.1f}-{stats['ci95'][1]:.1f})"


def oracle_cell(vs: dict[str, Any] | None, episodes: int) -> str:
    """``"0.94"`` (x oracle), with ``" (on N)"`` when only N of the run's episodes are shared with the oracle."""
    if vs is None or vs["ratio"] is None:
        return "-"
    return f"{vs['ratio']:.2f}" + ("" if vs["common_episodes"] == episodes else f" (on {vs['common_episodes']})")


def table_columns(table: dict[str, Any]) -> list[str]:
    """Column headers of a scenario's main table (the same in Markdown and HTML)."""
    return ["Run", "Episodes", "Success % (95 % CI)", "x oracle", "Detected %", "Median ADD (mm)",
            "Median ADD-S (mm)", "Latency mean / median (ms)", *table["failure_causes"]]


def table_cells(row: dict[str, Any], table: dict[str, Any]) -> list[str]:
    """One row's cells, in :func:`table_columns` order."""
    return [row["label"], str(row["episodes"]), success_cell(row), oracle_cell(row["vs_oracle"], row["episodes"]),
            _num(row["detection_rate"]), _num(row["median_add_mm"]), _num(row["median_add_s_mm"]),
            f"{row['mean_latency_ms']:.1f} / {row['median_latency_ms']:.1f}",
            *(str(row["failures"][c]) for c in table["failure_causes"])]


def visibility_cells(row: dict[str, Any], table: dict[str, Any]) -> list[str]:
    """``"k/n: success cell"`` per visibility bin of ``table``, after the run label."""
    return [row["label"], *(f"{v['successes']}/{v['episodes']}: {success_cell(v)}" if v["episodes"] else "-"
                            for v in (row["visibility"][b] for b in table["visibility_bins"]))]


def _md_table(header: list[str], rows: list[list[str]]) -> list[str]:
    esc = [[c.replace("|", "\\|") for c in r] for r in [header, *rows]]
    return ["| " + " | ".join(esc[0]) + " |", "|---|" + "---:|" * (len(header) - 1),
            *("| " + " | ".join(r) + " |" for r in esc[1:])]


def leaderboard_markdown(board: dict[str, Any]) -> str:
    """``leaderboard.md``: per scenario the main table, the visibility table and the plot."""
    lines = ["# Leaderboard", "",
             "Success with its 95 % Wilson interval; x oracle = success over the oracle's on the episodes both "
             "ran; ADD / ADD-S of the target estimate used; failure columns count episodes by cause.", ""]
    for t in board["scenarios"]:
        lines += [f"## Scenario `{t['scenario']}`", ""]
        lines += _md_table(table_columns(t), [table_cells(r, t) for r in t["runs"]])
        if t["visibility_bins"]:
            lines += ["", "Success by visible fraction of the target (`target_visib_fract`):", ""]
            lines += _md_table(["Run", *t["visibility_bins"]], [visibility_cells(r, t) for r in t["runs"]])
        lines += ["", *(f"Note: {n}." for n in t["notes"]), f"![{t['scenario']}]({t['plot']})", ""]
    tol = board["tolerance"]
    if tol is not None and (tol["markdown"] or "tolerance.png" in tol["files"]):
        lines += ["## Tolerance", ""]
        if tol["markdown"]:
            lines += [tol["markdown"].rstrip(), ""]
        if "tolerance.png" in tol["files"]:
            lines += [f"![tolerance]({tol['png']})", ""]
    return "\n".join(lines)


# ---------------------------------------------------------------------- plot
def plot_scenario(table: dict[str, Any], path: Path) -> None:
    """``leaderboard_<scenario>.png``: success per run with its 95 % interval (left), and each run's episodes
    as stacked percentages of success and of each failure cause (right)."""
    import matplotlib

    plt = pyplot()
    rows = table["runs"]
    x = np.arange(len(rows))
    labels = [r["label"] for r in rows]
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(max(8.0, 1.6 * len(rows) + 3.0), 4.5))
    rates = np.array([r["success_rate"] for r in rows])
    err = np.array([[r["success_rate"] - r["ci95"][0], r["ci95"][1] - r["success_rate"]] for r in rows]).T
    ax.bar(x, rates, yerr=err, capsize=4, color="tab:blue")
    for i, r in enumerate(rows):
        ax.text(i, min(r["ci95"][1], 100.0) + 1.5, f"{r['successes']}/{r['episodes']}", ha="center", fontsize=8)
    ax.set_ylim(0, 112)
    ax.set_ylabel("grasp success (%)")
    ax.set_title("Success (95 % Wilson CI)", fontsize=10)
    bottom = rates.copy()
    bx.bar(x, rates, color="tab:green", label="success")
    green = matplotlib.colors.to_hex("tab:green")
    colors = [c for c in (*matplotlib.colormaps["tab10"].colors, *matplotlib.colormaps["Dark2"].colors)
              if matplotlib.colors.to_hex(c) != green]
    for j, cause in enumerate(table["failure_causes"]):
        share = np.array([100.0 * r["failures"][cause] / r["episodes"] for r in rows])
        bx.bar(x, share, bottom=bottom, color=colors[(j + 2) % len(colors)], label=cause)
        bottom += share
    bx.set_ylim(0, 100)
    bx.set_ylabel("episodes (%)")
    bx.set_title("Outcome by cause", fontsize=10)
    bx.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    for a in (ax, bx):
        a.set_xticks(x, labels, rotation=30, ha="right", fontsize=8)
    fig.suptitle(f"Scenario {table['scenario']}", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---------------------------------------------------------------------- HTML
HTML_TEMPLATE = """<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>Leaderboard</title>
<style>
body { font-family: sans-serif; margin: 2em; color: #222; max-width: 90em; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }
th, td { border: 1px solid #bbb; padding: 0.3em 0.6em; }
th { background: #eef; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
img.plot { max-width: 100%; display: block; margin: 1em 0; }
.missing { color: #b00; font-weight: bold; }
.replays { display: flex; flex-wrap: wrap; gap: 1em; }
figure { margin: 0; }
figcaption { font-size: 0.85em; }
video { width: 20em; background: #000; }
</style>
</head>
<body>
<h1>Leaderboard</h1>
<p>Success with its 95 % Wilson interval; x oracle = success over the oracle's on the episodes both ran; ADD / ADD-S
of the target estimate used; failure columns count episodes by cause.</p>
<nav><ul>
{% for t in scenarios %}<li><a href="#scenario-{{ t.stem }}">{{ t.scenario }}</a> ({{ t.runs|length }} runs)</li>
{% endfor %}{% if tolerance %}<li><a href="#tolerance">tolerance</a></li>{% endif %}
</ul></nav>
{% for t in scenarios %}
<section class="scenario" id="scenario-{{ t.stem }}" data-scenario="{{ t.scenario }}">
<h2>Scenario {{ t.scenario }}</h2>
<table class="leaderboard" data-scenario="{{ t.scenario }}">
<thead><tr>{% for c in t.columns %}<th>{{ c }}</th>{% endfor %}</tr></thead>
<tbody>
{% for r in t.rows %}<tr data-run="{{ r.path }}" title="{{ r.spec }}">{% for c in r.cells %}<td{% if not loop.first %} class="num"{% endif %}>{{ c }}</td>{% endfor %}</tr>
{% endfor %}</tbody>
</table>
{% if t.visibility_bins %}
<p>Success by visible fraction of the target (target_visib_fract):</p>
<table class="visibility" data-scenario="{{ t.scenario }}">
<thead><tr><th>Run</th>{% for b in t.visibility_bins %}<th>{{ b }}</th>{% endfor %}</tr></thead>
<tbody>
{% for cells in t.visibility_rows %}<tr>{% for c in cells %}<td{% if not loop.first %} class="num"{% endif %}>{{ c }}</td>{% endfor %}</tr>
{% endfor %}</tbody>
</table>
{% endif %}
{% for n in t.notes %}<p class="note">Note: {{ n }}.</p>
{% endfor %}
<img class="plot" src="{{ t.plot_url }}" alt="success and failure causes, scenario {{ t.scenario }}">
{% if t.videos %}
<h3>Replays</h3>
{% for run in t.videos %}
<h4>{{ run.label }}</h4>
<div class="replays">
{% for v in run.shown %}<figure><video controls preload="metadata" src="{{ v.url }}"></video>
<figcaption>episode {{ v.episode }}{% if v.object %}, {{ v.object }}{% endif %}: {{ v.outcome }}</figcaption></figure>
{% endfor %}</div>
{% if run.linked %}<p>More replays: {% for v in run.linked %}<a href="{{ v.url }}">episode {{ v.episode }}</a>{% if not loop.last %}, {% endif %}{% endfor %}</p>{% endif %}
{% endfor %}
{% endif %}
</section>
{% endfor %}
{% if tolerance %}
<section id="tolerance">
<h2>Tolerance</h2>
{% if tolerance.html %}{{ tolerance.html|safe }}{% endif %}
{% if tolerance.png_url %}<img class="plot" src="{{ tolerance.png_url }}" alt="tolerance map">{% endif %}
{% if tolerance.json_url %}<p><a href="{{ tolerance.json_url }}">tolerance.json</a></p>{% endif %}
</section>
{% endif %}
<p id="load-status">Loading images and videos...</p>
<script>
// Marks what loaded: a broken image or video gets a visible notice; the page's attributes count them.
window.addEventListener("load", function () {
  var root = document.documentElement, status = document.getElementById("load-status");
  var imgs = Array.prototype.slice.call(document.images);
  var vids = Array.prototype.slice.call(document.querySelectorAll("video"));
  function notice(el, what) {
    if (el.dataset.broken) return;
    el.dataset.broken = "1";
    var p = document.createElement("p");
    p.className = "missing";
    p.textContent = what + " not found or not playable: " + el.getAttribute("src");
    el.insertAdjacentElement("afterend", p);
  }
  function update() {
    var okImgs = imgs.filter(function (i) { return i.complete && i.naturalWidth > 0; }).length;
    var okVids = vids.filter(function (v) { return v.readyState >= 1 && !v.error; }).length;
    imgs.forEach(function (i) { if (i.complete && i.naturalWidth === 0) notice(i, "image"); });
    vids.forEach(function (v) { if (v.error) notice(v, "video"); });
    root.dataset.imagesLoaded = okImgs + "/" + imgs.length;
    root.dataset.videosReady = okVids + "/" + vids.length;
    status.textContent = okImgs + " of " + imgs.length + " images loaded, " + okVids + " of " + vids.length +
      " videos ready.";
  }
  vids.forEach(function (v) { v.addEventListener("loadedmetadata", update); v.addEventListener("error", update); });
  update();
});
</script>
</body>
</html>
"""


def _url(rel: str) -> str:
    return quote(rel, safe="/")


def _outcome(v: dict[str, Any]) -> str:
    if v["success"] is None:
        return "no record"
    return "success" if v["success"] else f"failure ({v['failure']})"


def leaderboard_html(board: dict[str, Any]) -> str:
    """``leaderboard.html`` of :func:`leaderboard`'s data (paths in it relative to the page's folder)."""
    import jinja2
    import markdown

    scenarios = []
    for t in board["scenarios"]:
        videos = []
        for r in t["runs"]:
            vs = [{**v, "url": _url(v["path"]), "outcome": _outcome(v)} for v in r["videos"]]
            if vs:
                videos.append({"label": r["label"], "shown": vs[:MAX_VIDEOS_PER_RUN],
                               "linked": vs[MAX_VIDEOS_PER_RUN:]})
        scenarios.append({**t, "stem": scenario_file_stem(t["scenario"])[len("leaderboard_"):],
                          "plot_url": _url(t["plot"]), "columns": table_columns(t), "videos": videos,
                          "rows": [{"path": r["path"], "cells": table_cells(r, t),
                                    "spec": json.dumps({"estimator": r["estimator"], "policy": r["policy"]})}
                                   for r in t["runs"]],
                          "visibility_rows": ([visibility_cells(r, t) for r in t["runs"]]
                                              if t["visibility_bins"] else [])})
    tol = board["tolerance"]
    tolerance = None
    if tol is not None and tol["files"]:
        tolerance = {"html": markdown.markdown(tol["markdown"], extensions=["tables"]) if tol["markdown"] else None,
                     "png_url": _url(tol["png"]) if tol["png"] else None,
                     "json_url": _url(tol["json"]) if tol["json"] else None}
    env = jinja2.Environment(autoescape=True, undefined=jinja2.StrictUndefined)
    return env.from_string(HTML_TEMPLATE).render(scenarios=scenarios, tolerance=tolerance)


# ---------------------------------------------------------------------- writing
def write_leaderboard(out: str | os.PathLike, tolerance_dir: str | os.PathLike | None = None) -> dict[str, Any]:
    """Write ``leaderboard.md``, ``leaderboard.json``, ``leaderboard_<scenario>.png`` and ``leaderboard.html``
    into ``out``; returns the leaderboard data (:func:`leaderboard`) with ``files``, the names written.

    ``tolerance_dir`` (default ``<out>/tolerance`` when present) is where ``tolerance.{json,png,md}`` of a
    tolerance map are looked for; a PNG or JSON outside ``out`` is copied in as ``leaderboard_tolerance.*``, so
    the page links only files inside ``out``.

    Raises:
        ValueError: ``out`` holds no runs, a run file is malformed, or ``tolerance_dir`` is not a folder.
    """
    out = Path(out)
    tdir = tolerance_folder(out, tolerance_dir)
    board = leaderboard(out, tdir)
    files = []
    for t in board["scenarios"]:
        plot_scenario(t, out / t["plot"])
        files.append(t["plot"])
    tol = board["tolerance"]
    for name, key in (("tolerance.png", "png"), ("tolerance.json", "json")):
        if tol is not None and tol[key] is not None and _inside(tdir / name, out) is None:
            shutil.copyfile(tdir / name, out / tol[key])
            files.append(tol[key])
    (out / "leaderboard.md").write_text(leaderboard_markdown(board))
    (out / "leaderboard.html").write_text(leaderboard_html(board))
    board["files"] = ["leaderboard.md", "leaderboard.json", *files, "leaderboard.html"]
    (out / "leaderboard.json").write_text(json.dumps(board, indent=2))
    return board
