"""Feed-forward prediction heads shared across the object queries.

Four MLPs (``head_layers`` linear layers, ``head_hidden`` wide, ReLU; paper: 3 x 256) map each
decoder embedding to:

* class logits ``(..., num_logits)``: C + 1 for softmax classification (the last index is the
  no-object class), C sigmoid logits for focal classification, whose last layer's bias starts
  at the prior probability ``class_prior`` (0.01, RetinaNet / Deformable DETR);
* box ``(cx, cy, w, h)`` normalised by the image size, through a sigmoid (boxes are clipped to
  the image, so [0, 1] is their true range); with query selection, as a refinement of each
  query's reference box in logit space;
* translation code ``(u/W, v/H, z)`` of :mod:`yolopose.pose_coding`: ``u/W, v/H = 0.5 + a``
  (linear, because the projected centre of a truncated object can leave the image), or with
  ``translation_anchor="box"`` ``(cx, cy) + (w, h) * a`` around the query's predicted box
  (detached; starts at the box centre), and
  ``z = softplus(a)`` metres (positive, about linear for z above ~1 m; 0.69 m at a = 0); with
  ``translation_box_input`` the translation head reads the decoder embedding plus an embedding of
  the query's predicted box and class probabilities (both detached; the embedding's last layer
  starts at zero): the apparent size and image position that the depth follows from;
* keypoints ``(..., K, 2)`` as ``(x/W, y/H) = 0.5 + a``, linear and unbounded, because IBB
  corners of objects near the border or close to the camera project outside the image, which
  a sigmoid could reach only with infinite logits (``keypoint_anchor="image"``, the paper); or,
  with ``keypoint_anchor="box"``, as ``(cx, cy) + (w, h) * a`` around the query's own predicted
  box (detached, so the keypoint terms leave the box head alone): the head then regresses only
  the object's shape in box units, not its position in the image again. Its last layer starts
  at zero (every keypoint at the box centre). The loss on the keypoints is the paper's either way.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from yolopose.config import KEYPOINT_ANCHORS
from yolopose.models.roi_features import BoxPooledFeatures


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
                 class_prior: float | None = None, keypoint_anchor: str = "image",
                 box_features: BoxPooledFeatures | None = None, translation_anchor: str = "image",
                 translation_box_input: bool = False, class_loss: str = "softmax"):
        super().__init__()
        for name, anchor in (("keypoint_anchor", keypoint_anchor), ("translation_anchor", translation_anchor)):
            if anchor not in KEYPOINT_ANCHORS:
                raise ValueError(f"{name} must be one of {KEYPOINT_ANCHORS}, got {anchor!r}")
        self.num_keypoints = num_keypoints
        self.keypoint_anchor, self.translation_anchor = keypoint_anchor, translation_anchor
        self.box_features = box_features
        self.class_loss = class_loss
        self.translation_box_embed = None
        if translation_box_input:  # (cx, cy, w, h) + the real classes' probabilities -> d
            real_classes = num_logits - (class_loss == "softmax")
            self.translation_box_embed = MLP(4 + real_classes, hidden, d_model, 2)
            nn.init.zeros_(self.translation_box_embed.layers[-1].weight)  # starts as the head without it
            nn.init.zeros_(self.translation_box_embed.layers[-1].bias)
        self.class_head = MLP(d_model, hidden, num_logits, num_layers)
        if class_prior is not None:
            nn.init.constant_(self.class_head.layers[-1].bias, -math.log((1 - class_prior) / class_prior))
        self.bbox_head = MLP(d_model, hidden, 4, num_layers)
        self.translation_head = MLP(d_model, hidden, 3, num_layers)
        self.keypoint_head = MLP(d_model, hidden, 2 * num_keypoints, num_layers)
        if keypoint_anchor == "box":
            nn.init.zeros_(self.keypoint_head.layers[-1].weight)
            nn.init.zeros_(self.keypoint_head.layers[-1].bias)
        if translation_anchor == "box":  # the centre starts at the box centre
            nn.init.zeros_(self.translation_head.layers[-1].weight.data[:2])
            nn.init.zeros_(self.translation_head.layers[-1].bias.data[:2])

    def forward(self, hs: torch.Tensor, pose_grad: float = 1.0, memory: torch.Tensor | None = None,
                box_features_dtype: torch.dtype | None = None,
                reference_logits: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """``hs`` (L, B, N, d) decoder embeddings -> outputs (L, B, N, ...).

        ``pose_grad`` scales the gradient that the keypoint and translation heads pass down to
        ``hs`` (and, with ``box_features``, to ``memory``, the (B, d, h, w) map the decoder read):
        1 = end to end, 0 = detached (their losses train those heads and RotEst only), in
        between the decoder sees that fraction of it. The forward values never change.
        ``box_features_dtype``: the autocast dtype of the box features' output projection
        (:class:`~yolopose.models.roi_features.BoxPooledFeatures`); None = full precision.
        ``reference_logits``: (B, N, 4) logits of each query's reference box (query selection); the
        box head then refines it, box = sigmoid(reference_logits + head(hs))."""
        pose_in = scale_gradient(hs, float(pose_grad))
        # The heads read hs in the paper's order, translation, box, keypoints, class (the order of the
        # backward pass's sums into hs: a seeded run without the box input repeats bit for bit); with
        # the box input the translation head reads hs last, once the box and class exist.
        t = self.translation_head(pose_in) if self.translation_box_embed is None else None  # (..., 3)
        box_logits = self.bbox_head(hs)
        if reference_logits is not None:
            box_logits = box_logits + reference_logits
        boxes = box_logits.sigmoid()  # (..., 4) cx, cy, w, h in [0, 1]
        keypoint_in = pose_in
        if self.box_features is not None:
            if memory is None:
                raise ValueError("these heads pool box features: pass the decoder's memory map")
            keypoint_in = pose_in + self.box_features(scale_gradient(memory, float(pose_grad)), boxes.detach(),
                                                      box_features_dtype)
        offsets = self.keypoint_head(keypoint_in).unflatten(-1, (self.num_keypoints, 2))  # (..., K, 2)
        if self.keypoint_anchor == "box":
            anchor = boxes.detach()[..., None, :]  # (..., 1, 4)
            keypoints = anchor[..., :2] + anchor[..., 2:] * offsets
        else:
            keypoints = 0.5 + offsets
        logits = self.class_head(hs)  # (..., C + 1) softmax or (..., C) focal
        if t is None:  # the box input: the detached box and class probabilities
            seen = torch.cat([boxes, class_probabilities(logits, self.class_loss)], -1).detach()
            t = self.translation_head(pose_in + self.translation_box_embed(seen))
        if self.translation_anchor == "box":
            box = boxes.detach()
            centre = box[..., :2] + box[..., 2:] * t[..., :2]
        else:
            centre = 0.5 + t[..., :2]
        return {
            "pred_logits": logits,
            "pred_boxes": boxes,
            "pred_translation": torch.cat([centre, F.softplus(t[..., 2:])], dim=-1),  # (..., 3)
            "pred_keypoints": keypoints,  # (..., K, 2) normalised (x/W, y/H)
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
