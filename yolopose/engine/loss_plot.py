"""Loss curves of training runs from their ``log.jsonl`` (``yolopose plot-losses``).

``yolopose train`` draws ``<run>/loss.png`` at every checkpoint; ``plot_losses`` with several
runs compares them (e.g. a backbone from scratch against a pretrained one).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

#: Panels drawn: the total and the terms that move first (class, box, keypoints).
TERMS = ("loss", "loss_ce", "loss_giou", "loss_keypoints")


def read_log(run: str | Path) -> list[dict]:
    """The entries of ``<run>/log.jsonl`` (one per logged iteration); raises if it is missing."""
    path = Path(run) / "log.jsonl"
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found: give the run folder that `yolopose train --out` wrote")
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _smooth(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average over ``window`` entries (shorter at the start)."""
    c = np.cumsum(np.insert(values, 0, 0.0))
    n = np.minimum(np.arange(1, len(values) + 1), window)
    return (c[1:] - c[np.arange(1, len(values) + 1) - n]) / n


def plot_losses(runs: Mapping[str, str | Path], out: str | Path, terms: Sequence[str] = TERMS,
                smooth: int = 4) -> Path:
    """Draw one panel per loss term with one line per run (label -> run folder) and save a PNG.

    Args:
        runs: legend label -> run folder holding ``log.jsonl``.
        out: PNG path written.
        terms: logged terms to draw (weighted, last decoder layer, as in ``log.jsonl``).
        smooth: moving-average window in logged entries.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    logs = {label: read_log(run) for label, run in runs.items()}
    fig, axes = plt.subplots(1, len(terms), figsize=(4.2 * len(terms), 3.4), squeeze=False)
    for ax, term in zip(axes[0], terms):
        for label, entries in logs.items():
            rows = [(e["iteration"], e[term]) for e in entries if term in e]
            if rows:
                it, v = np.array(rows).T
                ax.plot(it, _smooth(v, smooth), label=label)
        ax.set_title(term)
        ax.set_xlabel("iteration")
        ax.grid(alpha=0.3)
    axes[0][0].legend()
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
