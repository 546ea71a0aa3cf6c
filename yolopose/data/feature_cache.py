"""Backbone features computed once per training image (``yolopose train --cache-features``).

With a frozen backbone (``config.freeze_backbone``) and no augmentation, an image's backbone
maps never change during training, so they are computed once, stored as bfloat16 safetensors
(one file per BOP split folder, ``<cache dir>/<key>.safetensors`` with one tensor per stride:
``(n_images, C, h, w)``, the trunk's compact maps) and read back into memory; each training step
then runs only the projection, transformer, heads and losses. The cache dir defaults to
``<user cache>/yolopose/features`` so that runs (resumed runs, ablations) share files. A file's
name is a hash of what the features depend on (the split's image files' names and sizes, the
backbone's weights, the input size and strides, the precision): a changed dataset or backbone
gets a new file, and a run that adds a split computes only that split.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file
from torch.utils.data import DataLoader, Dataset
from tqdm import tqdm

from yolopose.data.dataset import PoseDataset
from yolopose.data.workers import worker_context
from yolopose.imaging import normalise
from yolopose.paths import user_cache
from yolopose.precision import autocast


def default_cache_dir() -> Path:
    """``<user cache>/yolopose/features``."""
    return user_cache() / "features"


def split_ranges(dataset: PoseDataset) -> list[tuple[Path, int, int]]:
    """(split folder, first index, end index) of each split's consecutive samples in ``dataset``."""
    ranges: list[tuple[Path, int, int]] = []
    for i, s in enumerate(dataset.samples):
        folder = Path(s.image_path).parents[2]  # <split>/<scene>/rgb/<file>
        if ranges and ranges[-1][0] == folder:
            ranges[-1] = (folder, ranges[-1][1], i + 1)
        else:
            ranges.append((folder, i, i + 1))
    return ranges


def cache_key(samples, model, precision: str) -> str:
    """Hex digest of the samples' image files, the backbone weights, the input size, the strides and ``precision``.

    Also of the image decode (``decode=at-least``: JPEGs decoded at a reduced scale, see
    :meth:`yolopose.data.bop.BopSample.load_image`), so maps computed from full decodes are recomputed.
    With ``train_c5_stages`` the maps are the stride-16 ones: the key leaves out the weights of the
    stages that train (the maps do not depend on them) and says so.
    """
    h = hashlib.sha256()
    for s in samples:
        path = Path(s.image_path)
        h.update(f"{path.parent.parent.name}/{path.name}:{path.stat().st_size};".encode())
    cfg = model.config
    trained = ({id(t) for m in model.backbone.c5_modules() for t in m.state_dict(keep_vars=True).values()}
               if cfg.train_c5_stages else set())
    for name, tensor in sorted(model.backbone.state_dict(keep_vars=True).items()):
        if id(tensor) not in trained:
            h.update(name.encode())
            h.update(tensor.detach().float().cpu().numpy().tobytes())
    h.update(f"{cfg.backbone}|{cfg.image_size}|{cfg.feature_strides}|{precision}|decode=at-least".encode())
    if cfg.train_c5_stages:
        h.update(b"|maps=c4")
    return h.hexdigest()[:16]


class _Images(Dataset):
    def __init__(self, dataset: PoseDataset, indices: range) -> None:
        self.dataset, self.indices = dataset, indices

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, i: int) -> torch.Tensor:
        return self.dataset.image(self.indices[i])


@torch.no_grad()
def compute_features(dataset: PoseDataset, model, precision: str, indices: range | None = None, batch: int = 16,
                     workers: int = 1, progress: bool = True) -> list[torch.Tensor]:
    """Backbone maps of the images ``indices`` (default all) of ``dataset``: one bfloat16 ``(n, C, h, w)`` tensor per stride."""
    was_training = model.training
    model.eval()
    device = next(model.parameters()).device
    indices = range(len(dataset)) if indices is None else indices
    loader = DataLoader(_Images(dataset, indices), batch_size=batch, num_workers=workers,
                        multiprocessing_context=worker_context(workers))
    levels: list[list[torch.Tensor]] = []
    for images in tqdm(loader, desc="backbone features", unit="batch", disable=not progress, dynamic_ncols=True):
        images = normalise(images.to(device), torch.channels_last)
        with autocast(precision, device):
            maps = model.backbone_features(images)
        if not levels:
            levels = [[] for _ in maps]
        for store, m in zip(levels, maps):
            store.append(m.to(torch.bfloat16).cpu().contiguous(memory_format=torch.contiguous_format))
    model.train(was_training)
    return [torch.cat(store) for store in levels]


def load_or_compute(dataset: PoseDataset, model, precision: str, cache_dir: Path | None = None,
                    progress: bool = True, workers: int = 1) -> tuple[list[torch.Tensor], list[Path]]:
    """The cached maps of all of ``dataset``'s images (each split's file computed and written on first use)."""
    if not model.config.freeze_backbone:
        raise ValueError("--cache-features needs a frozen backbone (config freeze_backbone=true): "
                         "a backbone that trains changes its features every step")
    cache_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    parts, paths = [], []
    for folder, start, end in split_ranges(dataset):
        path = cache_dir / f"{folder.parent.name}_{folder.name}_{cache_key(dataset.samples[start:end], model, precision)}.safetensors"
        if path.is_file():
            tensors = load_file(str(path))
            levels = [tensors[f"level{i}"] for i in range(len(tensors))]
        else:
            levels = compute_features(dataset, model, precision, range(start, end), progress=progress, workers=workers)
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(".tmp")
            save_file({f"level{i}": t for i, t in enumerate(levels)}, str(tmp))
            tmp.replace(path)
        parts.append(levels)
        paths.append(path)
    levels = parts[0] if len(parts) == 1 else [torch.cat(level) for level in zip(*parts)]
    return levels, paths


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
