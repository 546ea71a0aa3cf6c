"""Supervised pretraining of the ResNet backbone on object crops (``yolopose pretrain-backbone``).

The paper starts YOLOPose from an ImageNet-pretrained ResNet (DETR's recipe). Where no
ImageNet weights are at hand, this gives the backbone the nearest substitute: the same ResNet
(torchvision parameter names) is trained to classify the annotated objects of BOP splits from
square crops around their visible boxes, and the result is written as a torchvision-layout
state dict (``fc`` = the object classifier) that ``yolopose train --backbone-weights`` loads.
Nothing of the detector changes; only the backbone's initial weights do.

Crops: the visible box (``bbox_visib``, pixels) is squared, enlarged by a random factor in
``CROP_SCALE`` and shifted by up to ``CROP_SHIFT`` of its side, then resized to ``crop`` x ``crop``
pixels and ImageNet-normalised. Objects are kept at their image resolution, so a crop the size
of the object in a 320x240 image keeps the scale the detector sees.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from safetensors.torch import save_file
from torch import nn
from torch.utils.data import DataLoader, Dataset
from tqdm import tqdm

from yolopose.config import DEFAULT_NUM_CLASSES
from yolopose.data.bop import BopDataset, BopSample
from yolopose.data.sampling import DrawSampler
from yolopose.data.workers import worker_context
from yolopose.engine.options import PretrainOptions
from yolopose.imaging import normalise
from yolopose.models.backbone import ResNet

CROP_SCALE = (1.1, 1.6)  # side of the square crop / longer side of the visible box
CROP_SHIFT = 0.15  # centre shift, fraction of the crop side


class ObjectCrops(Dataset):
    """(image index, object index) -> ((3, crop, crop) float32 crop, obj_id - 1); keyed by ``(index, seed)``
    (the keys :class:`yolopose.data.sampling.DrawSampler` yields).

    Args:
        samples: BOP samples (visibility-filtered annotations).
        crop: side of the crops, pixels.
        num_classes: obj_ids must be 1..num_classes.
    """

    def __init__(self, samples: list[BopSample], crop: int = 64, num_classes: int = DEFAULT_NUM_CLASSES) -> None:
        self.samples, self.crop = samples, int(crop)
        self.items = [(i, k) for i, s in enumerate(samples) for k in range(len(s.objects))]
        if not self.items:
            raise ValueError("the splits hold no annotated objects to crop")
        bad = sorted({o.obj_id for s in samples for o in s.objects if not 1 <= o.obj_id <= num_classes})
        if bad:
            raise ValueError(f"obj_ids {bad} are outside 1..{num_classes}")

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, key: tuple[int, int]) -> tuple[torch.Tensor, int]:
        index, seed = key
        i, k = self.items[index]
        sample = self.samples[i]
        obj = sample.objects[k]
        rng = np.random.default_rng(seed)
        x, y, w, h = obj.bbox_visib  # pixels
        side = max(w, h) * rng.uniform(*CROP_SCALE)
        cx, cy = x + w / 2 + rng.uniform(-CROP_SHIFT, CROP_SHIFT) * side, y + h / 2 + rng.uniform(-CROP_SHIFT, CROP_SHIFT) * side
        # affine map of the square [cx +- side/2] x [cy +- side/2] onto the crop, border = replicate
        s = self.crop / side
        A = np.array([[s, 0.0, self.crop / 2 - s * cx], [0.0, s, self.crop / 2 - s * cy]])
        patch = cv2.warpAffine(sample.load_image(), A, (self.crop, self.crop), flags=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_REPLICATE)
        if rng.random() < 0.5:
            patch = patch[:, ::-1]
        return normalise(np.ascontiguousarray(patch)[None])[0], obj.obj_id - 1


class CropClassifier(nn.Module):
    """ResNet trunk + global average pooling + ``fc``: torchvision's ``resnet*`` layout."""

    def __init__(self, arch: str, norm: str, num_classes: int) -> None:
        super().__init__()
        self.backbone = ResNet(arch, norm)
        self.fc = nn.Linear(self.backbone.num_channels, num_classes)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc(self.backbone(x).mean(dim=(2, 3)))  # (B, num_classes) logits

    def torchvision_state_dict(self) -> dict[str, torch.Tensor]:
        """State dict with torchvision ``resnet*`` names (``conv1.weight``, ..., ``fc.bias``)."""
        state = dict(self.backbone.state_dict())
        state.update({f"fc.{k}": v for k, v in self.fc.state_dict().items()})
        return {k: v.detach().cpu().contiguous() for k, v in state.items()}


@dataclass
class PretrainReport:
    """What :func:`pretrain` did: losses/accuracies are means over the last 100 iterations."""

    out: Path
    iterations: int
    crops_seen: int
    seconds: float
    train_loss: float
    train_accuracy: float
    val_accuracy: float | None  # top-1 on the --val crops (one fixed crop each), None without --val

    def summary(self) -> str:
        val = f", held-out top-1 {100 * self.val_accuracy:.1f} %" if self.val_accuracy is not None else ""
        return (f"pretrained backbone -> {self.out}: {self.iterations} iterations, {self.crops_seen} crops in "
                f"{self.seconds / 60:.1f} min; train loss {self.train_loss:.3f}, top-1 {100 * self.train_accuracy:.1f} %{val}")


def _open(splits: list[Path]) -> list[BopSample]:
    return [s for d in splits for s in BopDataset(Path(d).parent, Path(d).name)]


def pretrain(options: PretrainOptions) -> PretrainReport:
    """Train :class:`CropClassifier` with AdamW (warm-up, then cosine-decayed lr) and write its torchvision state dict.

    Writes ``options.out`` (safetensors) and ``options.out`` with suffix ``.json`` (settings and
    the report). Raises ``ValueError`` for empty splits or obj_ids beyond ``num_classes``.
    """
    o = options
    if o.iters < 1 or o.batch < 1 or o.crop < 32:
        raise ValueError(f"need iters >= 1, batch >= 1 and crop >= 32 pixels; got {o.iters}, {o.batch}, {o.crop}")
    out = Path(o.out)
    if out.suffix != ".safetensors":
        raise ValueError(f"--out must name a .safetensors file, got {out}")
    torch.manual_seed(o.seed)
    crops = ObjectCrops(_open(o.data), o.crop, o.num_classes)
    loader = DataLoader(crops, batch_size=o.batch, sampler=DrawSampler(len(crops), o.batch, o.seed), num_workers=o.workers,
                        persistent_workers=o.workers > 0, multiprocessing_context=worker_context(o.workers))
    device = torch.device(o.device)
    model = CropClassifier(o.arch, o.norm, o.num_classes).to(device)
    optimizer = torch.optim.AdamW(model.parameters(), lr=o.lr, weight_decay=o.weight_decay)
    warmup = max(1, o.iters // 20)
    schedule = torch.optim.lr_scheduler.LambdaLR(  # linear warm-up over 5 %, then cosine decay to 0
        optimizer, lambda i: min(1.0, (i + 1) / warmup) * 0.5 * (1.0 + math.cos(math.pi * i / o.iters)))
    losses, hits = [], []
    start = time.perf_counter()
    model.train()
    batches = iter(loader)
    for _ in tqdm(range(o.iters), desc="pretrain backbone", unit="it", disable=not o.progress):
        x, y = (t.to(device, non_blocking=True) for t in next(batches))
        logits = model(x)
        loss = F.cross_entropy(logits, y)
        if not torch.isfinite(loss):
            raise FloatingPointError(f"non-finite pretraining loss {loss.item()}; lower --lr")
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        schedule.step()
        losses.append(loss.item())
        hits.append((logits.argmax(1) == y).float().mean().item())
    seconds = time.perf_counter() - start
    val = evaluate_crops(model, _open(o.val), o.crop, o.num_classes, o.batch) if o.val else None
    out.parent.mkdir(parents=True, exist_ok=True)
    save_file(model.torchvision_state_dict(), str(out), metadata={"format": f"torchvision {o.arch}",
                                                                   "classes": str(o.num_classes)})
    report = PretrainReport(out, o.iters, o.iters * o.batch, seconds, float(np.mean(losses[-100:])),
                            float(np.mean(hits[-100:])), val)
    settings = {k: (str(v) if isinstance(v, Path) else [str(p) for p in v] if isinstance(v, list) else v)
                for k, v in asdict(o).items()}
    out.with_suffix(".json").write_text(json.dumps({"options": settings, "report": {
        k: str(v) if isinstance(v, Path) else v for k, v in asdict(report).items()}}, indent=2) + "\n")
    return report


@torch.no_grad()
def evaluate_crops(model: CropClassifier, samples: list[BopSample], crop: int, num_classes: int,
                   batch: int = 64) -> float:
    """Top-1 accuracy on one seeded crop per annotated object of ``samples``."""
    crops = ObjectCrops(samples, crop, num_classes)
    was = model.training
    model.eval()
    try:
        correct = 0
        for begin in range(0, len(crops), batch):
            items = [crops[(j, j)] for j in range(begin, min(begin + batch, len(crops)))]
            device = next(model.parameters()).device
            x = torch.stack([c for c, _ in items]).to(device)
            y = torch.tensor([label for _, label in items], device=device)
            correct += int((model(x).argmax(1) == y).sum())
    finally:
        model.train(was)
    return correct / len(crops)

