"""Backbone features computed once per training image (``yolopose train --cache-features``).

With a frozen backbone (``config.freeze_backbone``) and no augmentation, an image's backbone
maps never change during training, so they are computed once, stored as bfloat16 safetensors
(``<run>/feature_cache/<key>.safetensors``, one tensor per stride: ``(n_images, C, h, w)``) and
read back into memory; each training step then runs only the projection, transformer, heads
and losses. The file name is a hash of what the features depend on (the image files' names
and sizes, the backbone's weights, the input size and strides, the precision), so a resumed
run reuses the file and a changed dataset or backbone gets a new one.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file
from torch.utils.data import DataLoader, Dataset
from tqdm import tqdm

from yolopose.dataset import PoseDataset
from yolopose.precision import autocast


def cache_key(dataset: PoseDataset, model, precision: str) -> str:
    """Hex digest of the image files, the backbone weights, the input size, the strides and ``precision``."""
    h = hashlib.sha256()
    for s in dataset.samples:
        path = Path(s.image_path)
        h.update(f"{path.parent.parent.name}/{path.name}:{path.stat().st_size};".encode())
    for name, tensor in sorted(model.backbone.state_dict().items()):
        h.update(name.encode())
        h.update(tensor.detach().float().cpu().numpy().tobytes())
    cfg = model.config
    h.update(f"{cfg.backbone}|{cfg.image_size}|{cfg.feature_strides}|{precision}".encode())
    return h.hexdigest()[:16]


class _Images(Dataset):
    def __init__(self, dataset: PoseDataset) -> None:
        self.dataset = dataset

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, index: int) -> torch.Tensor:
        return self.dataset.image(index)


@torch.no_grad()
def compute_features(dataset: PoseDataset, model, precision: str, batch: int = 16, workers: int = 1,
                     progress: bool = True) -> list[torch.Tensor]:
    """Backbone maps of every image of ``dataset``: one bfloat16 ``(n, C, h, w)`` tensor per stride."""
    model.eval()
    device = next(model.parameters()).device
    loader = DataLoader(_Images(dataset), batch_size=batch, num_workers=workers)
    levels: list[list[torch.Tensor]] = []
    for images in tqdm(loader, desc="backbone features", unit="batch", disable=not progress, dynamic_ncols=True):
        images = images.to(device).contiguous(memory_format=torch.channels_last)
        with autocast(precision, device):
            maps = model.backbone_features(images)
        if not levels:
            levels = [[] for _ in maps]
        for store, m in zip(levels, maps):
            store.append(m.to(torch.bfloat16).cpu().contiguous())
    return [torch.cat(store) for store in levels]


def load_or_compute(run_dir: Path, dataset: PoseDataset, model, precision: str, progress: bool = True,
                    workers: int = 1) -> tuple[list[torch.Tensor], Path]:
    """The cached maps of ``dataset`` under ``run_dir/feature_cache`` (computed and written on first use)."""
    if not model.config.freeze_backbone:
        raise ValueError("--cache-features needs a frozen backbone (config freeze_backbone=true): "
                         "a backbone that trains changes its features every step")
    path = Path(run_dir) / "feature_cache" / f"{cache_key(dataset, model, precision)}.safetensors"
    if path.is_file():
        tensors = load_file(str(path))
        return [tensors[f"level{i}"] for i in range(len(tensors))], path
    levels = compute_features(dataset, model, precision, progress=progress, workers=workers)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    save_file({f"level{i}": t for i, t in enumerate(levels)}, str(tmp))
    tmp.replace(path)
    return levels, path


class CachedFeatureDataset(Dataset):
    """``dataset``'s targets with cached backbone maps in place of images: items are (maps, target, meta)."""

    def __init__(self, dataset: PoseDataset, levels: list[torch.Tensor]) -> None:
        if any(len(t) != len(dataset) for t in levels):
            raise ValueError(f"feature cache holds {[len(t) for t in levels]} images, the dataset {len(dataset)}")
        self.dataset, self.levels = dataset, levels

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, key: int | tuple[int, int]) -> tuple[list[torch.Tensor], dict, dict]:
        index = key if isinstance(key, int) else key[0]
        target, meta = self.dataset.target(index)
        return [t[index] for t in self.levels], target, meta


def collate_features(batch: list[tuple[list[torch.Tensor], dict, dict]]) -> tuple[list[torch.Tensor], list[dict], list[dict]]:
    """Stack each level to (B, C, h, w); targets and metadata stay lists."""
    maps, targets, metas = zip(*batch)
    return [torch.stack(level) for level in zip(*maps)], list(targets), list(metas)
