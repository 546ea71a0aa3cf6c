"""Box-pooled features for the keypoint head (an option of the ``cpu`` preset, not the paper's).

A query's decoder embedding says *what* and *where* an object is; the layout of its 32 IBB
keypoints depends on its orientation, which the embedding has to learn to carry through
global cross-attention. This module gives the keypoint head the feature map under the
query's own predicted box as well: an ``S x S`` grid (bilinear, the box enlarged by
``context``) is sampled from the decoder's memory map reduced to ``reduced`` channels
(RoIAlign with one sample per bin, as in Mask R-CNN's heads), flattened and mapped to ``d``;
the result is added to the embedding the keypoint head reads. The last layer starts at zero,
so a network initialised from a checkpoint without it (``--init-from``) starts from that
checkpoint's predictions.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class BoxPooledFeatures(nn.Module):
    """(B, d, h, w) memory map + (..., B, N, 4) boxes -> (..., B, N, d) box-pooled features."""

    def __init__(self, d_model: int, size: int = 7, reduced: int = 64, context: float = 1.2):
        super().__init__()
        self.size, self.context = size, context
        self.reduce = nn.Linear(d_model, reduced)
        self.out = nn.Linear(reduced * size * size, d_model)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def sample(self, memory: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
        """Bilinear ``S x S`` samples of ``memory`` (B, d, h, w) inside ``boxes`` (..., B, N, 4)
        (cx, cy, w, h normalised by the image, which the map covers edge to edge)
        -> (..., B, N, S, S, d). Samples outside the map read zeros."""
        lead, (B, N) = boxes.shape[:-3], boxes.shape[-3:-1]
        per_image = boxes.movedim(len(lead), 0).reshape(B, -1, 4)  # (B, R, 4), R = prod(lead) * N
        steps = (torch.arange(self.size, device=boxes.device, dtype=boxes.dtype) + 0.5) / self.size - 0.5
        centre, extent = per_image[..., :2], per_image[..., 2:] * self.context  # (B, R, 2)
        xs = centre[..., 0:1] + steps * extent[..., 0:1]  # (B, R, S) normalised x
        ys = centre[..., 1:2] + steps * extent[..., 1:2]  # (B, R, S) normalised y
        grid = torch.stack(torch.broadcast_tensors(xs[..., None, :], ys[..., :, None]), dim=-1)  # (B, R, S, S, 2)
        grid = grid.flatten(1, 2) * 2 - 1  # (B, R*S, S, 2) in grid_sample's [-1, 1]
        pooled = F.grid_sample(memory.to(grid.dtype), grid, mode="bilinear", padding_mode="zeros", align_corners=False)
        pooled = pooled.unflatten(2, (-1, self.size)).permute(0, 2, 3, 4, 1)  # (B, R, S, S, d)
        return pooled.reshape(B, *lead, N, self.size, self.size, -1).movedim(0, len(lead))

    def forward(self, memory: torch.Tensor, boxes: torch.Tensor, out_dtype: torch.dtype | None = None) -> torch.Tensor:
        """``out_dtype``: the autocast dtype of the output projection (S*S*reduced -> d, most of
        this module's arithmetic), e.g. the caller's bfloat16 (4x faster on CPU); None = the
        inputs' precision. The output is float32 either way."""
        # reduce the channels on the map, then sample: bilinear sampling is linear, so this equals
        # sampling first wherever a sample lies inside the map, at ~1/10 of the cost (the map has
        # fewer cells than there are samples, and grid_sample's backward scales with channels)
        reduced = self.reduce(memory.permute(0, 2, 3, 1)).permute(0, 3, 1, 2)  # (B, reduced, h, w)
        cells = F.relu(self.sample(reduced, boxes)).flatten(-3)  # (..., B, N, S*S*reduced)
        if out_dtype is None:
            return self.out(cells)  # (..., B, N, d)
        with torch.autocast(cells.device.type, dtype=out_dtype):
            return self.out(cells).float()
