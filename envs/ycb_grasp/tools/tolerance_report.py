"""A tolerance map from its cells' records: success curves, their monotone fit, tolerances, JSON, Markdown, plots.

Per object and axis, the curve is the success rate against the unsigned error magnitude, starting
with the unperturbed cell at 0. Cell counts are small, so the curve used for tolerances and
predictions is its *fit*: the non-increasing curve closest to the rates in the least-squares sense,
each point weighted by its episodes (``scipy.optimize.isotonic_regression``; success cannot grow
with the error except by chance, and one unlucky cell should not end a tolerance early).

The tolerance of an axis is the largest error at which the fit stays >= :data:`THRESHOLD` (90 %) of
the fit's unperturbed rate: the first crossing of that level, linear between grid magnitudes. When
the fit never drops below it, the tolerance is the largest magnitude measured and ``censored`` is
true (the tolerance is at least that). An object that never succeeds unperturbed has no tolerance
(null).

``tolerance.json``::

    {"threshold": 0.9, "grid": {...}, "episode_config": {...},
     "objects": {"025_mug": {"obj_id": 14,
        "unperturbed": {"successes": 12, "episodes": 12, "rate": 1.0, "ci95": [0.76, 1.0]},
        "axes": {"x": {"unit": "mm", "magnitudes": [0, 5, 10, 20, 40], "successes": [...],
                       "episodes": [...], "rate": [...], "fit": [...], "tolerance": 14.2, "censored": false},
                 ...}}}}

Rates are fractions in [0, 1] (null for a cell without episodes); magnitudes are unsigned, mm or deg.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.optimize import isotonic_regression

from ycb_grasp.tools.report import pyplot, success_interval

from ycb_grasp.tools.tolerance_grid import BASELINE, Cell, ToleranceGrid, load_cells

if TYPE_CHECKING:
    from ycb_grasp.tools.episodes import EpisodeConfig

THRESHOLD = 0.9
MAP_FILE, TABLE_FILE, OVERVIEW_FILE, CURVES_DIR = "tolerance.json", "tolerance.md", "tolerance.png", "curves"


def monotone_fit(rates: list[float | None], weights: list[int]) -> list[float | None]:
    """The non-increasing weighted least-squares fit of ``rates`` (cells without episodes stay None)."""
    idx = [i for i, (r, w) in enumerate(zip(rates, weights)) if r is not None and w > 0]
    out: list[float | None] = [None] * len(rates)
    if idx:
        fit = isotonic_regression([rates[i] for i in idx], weights=[float(weights[i]) for i in idx],
                                  increasing=False).x
        for i, v in zip(idx, fit):
            out[i] = float(v)
    return out


def tolerance_of(magnitudes: list[float], fit: list[float | None],
                 threshold: float = THRESHOLD) -> tuple[float | None, bool]:
    """(tolerance, censored) of one fitted curve: the error where ``fit`` first drops below ``threshold`` times
    its value at magnitude 0 (``magnitudes[0]`` must be 0), interpolated linearly; see the module docstring."""
    pts = [(m, f) for m, f in zip(magnitudes, fit) if f is not None]
    if not pts or pts[0][0] != 0:
        raise ValueError("a curve starts with the unperturbed cell (magnitude 0, with episodes)")
    level = threshold * pts[0][1]
    if pts[0][1] <= 0:
        return None, False
    for (m0, f0), (m1, f1) in zip(pts, pts[1:]):
        if f1 < level:
            return float(m0 + (f0 - level) / (f0 - f1) * (m1 - m0)), False
    return float(pts[-1][0]), True


def curve(baseline: list[dict[str, Any]], cells: list[tuple[float, list[dict[str, Any]]]], unit: str,
          threshold: float = THRESHOLD) -> dict[str, Any]:
    """One axis's curve from the unperturbed records and (magnitude, records) per cell."""
    mags = [0.0] + [float(m) for m, _ in cells]
    groups = [baseline] + [recs for _, recs in cells]
    successes = [sum(bool(r["success"]) for r in g) for g in groups]
    episodes = [len(g) for g in groups]
    rates = [s / n if n else None for s, n in zip(successes, episodes)]
    fit = monotone_fit(rates, episodes)
    tol, censored = tolerance_of(mags, fit, threshold) if episodes[0] else (None, False)
    return {"unit": unit, "magnitudes": mags, "successes": successes, "episodes": episodes, "rate": rates,
            "fit": fit, "tolerance": tol, "censored": censored}


def summarize_map(cells: dict, grid: ToleranceGrid, threshold: float = THRESHOLD) -> dict[str, dict[str, Any]]:
    """Per object of ``grid``: unperturbed rate and one curve per axis, from the records of its planned episodes.

    ``cells`` maps :class:`~ycb_grasp.tools.tolerance_grid.Cell` -> records (:func:`~ycb_grasp.tools.tolerance_grid.load_cells`).
    """
    planned = {(c, e.target, e.seed) for c, e, _ in grid.plan()}
    by_cell: dict[tuple[Any, str], list[dict[str, Any]]] = {}
    for cell, records in cells.items():
        for r in records:
            if (cell, r["object"], r["seed"]) in planned:
                by_cell.setdefault((cell, r["object"]), []).append(r)
    objects = {}
    for name in grid.objects:
        base = by_cell.get((BASELINE, name), [])
        wins = sum(bool(r["success"]) for r in base)
        lo, hi = success_interval(wins, len(base)) if base else (None, None)
        entry = {"obj_id": None, "unperturbed": {"successes": wins, "episodes": len(base),
                                                 "rate": wins / len(base) if base else None, "ci95": [lo, hi]},
                 "axes": {}}
        for axis in grid.axes:
            unit = Cell(axis, 1.0).unit
            entry["axes"][axis] = curve(base, [(m, by_cell.get((Cell(axis, m), name), []))
                                               for m in grid.magnitudes(axis)], unit, threshold)
        objects[name] = entry
    return objects


def _fmt_tol(c: dict[str, Any]) -> str:
    if c["tolerance"] is None:
        return "-"
    return (">= " if c["censored"] else "") + f"{c['tolerance']:.0f}"


def map_markdown(summary: dict[str, Any]) -> str:
    """The table of tolerances: one row per object, one column per axis (mm or deg)."""
    axes = list(next(iter(summary["objects"].values()))["axes"]) if summary["objects"] else []
    units = {a: summary["objects"][next(iter(summary["objects"]))]["axes"][a]["unit"] for a in axes}
    lines = [f"Grasp tolerance: the largest error at which success stays >= {summary['threshold'] * 100:g} % of the "
             "unperturbed rate (monotone fit of the cells, linear between magnitudes; `>=` = never dropped below "
             "within the grid; `-` = no unperturbed success). Translations along the table frame (mm), rotations "
             "about the object's own axes (deg).", "",
             "| object | unperturbed | " + " | ".join(f"{a} ({units[a]})" for a in axes) + " |",
             "|---|---:|" + "---:|" * len(axes)]
    for name, o in summary["objects"].items():
        u = o["unperturbed"]
        base = f"{u['successes']}/{u['episodes']}"
        lines.append(f"| {name} | {base} | " + " | ".join(_fmt_tol(o["axes"][a]) for a in axes) + " |")
    g = summary["grid"]
    lines += ["", f"{g['episodes_per_cell']} episodes per cell ({g['baseline_episodes']} unperturbed) per object; "
              f"translation magnitudes {', '.join(f'{m:g}' for m in g['magnitudes_mm'])} mm, rotation "
              f"{', '.join(f'{m:g}' for m in g['magnitudes_deg'])} deg; signs alternate; base seed {g['seed']}; "
              f"control mode {summary['episode_config']['control_mode']}."]
    return "\n".join(lines) + "\n"


def plot_object(name: str, entry: dict[str, Any], threshold: float, path: Path) -> None:
    """Success rate (points) and monotone fit (lines) per axis: translation and rotation side by side."""
    plt = pyplot()
    fig, panels = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, unit, title in zip(panels, ("mm", "deg"), ("translation, table frame", "rotation, object frame")):
        shown = [(a, c) for a, c in entry["axes"].items() if c["unit"] == unit]
        for (axis, c), colour in zip(shown, ("C0", "C1", "C2")):
            m = np.array(c["magnitudes"], dtype=float)
            keep = [i for i, r in enumerate(c["rate"]) if r is not None]
            ax.plot(m[keep], [100 * c["rate"][i] for i in keep], "o", color=colour, alpha=0.6)
            ax.plot(m[keep], [100 * c["fit"][i] for i in keep], "-", color=colour,
                    label=f"{axis}: tolerance {_fmt_tol(c)} {unit}")
            if c["fit"][0] is not None:
                ax.axhline(100 * threshold * c["fit"][0], color=colour, ls=":", lw=0.8)
        ax.set_xlabel(f"|error| ({unit})")
        ax.set_title(title)
        ax.set_ylim(-5, 105)
        ax.grid(alpha=0.3)
        if shown:
            ax.legend(fontsize=8)
    panels[0].set_ylabel("grasp success (%)")
    u = entry["unperturbed"]
    fig.suptitle(f"{name}: unperturbed {u['successes']}/{u['episodes']}; dotted: {threshold * 100:g} % of it; "
                 "points: cells, lines: monotone fit")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_overview(summary: dict[str, Any], path: Path) -> None:
    """Tolerances of every object and axis as two heat maps (translation mm, rotation deg); ``>=`` marks censored."""
    plt = pyplot()
    names = list(summary["objects"])
    axes = list(summary["objects"][names[0]]["axes"]) if names else []
    groups = [(unit, [a for a in axes if summary["objects"][names[0]]["axes"][a]["unit"] == unit]) for unit in ("mm", "deg")]
    groups = [(u, g) for u, g in groups if g]
    fig, panels = plt.subplots(1, max(len(groups), 1), figsize=(3 + 1.6 * len(axes), 1.2 + 0.32 * len(names)),
                               squeeze=False)
    for ax, (unit, cols) in zip(panels[0], groups):
        curves = [[summary["objects"][n]["axes"][a] for a in cols] for n in names]
        values = np.array([[np.nan if c["tolerance"] is None else c["tolerance"] for c in row] for row in curves])
        top = max(max(c["magnitudes"]) for row in curves for c in row)
        ax.imshow(values, cmap="viridis", vmin=0, vmax=top, aspect="auto")
        for i, row in enumerate(curves):
            for j, c in enumerate(row):
                ax.text(j, i, _fmt_tol(c), ha="center", va="center", fontsize=7,
                        color="k" if c["tolerance"] is not None and c["tolerance"] > 0.6 * top else "w")
        ax.set_xticks(range(len(cols)), [f"{a} ({unit})" for a in cols])
        ax.set_yticks(range(len(names)), names if ax is panels[0][0] else [""] * len(names), fontsize=7)
    fig.suptitle(f"Grasp tolerance: largest error keeping >= {summary['threshold'] * 100:g} % of the unperturbed success",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write_map(out: str | os.PathLike, grid: ToleranceGrid, config: "EpisodeConfig",
              threshold: float = THRESHOLD) -> dict[str, Any]:
    """Summarise the cells under ``out`` for ``grid`` into ``tolerance.json``, ``tolerance.md``, ``tolerance.png``
    (every tolerance) and ``curves/<object>.png``; returns the JSON's dict."""
    from ycb_grasp.sim.objects import spec as object_spec

    out = Path(out)
    objects = summarize_map(load_cells(out), grid, threshold)
    for name, entry in objects.items():
        entry["obj_id"] = object_spec(name).obj_id
    summary = {"threshold": threshold, "grid": grid.to_dict(), "episode_config": config.to_dict(), "objects": objects}
    (out / MAP_FILE).write_text(json.dumps(summary, indent=2))
    (out / TABLE_FILE).write_text(map_markdown(summary))
    plot_overview(summary, out / OVERVIEW_FILE)
    (out / CURVES_DIR).mkdir(exist_ok=True)
    for name, entry in objects.items():
        plot_object(name, entry, threshold, out / CURVES_DIR / f"{name}.png")
    return summary


def load_map(path: str | os.PathLike) -> dict[str, Any]:
    """A ``tolerance.json`` (or the folder holding it); ValueError when it is not a map."""
    path = Path(path)
    if path.is_dir():
        path = path / MAP_FILE
    if not path.is_file():
        raise ValueError(f"{path} not found: make the map first with `ycb-grasp tolerance --out {path.parent}`")
    data = json.loads(path.read_text())
    if not isinstance(data, dict) or "objects" not in data or "threshold" not in data:
        raise ValueError(f"{path} is not a tolerance map (no 'objects' and 'threshold')")
    return data
