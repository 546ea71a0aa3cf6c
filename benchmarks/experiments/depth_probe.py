"""Where a checkpoint's depth error comes from: what the network already knows against what its head outputs.

On the Hungarian-matched queries (the training matcher) of training images, fresh MLPs learn the
annotated depth code ``z`` (:mod:`yolopose.pose_coding`) from

* ``box``: the query's predicted box (cx, cy, w, h) alone;
* ``hs``: the decoder's last embedding, what the translation head reads;
* ``hs+box``: both;

and the table scores each on ``dev`` beside the checkpoint's own head and a constant (the
training median): the median absolute depth-code error and the correlation with the truth.
With ``--swap-images N`` it also evaluates the checkpoint on the first N ``dev`` images twice,
as it is and with the ``box`` probe's depth in place of the head's (``yolopose eval``'s table):
what the AUCs would be if the head output the depth the box already carries.

    python benchmarks/experiments/depth_probe.py --checkpoint CKPT --data DATA [--train-splits S ...] --out DIR
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from torch import nn

from yolopose import YOLOPose
from yolopose.data.dataset import open_datasets
from yolopose.engine.evaluate import evaluate
from yolopose.engine.options import EvalOptions
from yolopose.engine.matched import matched_batches

PROBE_INPUTS = ("box", "hs", "hs+box")


def matched_queries(model: YOLOPose, split: Path, images: int, batch: int = 16) -> dict[str, torch.Tensor]:
    """Images spread evenly over ``split`` -> (M, d) last decoder embeddings ``hs``, (M, 4) boxes,
    (M,) the head's depth code ``head`` and the annotated one ``z`` of the matched queries."""
    captured: dict[str, torch.Tensor] = {}
    hook = model.heads.register_forward_hook(lambda _m, args, kwargs, _o: captured.update(hs=(args or (kwargs["hs"],))[0]),
                                             with_kwargs=True)
    rows: dict[str, list[torch.Tensor]] = {"hs": [], "box": [], "head": [], "z": []}
    try:
        for matched in matched_batches(model, open_datasets([split], model.config), images, batch):
            hs, out = captured["hs"][-1].float(), matched.outputs  # hs: (B, N, d) of the last decoder layer
            for b, (queries, objects) in enumerate(matched.matches):
                rows["hs"].append(hs[b, queries])
                rows["box"].append(out["pred_boxes"][b, queries].float())
                rows["head"].append(out["pred_translation"][b, queries, 2].float())
                rows["z"].append(matched.targets[b]["translation"][objects, 2].float())
    finally:
        hook.remove()
    return {k: torch.cat(v) for k, v in rows.items()}


def probe_input(rows: dict[str, torch.Tensor], name: str) -> torch.Tensor:
    return torch.cat([rows[part] for part in name.split("+")], 1)


class DepthProbe(nn.Module):
    """A two-hidden-layer MLP from standardised inputs to the depth code, trained with the L1 loss."""

    def __init__(self, inputs: torch.Tensor, hidden: int = 256):
        super().__init__()
        self.register_buffer("mean", inputs.mean(0))
        self.register_buffer("std", inputs.std(0) + 1e-6)
        self.mlp = nn.Sequential(nn.Linear(inputs.shape[1], hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                                 nn.Linear(hidden, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.mlp((x - self.mean) / self.std)[..., 0]

    @classmethod
    def fit(cls, inputs: torch.Tensor, z: torch.Tensor, steps: int, seed: int = 0) -> "DepthProbe":
        torch.manual_seed(seed)
        probe = cls(inputs)
        optimiser = torch.optim.AdamW(probe.parameters(), 1e-3, weight_decay=1e-2)
        for _ in range(steps):
            batch = torch.randint(0, len(z), (min(512, len(z)),))
            loss = (probe(inputs[batch]) - z[batch]).abs().mean()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
        return probe.eval()


def scores(prediction: torch.Tensor, z: torch.Tensor) -> dict[str, float]:
    """Median absolute error and the correlation with the truth (None for a constant prediction)."""
    error = (prediction - z).abs()
    constant = bool((prediction == prediction[0]).all())
    return {"median_abs_error": float(error.median()),
            "correlation": None if constant else float(np.corrcoef(prediction.numpy(), z.numpy())[0, 1])}


def depth_hook(probe: DepthProbe) -> Callable:
    """A forward hook for a YOLOPose whose outputs then carry ``probe(pred_boxes)`` as their depth code."""

    def hook(module: nn.Module, inputs: tuple, out: dict) -> dict:
        with torch.no_grad():
            z = probe(out["pred_boxes"].float()).to(out["pred_translation"].dtype)
        return {**out, "pred_translation": torch.cat([out["pred_translation"][..., :2], z[..., None]], -1)}

    return hook


def run(checkpoint: Path, data: Path, train_splits: list[str], train_images: int, dev_images: int, steps: int,
        swap_images: int, out: Path) -> dict:
    model = YOLOPose.from_pretrained(checkpoint).eval()
    per_split = max(1, train_images // len(train_splits))
    parts = [matched_queries(model, data / s, per_split) for s in train_splits]
    train = {k: torch.cat([p[k] for p in parts]) for k in parts[0]}
    dev = matched_queries(model, data / "dev", dev_images)
    rows = {"head": scores(dev["head"], dev["z"]),
            "constant": scores(torch.full_like(dev["z"], float(train["z"].median())), dev["z"])}
    probes = {}
    for name in PROBE_INPUTS:
        probes[name] = DepthProbe.fit(probe_input(train, name), train["z"], steps)
        with torch.no_grad():
            rows[name] = scores(probes[name](probe_input(dev, name)), dev["z"])
            rows[name]["train_median_abs_error"] = float((probes[name](probe_input(train, name)) - train["z"]).abs().median())
    result = {"checkpoint": str(checkpoint), "train_splits": train_splits, "train_objects": len(train["z"]),
              "dev_objects": len(dev["z"]), "steps": steps, "dev": rows}
    if swap_images:
        result["swap"] = {}
        for label, hook in (("head", None), ("box probe", depth_hook(probes["box"]))):
            report = evaluate(EvalOptions(data=data, split="dev", checkpoint=checkpoint, max_images=swap_images,
                                          out=out / f"eval_{label.replace(' ', '_')}", batch=8, runtime="torch",
                                          progress=False), network_hook=hook)
            mean = report.table.mean()
            result["swap"][label] = {k: mean[k] for k in ("auc_add_s", "auc_add_or_s", "add_or_s_01d")}
    return result


def markdown(result: dict, data_name: str) -> str:
    lines = [f"Depth code on {result['dev_objects']} matched `dev` queries; probes fitted on {result['train_objects']} of "
             f"{', '.join(result['train_splits'])} ({result['steps']} steps). Checkpoint `{Path(result['checkpoint']).name}`.", "",
             "| depth from | dev median abs error | correlation | train median abs error |", "|---|---:|---:|---:|"]
    for name, row in result["dev"].items():
        label = {"head": "the checkpoint's head", "constant": "a constant (training median)"}.get(name, f"a probe on `{name}`")
        train = f"{row['train_median_abs_error']:.4f}" if "train_median_abs_error" in row else ""
        correlation = "-" if row["correlation"] is None else f"{row['correlation']:.2f}"
        lines.append(f"| {label} | {row['median_abs_error']:.4f} | {correlation} | {train} |")
    if "swap" in result:
        lines += ["", f"`yolopose eval` on `{data_name}/dev` (AUC ADD-S / ADD(-S) / ADD(-S) 0.1d):", ""]
        lines += [f"* depth from {label}: {v['auc_add_s']:.1f} / {v['auc_add_or_s']:.1f} / {v['add_or_s_01d']:.1f}"
                  for label, v in result["swap"].items()]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--checkpoint", type=Path, required=True, help="a checkpoint file or run folder")
    parser.add_argument("--data", type=Path, required=True, help="a BOP root holding the training splits and dev")
    parser.add_argument("--train-splits", nargs="+", default=["train_synt"], help="splits the probes are fitted on")
    parser.add_argument("--train-images", type=int, default=3000, help="training images, shared among the splits")
    parser.add_argument("--dev-images", type=int, default=200, help="dev images, spread evenly")
    parser.add_argument("--steps", type=int, default=2000, help="probe training steps (batch 512)")
    parser.add_argument("--swap-images", type=int, default=0, help="also evaluate on the first N dev images with the box probe's depth")
    parser.add_argument("--out", type=Path, required=True, help="folder of depth_probe.{json,md}")
    args = parser.parse_args(argv)
    missing = [s for s in [*args.train_splits, "dev"] if not (args.data / s).is_dir()]
    if missing:
        parser.error(f"{args.data} has no split folder {', '.join(missing)}: render them first (yolopose recipe or render-dataset)")
    args.out.mkdir(parents=True, exist_ok=True)
    result = run(args.checkpoint, args.data, args.train_splits, args.train_images, args.dev_images, args.steps,
                 args.swap_images, args.out)
    (args.out / "depth_probe.json").write_text(json.dumps(result, indent=1) + "\n")
    text = markdown(result, args.data.name)
    (args.out / "depth_probe.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
