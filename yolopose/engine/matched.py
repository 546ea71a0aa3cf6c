"""The queries that the training matcher assigns to a split's annotated objects.

Diagnoses score a checkpoint per object rather than per class (the Table-1 AUCs score each
class's best query): every annotated object is Hungarian-matched to a query with the training
loss's costs, and the matched query's outputs are compared with the object's targets
(``benchmarks/experiments/pose_diagnosis.py``, ``depth_probe.py``).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import torch
from tqdm import tqdm

from yolopose.data.dataset import PoseDataset
from yolopose.imaging import normalise
from yolopose.losses.matcher import HungarianMatcher


@dataclass
class MatchedBatch:
    """One batch of images with the model's outputs and the matching.

    Attributes:
        outputs: the model's outputs, each (B, N, ...) for B images and N queries.
        targets, metas: per image, the dataset's training targets and meta (``K``, ``image_hw``).
        matches: per image, (query indices, object indices) of the matched pairs, both (M_b,).
    """

    outputs: dict[str, torch.Tensor]
    targets: list[dict]
    metas: list[dict]
    matches: list[tuple[torch.Tensor, torch.Tensor]]

    def pairs(self) -> Iterator[tuple[int, int, int]]:
        """(image in the batch, query, object) of every matched pair."""
        for b, (queries, objects) in enumerate(self.matches):
            yield from ((b, q, j) for q, j in zip(queries.tolist(), objects.tolist()))


def spread_indices(length: int, count: int) -> list[int]:
    """``count`` indices spread evenly over ``range(length)`` (all of them when ``count >= length``)."""
    if count < 1:
        raise ValueError(f"need at least one image, got {count}")
    return list(range(0, length, max(1, length // count)))[:count]


def matched_batches(model: torch.nn.Module, data: PoseDataset, images: int, batch: int = 16,
                    progress: bool = True) -> Iterator[MatchedBatch]:
    """The model (in eval mode, no gradients) on ``images`` images spread evenly over ``data``, in
    batches of ``batch``, each matched to its annotations by :class:`HungarianMatcher`."""
    index = spread_indices(len(data), images)
    matcher = HungarianMatcher(model.config.loss)
    starts = range(0, len(index), batch)
    for start in tqdm(starts, desc="matched queries", unit="batch", leave=False, disable=not progress):
        chunk = index[start:start + batch]
        targets, metas = zip(*(data.target(i) for i in chunk))
        with torch.no_grad():
            outputs = model(normalise(torch.stack([data.image(i) for i in chunk])))
            matches = matcher(outputs, list(targets))
        yield MatchedBatch(outputs, list(targets), list(metas), matches)
