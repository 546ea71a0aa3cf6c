"""What a recipe folder reports: the dev learning curve against wall-clock time and the model card numbers.

``DIR/curve.json`` + ``DIR/curve.png``: AUC ADD-S and AUC ADD(-S) on the first ``dev_eval_images``
``dev`` images at each planned point, against the recipe clock (minutes, rendering included), and
below them the phase's mean training loss since its previous point (``train_loss``; each phase
weighs its own terms, so only points of one phase compare): a training loss that falls while the
``dev`` AUCs stay flat is a network fitting its images rather than the task.
``DIR/model_card.json`` + ``DIR/model_card.md``: the held-out (``test``) numbers of the released
file, the calibrated threshold, the time of every step, the data and the machine.
"""

from __future__ import annotations

import json
import os
import platform
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from yolopose.engine.loss_plot import read_log  # noqa: E402

METRICS = (("auc_add_s", "AUC ADD-S"), ("auc_add_or_s", "AUC ADD(-S)"), ("add_or_s_01d", "ADD(-S) 0.1d"))


def machine() -> str:
    """The CPU's model name, bf16 instructions and core count, the OS and the torch threads (for the model card)."""
    import torch

    name, flags = platform.processor() or platform.machine(), set()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        for line in cpuinfo.read_text().splitlines():
            if line.startswith("model name"):
                name = line.split(":", 1)[1].strip()
            elif line.startswith("flags"):
                flags = set(line.split(":", 1)[1].split())
    isa = [label for flag, label in (("amx_bf16", "AMX"), ("avx512_bf16", "AVX-512 BF16")) if flag in flags]
    name += f" ({', '.join(isa)})" if isa else " (no bf16 matrix instructions)"
    gpu = f", GPU {torch.cuda.get_device_name(0)}" if torch.cuda.is_available() else ""
    return f"{name}, {os.cpu_count()} cores, torch {torch.__version__} ({torch.get_num_threads()} threads){gpu}"


def mean_training_loss(run: Path, after: int, upto: int) -> float | None:
    """Mean ``loss`` of the training run folder's ``log.jsonl`` rows with ``after < iteration <= upto``
    (None without such rows or without the log)."""
    if not (Path(run) / "log.jsonl").is_file():
        return None
    losses = [r["loss"] for r in read_log(run) if "loss" in r and after < r["iteration"] <= upto]
    return round(sum(losses) / len(losses), 4) if losses else None


def write_curve(folder: Path, curve: list[dict], title: str) -> Path:
    """``curve.json`` and ``curve.png`` in ``folder``; returns the PNG."""
    folder = Path(folder)
    (folder / "curve.json").write_text(json.dumps(curve, indent=1))
    fig, (ax, loss_ax) = plt.subplots(2, 1, figsize=(6.4, 5.6), sharex=True, height_ratios=(3, 2))
    minutes = [e["elapsed_s"] / 60 for e in curve]
    for key, label in METRICS[:2]:
        ax.plot(minutes, [e[key] for e in curve], "-o", markersize=4, label=f"{label} (dev)")
    for i, e in enumerate(curve):
        if i == 0 or e["phase"] != curve[i - 1]["phase"]:  # where each phase's points begin
            ax.annotate(e["phase"], (e["elapsed_s"] / 60, 2), fontsize=7, rotation=90, va="bottom")
    ax.set(ylabel="%", ylim=(0, 100), title=title)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    for name in dict.fromkeys(e["phase"] for e in curve):  # one line per phase: its own loss terms
        points = [(e["elapsed_s"] / 60, e["train_loss"]) for e in curve if e["phase"] == name and "train_loss" in e]
        if points:
            loss_ax.plot(*zip(*points), "-s", markersize=3, label=name)
    if loss_ax.lines:
        loss_ax.set_yscale("log")
        loss_ax.legend(loc="upper right", fontsize=7)
    loss_ax.set(xlabel="recipe wall-clock (min, rendering included)", ylabel="training loss (phase's terms)")
    loss_ax.grid(alpha=0.3)
    fig.tight_layout()
    path = folder / "curve.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def interpolation_markdown(record: dict) -> list[str]:
    """The weight interpolation's table (each candidate against each dev split's AUCs) and its choice."""
    from yolopose.recipe.interpolate import chosen_label, trained_share

    scores, chosen = record["scores"], record["chosen"]
    chosen_key = chosen_label(chosen)
    splits = list(next(iter(scores.values())))
    base = f" (`{Path(record['base']).name}`)" if "base" in record else ""
    released = (f"the soup `{chosen}` (weights of the base, the `--soup-with` checkpoints and the trained weights)"
                if isinstance(chosen, str) else f"the blend `(1 - w) * base + w * trained` with w = {chosen:g}")
    lines = ["", f"Released {released}, chosen on dev; the base{base} is what the fine-tune started from or "
                 "`--blend-with` named (AUC ADD-S / ADD(-S)):", "",
             "| w | " + " | ".join(f"`{s}`" for s in splits) + " |", "|---|" + "---:|" * len(splits)]
    for key, row in sorted(scores.items(), key=lambda item: (item[0].startswith("soup_"), trained_share(item[0]))):
        marks = [label for label, on in (("the base", key == "0"), ("released", key == chosen_key)) if on]
        mark = f" ({', '.join(marks)})" if marks else ""
        lines.append(f"| {key}{mark} | " + " | ".join(f"{row[s]['auc_add_s']:.1f} / {row[s]['auc_add_or_s']:.1f}"
                                                     for s in splits) + " |")
    return lines


def card_markdown(card: dict) -> str:
    """The model card numbers as Markdown (held-out table, calibration, time per step)."""
    def fmt(v):
        return "-" if v is None else f"{v:.1f}"

    lines = [f"# `yolopose recipe` result: recipe `{card['recipe']}`, {card['minutes']:g} min budget", "",
             f"Wall-clock {card['elapsed_min']:.1f} min (rendering included) on {card['machine']}; "
             f"{sum(card['train_images'].values())} training images rendered "
             f"({', '.join(f'{k} {v}' for k, v in card['train_images'].items())}), {card['images_seen']} seen in "
             f"{card['iterations']} iterations of {card['batch']}; precision {card['precision']}.", "",
             "| split | " + " | ".join(label for _, label in METRICS) + " |", "|---|" + "---:|" * len(METRICS)]
    for split, row in card["test"].items():
        lines.append(f"| {split} | " + " | ".join(fmt(row[k]) for k, _ in METRICS) + " |")
    best = card["calibration"]["best"]
    lines += ["", f"Score threshold {best['threshold']:.2f}, calibrated on `val` ({card['calibration']['objects']} "
                  f"objects): precision {best['precision']:.3f}, recall {best['recall']:.3f}, F1 {best['f1']:.3f}.", "",
              "| phase | iterations |", "|---|---:|"]
    lines += [f"| {p['name']} | {p['iters']}" + (f" of {p['planned']} planned (the budget ended)" if "planned" in p else "")
              + " |" for p in card["phases"]]
    lines += ["", "| step | minutes |", "|---|---:|"]
    lines += [f"| {step} | {seconds / 60:.2f} |" for step, seconds in card["steps"].items()]
    if card.get("interpolation"):
        lines += interpolation_markdown(card["interpolation"])
    if card.get("clock_corrections"):
        lines += ["", "Clock corrections made by hand in `recipe.json` (the steps' minutes above include them):", ""]
        lines += [f"* `{c['step']}`: +{c['added_s'] / 60:.1f} min, {c['why']}" for c in card["clock_corrections"]]
    return "\n".join(lines) + "\n"


def write_card(folder: Path, card: dict) -> Path:
    """``model_card.json`` and ``model_card.md`` in ``folder``; returns the Markdown file."""
    (Path(folder) / "model_card.json").write_text(json.dumps(card, indent=1))
    path = Path(folder) / "model_card.md"
    path.write_text(card_markdown(card))
    return path
