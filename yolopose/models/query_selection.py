"""Encoder top-k query selection (RT-DETR, Zhao et al. 2024; the two-stage scheme of Deformable DETR).

Every token of the decoder's memory map proposes an object: a class and a box, as a refinement
of the token's own anchor box (centred on its cell, ``anchor_size`` wide and high, in units of the
image). The ``num_queries`` tokens with the most confident class become the object queries:

* content: the token's (projected) feature, detached (the decoder's input instead of zeros);
* position: an MLP of the proposal's box (the ``query_pos`` of every decoder layer);
* reference box: the proposal, detached; the decoder's box head refines it in logit space.

The proposals of the selected tokens are trained as one more layer of detection outputs (class
and box terms, Hungarian-matched like the decoder's; ``enc_outputs``), so the encoder learns
where the objects are from dense supervision while the queries start on them. Not the paper's
design: an option past it (``YOLOPoseConfig.query_selection``).
"""

from __future__ import annotations

import math

import torch
from torch import nn

from yolopose.models.heads import MLP, class_probabilities

#: Width and height of every token's anchor box, normalised by the image size (RT-DETR's 0.05 * 2^level
#: for the stride-16 level).
ANCHOR_SIZE = 0.1


def inverse_sigmoid(x: torch.Tensor, eps: float = 1e-5) -> torch.Tensor:
    """logit(x), with x clamped to [eps, 1 - eps]."""
    x = x.clamp(eps, 1 - eps)
    return torch.log(x / (1 - x))


def anchor_logits(h: int, w: int, device: torch.device, anchor_size: float = ANCHOR_SIZE) -> torch.Tensor:
    """(h * w, 4) anchor boxes (cx, cy, w, h) of an h x w token grid in row-major order, as logits."""
    ys, xs = torch.meshgrid(torch.arange(h, device=device), torch.arange(w, device=device), indexing="ij")
    centres = torch.stack([(xs.flatten() + 0.5) / w, (ys.flatten() + 0.5) / h], -1)  # (hw, 2)
    return inverse_sigmoid(torch.cat([centres, torch.full_like(centres, anchor_size)], -1))


class QuerySelection(nn.Module):
    """(B, HW, d) memory tokens of an h x w map -> the decoder's queries and the proposals behind them.

    Args:
        d_model: token width.
        num_queries: tokens selected per image (N).
        num_logits: class logits per proposal (the model's: C + 1 softmax or C focal).
        class_loss: ``"softmax"`` or ``"focal"`` (how a proposal's confidence is read).
        class_prior: focal only: the prior probability the class bias starts at.
    """

    def __init__(self, d_model: int, num_queries: int, num_logits: int, class_loss: str, class_prior: float | None):
        super().__init__()
        self.num_queries, self.class_loss = num_queries, class_loss
        self.enc_output = nn.Sequential(nn.Linear(d_model, d_model), nn.LayerNorm(d_model))
        self.class_head = nn.Linear(d_model, num_logits)
        if class_prior is not None:
            nn.init.constant_(self.class_head.bias, -math.log((1 - class_prior) / class_prior))
        self.bbox_head = MLP(d_model, d_model, 4, 3)
        nn.init.zeros_(self.bbox_head.layers[-1].weight)  # proposals start at their anchors
        nn.init.zeros_(self.bbox_head.layers[-1].bias)
        self.query_pos_head = MLP(4, 2 * d_model, d_model, 2)

    def forward(self, memory: torch.Tensor, hw: tuple[int, int], key_padding_mask: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
        """Select the queries.

        Args:
            memory: (B, HW, d) tokens of the (h, w) = ``hw`` map, row-major.
            key_padding_mask: optional (B, HW) bool, True = padding (never selected).

        Returns:
            ``tgt`` (B, N, d) query contents (detached), ``query_pos`` (B, N, d), ``reference``
            (B, N, 4) proposal boxes (cx, cy, w, h normalised, detached) and the proposals
            ``{"pred_logits": (B, N, num_logits), "pred_boxes": (B, N, 4)}`` of the selected tokens.
        """
        B, HW, d = memory.shape
        if HW != hw[0] * hw[1]:
            raise ValueError(f"{HW} memory tokens for an {hw[0]} x {hw[1]} map")
        if HW < self.num_queries:
            raise ValueError(f"query selection needs at least num_queries={self.num_queries} tokens, got {HW}: "
                             "use a larger image_size or fewer queries")
        feats = self.enc_output(memory)  # (B, HW, d)
        logits = self.class_head(feats)  # (B, HW, num_logits)
        boxes = (self.bbox_head(feats) + anchor_logits(*hw, memory.device).to(feats.dtype)).sigmoid()  # (B, HW, 4)
        confidence = class_probabilities(logits.detach().float(), self.class_loss).max(-1).values  # (B, HW)
        if key_padding_mask is not None:
            confidence = confidence.masked_fill(key_padding_mask, -1.0)
        top = confidence.topk(self.num_queries, dim=1).indices  # (B, N)

        def gather(x: torch.Tensor) -> torch.Tensor:
            return x.gather(1, top[..., None].expand(-1, -1, x.shape[-1]))

        proposals = {"pred_logits": gather(logits), "pred_boxes": gather(boxes)}
        reference = proposals["pred_boxes"].detach()
        return gather(feats).detach(), self.query_pos_head(reference), reference, proposals
