"""The YOLOPose network: ResNet -> 1x1 conv to d -> + sine positions -> Transformer -> heads.

``forward`` returns a DETR-style dict for the N object queries (the contract of the matcher and
criterion)::

    pred_logits       (B, N, C + 1)  class logits; index C is no-object
    pred_boxes        (B, N, 4)      cx, cy, w, h normalised by the input (W, H)
    pred_translation  (B, N, 3)      (u/W, v/H, z [m]) of yolopose.pose_coding
    pred_keypoints    (B, N, K, 2)   IBB keypoints (x/W, y/H), normalised
    pred_rotation     (B, N, 3, 3)   model frame -> camera frame, from RotEst
    aux_outputs       list of dec_layers - 1 dicts with the five keys above, one per earlier
                      decoder layer (only when ``config.loss.aux_loss``)
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from yolopose.backbone import ResNet
from yolopose.config import YOLOPoseConfig
from yolopose.heads import PredictionHeads
from yolopose.inference import Detection, predict
from yolopose.position_encoding import PositionEmbeddingSine
from yolopose.rotest import RotEst
from yolopose.transformer import Transformer

OUTPUT_KEYS = ("pred_logits", "pred_boxes", "pred_translation", "pred_keypoints", "pred_rotation")


class YOLOPose(nn.Module):
    """Multi-object 6D pose network of Amini, Periyasamy and Behnke (2022).

    Args:
        config: sizes (``get_config("paper")`` by default).
        class_names: object names in obj_id order (index i is obj_id i + 1); used by
            :meth:`predict` to name detections, stored in checkpoints.
    """

    def __init__(self, config: YOLOPoseConfig | None = None, class_names: list[str] | tuple[str, ...] | None = None):
        super().__init__()
        config = config or YOLOPoseConfig()
        if class_names is not None and len(class_names) != config.num_classes:
            raise ValueError(f"{len(class_names)} class names given for num_classes={config.num_classes}")
        self.config = config
        self.class_names = tuple(class_names) if class_names is not None else None
        d = config.d_model
        self.backbone = ResNet(config.backbone, config.backbone_norm)
        self.input_proj = nn.Conv2d(self.backbone.num_channels, d, kernel_size=1)
        self.position_encoding = PositionEmbeddingSine(d // 2)
        self.query_embed = nn.Embedding(config.num_queries, d)
        self.transformer = Transformer(d, config.n_heads, config.enc_layers, config.dec_layers, config.dim_feedforward, config.dropout)
        self.heads = PredictionHeads(d, config.head_hidden, config.head_layers, config.num_classes, config.num_keypoints)
        self.rotest = RotEst(config.num_keypoints, config.rotest_hidden, config.rotest_layers, config.rotest_dropout)

    def forward(self, images: torch.Tensor, mask: torch.Tensor | None = None) -> dict:
        """(B, 3, H, W) ImageNet-normalised RGB, optional (B, H, W) bool mask (True = padding) -> outputs dict."""
        if not torch.jit.is_tracing():  # shape checks would be frozen into an ONNX trace
            _check_inputs(images, mask)
        features = self.backbone(images)  # (B, C, h, w)
        B, _, h, w = features.shape
        if mask is None:
            feat_mask = torch.zeros((1, h, w), dtype=torch.bool, device=images.device)
            pos = self.position_encoding(feat_mask).expand(B, -1, -1, -1)  # (B, d, h, w)
            key_padding_mask = None
        else:
            feat_mask = F.interpolate(mask[:, None].float(), size=(h, w))[:, 0] > 0.5  # (B, h, w)
            pos = self.position_encoding(feat_mask)
            key_padding_mask = feat_mask.flatten(1)  # (B, hw)
        src = self.input_proj(features).flatten(2).transpose(1, 2)  # (B, hw, d)
        hs = self.transformer(src, pos.flatten(2).transpose(1, 2), self.query_embed.weight, key_padding_mask)  # (L, B, N, d)
        with torch.autocast(images.device.type, enabled=False):  # heads in full precision under bf16 autocast
            per_layer = self.heads(hs.to(self.query_embed.weight.dtype))
            per_layer["pred_rotation"] = self.rotest(per_layer["pred_keypoints"])  # (L, B, N, 3, 3)
        out: dict = {k: v[-1] for k, v in per_layer.items()}
        if self.config.loss.aux_loss:
            out["aux_outputs"] = [{k: v[i] for k, v in per_layer.items()} for i in range(hs.shape[0] - 1)]
        return out

    @classmethod
    def from_pretrained(cls, path: str | os.PathLike, device: str | torch.device = "cpu") -> "YOLOPose":
        """Load a checkpoint written by :func:`yolopose.checkpoint.save` (see there for ``path``), in eval mode."""
        from yolopose.checkpoint import load  # checkpoint builds YOLOPose, so it imports this module

        return load(path, device=device).model

    def predict(self, images: np.ndarray | Sequence[np.ndarray], K: np.ndarray | Sequence[np.ndarray],
                score_threshold: float = 0.5, bf16: bool = True) -> list[Detection] | list[list[Detection]]:
        """Detect objects and their 6D poses in uint8 RGB images; see :func:`yolopose.inference.predict`."""
        return predict(self, images, K, score_threshold=score_threshold, bf16=bf16)


def _check_inputs(images: torch.Tensor, mask: torch.Tensor | None) -> None:
    if images.ndim != 4 or images.shape[1] != 3 or not images.is_floating_point():
        raise ValueError(f"images must be a float (B, 3, H, W) tensor normalised with ImageNet mean/std, got {images.dtype} {tuple(images.shape)}")
    if images.shape[-2] < 32 or images.shape[-1] < 32:
        raise ValueError(f"images must be at least 32x32 (the backbone stride), got {tuple(images.shape[-2:])}")
    if mask is not None:
        if mask.dtype != torch.bool or mask.shape != (images.shape[0], *images.shape[-2:]):
            raise ValueError(f"mask must be a bool (B, H, W) = {(images.shape[0], *images.shape[-2:])} tensor, got {mask.dtype} {tuple(mask.shape)}")
        if bool(mask.flatten(1).all(1).any()):
            raise ValueError("mask marks every pixel of an image as padding; True means padding")


def count_parameters(model: nn.Module) -> dict[str, int]:
    """Number of parameters of each top-level part and the total, e.g. for reports."""
    counts = {name: sum(p.numel() for p in part.parameters()) for name, part in model.named_children()}
    counts["total"] = sum(counts.values())
    return counts
