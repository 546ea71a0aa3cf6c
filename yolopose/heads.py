"""Feed-forward prediction heads shared across the object queries.

Four MLPs (``head_layers`` linear layers, ``head_hidden`` wide, ReLU; paper: 3 x 256) map each
decoder embedding to:

* class logits ``(..., num_logits)``: C + 1 for softmax classification (the last index is the
  no-object class), C sigmoid logits for focal classification, whose last layer's bias starts
  at the prior probability ``class_prior`` (0.01, RetinaNet / Deformable DETR);
* box ``(cx, cy, w, h)`` normalised by the image size, through a sigmoid (boxes are clipped to
  the image, so [0, 1] is their true range);
* translation code ``(u/W, v/H, z)`` of :mod:`yolopose.pose_coding`: ``u/W, v/H = 0.5 + a``
  (linear, because the projected centre of a truncated object can leave the image) and
  ``z = softplus(a)`` metres (positive, about linear for z above ~1 m; 0.69 m at a = 0);
* keypoints ``(..., K, 2)`` as ``(x/W, y/H) = 0.5 + a``, linear and unbounded, because IBB
  corners of objects near the border or close to the camera project outside the image, which
  a sigmoid could reach only with infinite logits.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


class MLP(nn.Module):
    """``num_layers`` linear layers with ReLU between them: (..., in_dim) -> (..., out_dim)."""

    def __init__(self, in_dim: int, hidden: int, out_dim: int, num_layers: int):
        super().__init__()
        if num_layers < 1:
            raise ValueError(f"an MLP needs at least one layer, got {num_layers}")
        dims = [in_dim] + [hidden] * (num_layers - 1) + [out_dim]
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(dims[:-1], dims[1:]))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for i, layer in enumerate(self.layers):
            x = layer(x)
            if i < len(self.layers) - 1:
                x = F.relu(x)
        return x


class PredictionHeads(nn.Module):
    """(..., d) decoder embeddings -> dict of class logits, boxes, translation codes, keypoints."""

    def __init__(self, d_model: int, hidden: int, num_layers: int, num_logits: int, num_keypoints: int,
                 class_prior: float | None = None):
        super().__init__()
        self.num_keypoints = num_keypoints
        self.class_head = MLP(d_model, hidden, num_logits, num_layers)
        if class_prior is not None:
            nn.init.constant_(self.class_head.layers[-1].bias, -math.log((1 - class_prior) / class_prior))
        self.bbox_head = MLP(d_model, hidden, 4, num_layers)
        self.translation_head = MLP(d_model, hidden, 3, num_layers)
        self.keypoint_head = MLP(d_model, hidden, 2 * num_keypoints, num_layers)

    def forward(self, hs: torch.Tensor, pose_grad: float = 1.0) -> dict[str, torch.Tensor]:
        """``pose_grad`` scales the gradient that the keypoint and translation heads pass down to
        ``hs``: 1 = end to end, 0 = detached (their losses train those heads and RotEst only), in
        between the decoder sees that fraction of it. The forward values never change."""
        pose_in = scale_gradient(hs, float(pose_grad))
        t = self.translation_head(pose_in)  # (..., 3)
        return {
            "pred_logits": self.class_head(hs),  # (..., C + 1) softmax or (..., C) focal
            "pred_boxes": self.bbox_head(hs).sigmoid(),  # (..., 4) cx, cy, w, h in [0, 1]
            "pred_translation": torch.cat([0.5 + t[..., :2], F.softplus(t[..., 2:])], dim=-1),  # (..., 3)
            "pred_keypoints": 0.5 + self.keypoint_head(pose_in).unflatten(-1, (self.num_keypoints, 2)),  # (..., K, 2)
        }


def scale_gradient(x: torch.Tensor, scale: float) -> torch.Tensor:
    """``x`` unchanged in the forward pass; its gradient multiplied by ``scale`` in the backward."""
    if scale == 1.0:
        return x
    if scale == 0.0:
        return x.detach()
    return x.detach().lerp(x, scale)  # detached + scale * (x - detached): value x, gradient scale


def class_probabilities(logits: torch.Tensor, class_loss: str) -> torch.Tensor:
    """(..., num_logits) class logits -> (..., C) probabilities of the real classes.

    ``"softmax"``: softmax over C + 1, the no-object entry dropped; ``"focal"``: per-class sigmoid.
    """
    if class_loss == "focal":
        return logits.sigmoid()
    if class_loss == "softmax":
        return logits.softmax(-1)[..., :-1]
    raise ValueError(f"class_loss must be 'softmax' or 'focal', got {class_loss!r}")
