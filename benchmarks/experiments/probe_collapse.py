"""Does a YOLOPose checkpoint still look at its input? Spread of the encoder memory and of the predictions.

DETR-style models pass through a phase where every query predicts the same thing, nearly
independent of the image (facebookresearch/detr#202). This prints, per checkpoint, on a few
images of a BOP split:

* memory std(pos): std of the encoder output over the feature-map positions (mean over
  channels and images); the encoder input (projected backbone features) is printed too;
* memory std(img): std over images at each position;
* box std(q) / std(img): std of the predicted boxes (normalised cxcywh) over the queries and
  over the images.

Collapse shows as memory std(pos) falling towards 0 and box std(q) ~1e-4.

    python benchmarks/experiments/probe_collapse.py --data data/ycb_synt/train_synt runs/small/checkpoints/iter_0000250 ...
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from yolopose.data.dataset import open_datasets
from yolopose.engine.checkpoint import load
from yolopose.imaging import normalise


def probe(checkpoint: Path, images: torch.Tensor) -> dict[str, float]:
    """The spreads above for one checkpoint on (B, 3, H, W) network inputs."""
    model = load(checkpoint).model.eval()
    with torch.no_grad():
        features = model.backbone(images)
        B, _, h, w = features.shape
        src = model.input_proj(features).flatten(2).transpose(1, 2)  # (B, hw, d)
        pos = model.position_encoding(torch.zeros((1, h, w), dtype=torch.bool)).expand(B, -1, -1, -1)
        pos = pos.flatten(2).transpose(1, 2)
        memory = src
        for layer in model.transformer.encoder:
            memory = layer(memory, pos, None)
        boxes = model(images)["pred_boxes"]  # (B, N, 4)
    return {"input std(pos)": src.std(1).mean().item(), "memory std(pos)": memory.std(1).mean().item(),
            "memory std(img)": memory.std(0).mean().item(), "box std(q)": boxes.std(1).mean().item(),
            "box std(img)": boxes.std(0).mean().item()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoints", type=Path, nargs="+", help="checkpoint folders (runs/x/checkpoints/iter_N)")
    parser.add_argument("--data", type=Path, required=True, help="BOP split folder the images come from")
    parser.add_argument("--images", type=int, nargs="+", default=[0, 137, 2222, 4000], help="image indices")
    args = parser.parse_args()
    config = load(args.checkpoints[0]).config
    dataset = open_datasets([args.data], config)
    images = normalise(torch.stack([dataset[i][0] for i in args.images]))
    rows = [(c, probe(c, images)) for c in args.checkpoints]
    keys = list(rows[0][1])
    print("| checkpoint | " + " | ".join(keys) + " |")
    print("|---|" + "---:|" * len(keys))
    for c, r in rows:
        print(f"| {c.parent.parent.name}/{c.name} | " + " | ".join(f"{r[k]:.4f}" for k in keys) + " |")


if __name__ == "__main__":
    main()
