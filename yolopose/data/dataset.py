"""Training and evaluation data: BOP images -> (network input, target dict, metadata).

One :class:`PoseDataset` mixes the images of one or several BOP split folders (read by
:class:`yolopose.data.bop.BopDataset`, which drops objects below the visibility threshold, 0.1).
An item is

* ``image``: (h, w, 3) uint8 RGB, resized to ``config.image_size`` by
  :func:`yolopose.imaging.resize_batch`, the same code inference runs; batches are
  ImageNet-normalised by :func:`yolopose.imaging.normalise` where they are used (the
  training process or its GPU), so workers send a quarter of the bytes and skip that work;
* ``target``: the dict of :func:`yolopose.data.targets.build_target`, built with the ORIGINAL camera
  matrix and image size (targets are normalised image coordinates, which the resize does not
  change); the 2D box is BOP's ``bbox_visib``;
* ``meta``: ``split``, ``scene_id``, ``im_id``, ``K`` (3, 3) and ``image_hw`` of the original.

Keys are ``index`` (no augmentation) or ``(index, seed)`` from :class:`yolopose.data.sampling.DrawSampler`
(photometric augmentation drawn from ``seed``, so a draw is the same in every worker and after
a resume). Only photometric augmentation is applied: geometric changes would alter K and the
poses.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from yolopose.config import YOLOPoseConfig
from yolopose.data.augment import PhotometricAugment
from yolopose.data.bop import BopDataset, BopSample
from yolopose.data.object_models import ObjectModels, load_object_models, models_dir_of_split
from yolopose.data.targets import build_target
from ycbv import CLASS_NAMES as YCBV_CLASS_NAMES
from ycbv import SYMMETRIC_IDS as YCBV_SYMMETRIC_IDS
from yolopose.imaging import resize_batch


def xywh_to_xyxy(boxes: np.ndarray) -> np.ndarray:
    """(n, 4) BOP boxes (x, y, width, height) in pixels -> (n, 4) (x1, y1, x2, y2)."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    return np.concatenate([boxes[:, :2], boxes[:, :2] + boxes[:, 2:]], axis=1)


class PoseDataset(Dataset):
    """Images of BOP splits with their targets (see the module docstring).

    Args:
        samples: BOP samples (metres, visibility-filtered) in a fixed order.
        objects: the object models (metres) every annotated object must have.
        config: network config (``image_size``, ``num_classes``).
        augment: photometric augmentation for keyed ``(index, seed)`` access, or None.

    ``class_names`` (obj_id order) are the YCB-V names for the 21-class config, else ``obj_NNNNNN``.
    """

    def __init__(self, samples: Sequence[BopSample], objects: ObjectModels, config: YOLOPoseConfig,
                 augment: PhotometricAugment | None = None) -> None:
        self.samples = list(samples)
        self.objects, self.config, self.augment = objects, config, augment
        self.class_names = YCBV_CLASS_NAMES if config.num_classes == len(YCBV_CLASS_NAMES) else tuple(
            f"obj_{i:06d}" for i in range(1, config.num_classes + 1))
        unknown = sorted({o.obj_id for s in self.samples for o in s.objects} - set(objects.points))
        if unknown:
            raise ValueError(f"annotations mention obj_ids {unknown} that have no model in models/ "
                             f"(models for {objects.obj_ids})")
        too_big = sorted(i for i in objects.points if i > config.num_classes)
        if too_big:
            raise ValueError(f"obj_ids {too_big} exceed num_classes={config.num_classes} of the config")

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, key: int | tuple[int, int]) -> tuple[torch.Tensor, dict, dict]:
        index, seed = (key, None) if isinstance(key, (int, np.integer)) else key
        target, meta = self.target(index)
        return self.image(index, seed), target, meta

    def image(self, index: int, seed: int | None = None) -> torch.Tensor:
        """(h, w, 3) uint8 RGB of sample ``index`` at the network's size, augmented from ``seed`` (if any)."""
        sample = self.samples[index]
        small = resize_batch([sample.load_image(at_least=self.config.image_size)], self.config.image_size)[0]
        if self.augment is None or seed is None:
            return torch.from_numpy(small)
        # augmented at the network's size (yolopose.data.augment)
        (H, W), (h, w) = sample.image_hw, small.shape[:2]
        scale = float(np.sqrt(h * w / (H * W)))
        jittered = self.augment(small.astype(np.float32) / 255.0, np.random.default_rng(seed), pixel_scale=min(scale, 1.0))
        jittered *= 255.0
        return torch.from_numpy(np.round(jittered, out=jittered).astype(np.uint8))

    def target(self, index: int) -> tuple[dict, dict]:
        """Target dict and metadata of sample ``index`` (no image is read)."""
        sample = self.samples[index]
        objs = sample.objects
        hw = sample.image_hw
        target = build_target(
            [o.obj_id for o in objs],
            np.array([o.R for o in objs]).reshape(-1, 3, 3),
            np.array([o.t for o in objs]).reshape(-1, 3),
            sample.K, hw, self.objects.extents,
            boxes_xyxy=xywh_to_xyxy([o.bbox_visib for o in objs]),
            num_classes=self.config.num_classes)
        meta = {"split": sample.split, "scene_id": sample.scene_id, "im_id": sample.im_id, "K": sample.K, "image_hw": hw}
        return target, meta


class TargetBatch(list):
    """The target dicts of a batch, a list; pickled as one tensor per key, split again when loaded.

    A DataLoader worker sends every tensor through its own shared-memory segment: receiving the
    5 x B per-object tensors of a batch of 32 takes 30-65 ms in the training process (~4 % of a
    step), the 5 concatenated ones a few. The loaded dicts hold views of those tensors.
    """

    def __reduce__(self):
        if not self:
            return TargetBatch, ()
        keys = tuple(self[0])
        counts = [len(t[keys[0]]) for t in self]
        return _split_targets, (keys, counts, tuple(torch.cat([t[k] for t in self]) for k in keys))


def _split_targets(keys: tuple[str, ...], counts: list[int], packed: tuple[torch.Tensor, ...]) -> TargetBatch:
    parts = [p.split(counts) for p in packed]
    return TargetBatch({k: part[i] for k, part in zip(keys, parts)} for i in range(len(counts)))


def collate(batch: list[tuple[torch.Tensor, dict, dict]]) -> tuple[torch.Tensor, TargetBatch, list[dict]]:
    """Stack images to (B, h, w, 3) uint8; targets (a :class:`TargetBatch`) and metadata stay lists (object counts vary)."""
    images, targets, metas = zip(*batch)
    return torch.stack(images), TargetBatch(targets), list(metas)


def open_objects(split_dirs: Sequence[str | os.PathLike], n_points: int = 1500) -> ObjectModels:
    """The object models shared by all ``split_dirs`` (their ``models/`` folders must be identical)."""
    loaded: dict[Path, ObjectModels] = {}
    for d in split_dirs:
        models_dir = models_dir_of_split(d).resolve()
        if models_dir not in loaded:
            loaded[models_dir] = load_object_models(models_dir, YCBV_SYMMETRIC_IDS, n_points)
    hashes = {m.models_hash for m in loaded.values()}
    if len(hashes) > 1:
        raise ValueError(f"the datasets use different object models ({', '.join(map(str, loaded))}); "
                         "train on datasets that share one models/ folder")
    return next(iter(loaded.values()))


def open_datasets(split_dirs: Sequence[str | os.PathLike], config: YOLOPoseConfig, augment: bool = False) -> PoseDataset:
    """A :class:`PoseDataset` over one or several BOP split folders (e.g. ``ycbv/train_real``).

    Each folder is ``<dataset root>/<split>``; the object models are read from ``<root>/models``.
    """
    if not split_dirs:
        raise ValueError("give at least one BOP split folder (--data)")
    objects = open_objects(split_dirs, config.loss.n_model_points)
    samples = [s for d in split_dirs for s in BopDataset(Path(d).parent, Path(d).name)]
    return PoseDataset(samples, objects, config, PhotometricAugment() if augment else None)
