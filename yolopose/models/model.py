"""The YOLOPose network: ResNet -> 1x1 conv to d -> + sine positions -> Transformer -> heads.

``forward`` returns a DETR-style dict for the N object queries (the contract of the matcher and
criterion)::

    pred_logits       (B, N, C + 1)  class logits; index C is no-object (softmax classification)
                      (B, N, C)      per-class sigmoid logits (``loss.class_loss = "focal"``)
    pred_boxes        (B, N, 4)      cx, cy, w, h normalised by the input (W, H)
    pred_translation  (B, N, 3)      (u/W, v/H, z [m]) of yolopose.pose_coding
    pred_keypoints    (B, N, K, 2)   IBB keypoints (x/W, y/H), normalised
    pred_rotation     (B, N, 3, 3)   model frame -> camera frame, from RotEst
    aux_outputs       list of dec_layers - 1 dicts with the five keys above, one per earlier
                      decoder layer (only in training mode with ``config.loss.aux_loss``: in
                      eval mode the heads and RotEst run on the last layer alone)
    enc_outputs       with ``config.query_selection``, in training mode: the selected tokens'
                      proposals, ``pred_logits`` (B, N, .) and ``pred_boxes`` (B, N, 4)
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from yolopose.checkpoint_format import read_checkpoint
from yolopose.config import YOLOPoseConfig
from yolopose.models.backbone import build_backbone
from yolopose.models.heads import PredictionHeads
from yolopose.models.inference import DEFAULT_SCORE_THRESHOLD, Detection, predict
from yolopose.models.position_encoding import PositionEmbeddingSine
from yolopose.models.query_selection import QuerySelection, inverse_sigmoid
from yolopose.models.roi_features import BoxPooledFeatures
from yolopose.models.rotest import RotEst
from yolopose.models.transformer import Transformer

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
        config.validate()
        self.config = config
        self.class_names = tuple(class_names) if class_names is not None else None
        d = config.d_model
        self.backbone = build_backbone(config.backbone, config.backbone_norm, config.freeze_backbone,
                                       config.train_c5_stages)
        c4, c5 = self.backbone.channels
        self.input_proj = nn.Conv2d(c5, d, kernel_size=1)  # stride-32 map -> d
        self.input_proj_c4 = nn.Conv2d(c4, d, kernel_size=1) if 16 in config.feature_strides else None
        self.position_encoding = PositionEmbeddingSine(d // 2)
        class_prior = 0.01 if config.loss.class_loss == "focal" else None
        if config.query_selection:  # the queries come from the encoder's tokens
            self.query_selection = QuerySelection(d, config.num_queries, config.num_logits, config.loss.class_loss,
                                                  class_prior)
        else:  # DETR's learned object queries
            self.query_embed = nn.Embedding(config.num_queries, d)
        self.transformer = Transformer(d, config.n_heads, config.enc_layers, config.dec_layers, config.dim_feedforward, config.dropout)
        self.heads = PredictionHeads(d, config.head_hidden, config.head_layers, config.num_logits, config.num_keypoints,
                                     class_prior=class_prior,
                                     keypoint_anchor=config.keypoint_anchor, translation_anchor=config.translation_anchor,
                                     translation_box_input=config.translation_box_input, class_loss=config.loss.class_loss,
                                     box_features=BoxPooledFeatures(d) if config.keypoint_box_features else None)
        self.rotest = RotEst(config.num_keypoints, config.rotest_hidden, config.rotest_layers, config.rotest_dropout)

    def train(self, mode: bool = True) -> "YOLOPose":
        """As ``nn.Module.train``; a frozen backbone stays in eval mode (its frozen BatchNorm and
        stages have no training behaviour, the stages ``train_c5_stages`` trains included)."""
        super().train(mode)
        if self.config.freeze_backbone:
            self.backbone.eval()
        return self

    def backbone_features(self, images: torch.Tensor) -> list[torch.Tensor]:
        """(B, 3, H, W) normalised images -> the backbone maps that :meth:`forward_features` takes.

        The trunk's compact maps (``trunk_levels``): ``[C5]`` for ``feature_strides=(32,)``,
        ``[C4, C5]`` for ``(16, 32)``; with ``train_c5_stages`` the stride-16 map ``[C4]`` alone
        (:meth:`forward_features` runs the stages after it). With a frozen backbone they depend on
        the image alone (cacheable).
        """
        with torch.set_grad_enabled(torch.is_grad_enabled() and not self.config.freeze_backbone):
            if self.config.train_c5_stages:
                return [self.backbone.c4_map(images)]
            levels = self.backbone.trunk_levels(images)
        return levels if self.input_proj_c4 is not None else levels[-1:]

    def forward(self, images: torch.Tensor | list[torch.Tensor], mask: torch.Tensor | None = None) -> dict:
        """(B, 3, H, W) ImageNet-normalised RGB, optional (B, H, W) bool mask (True = padding) -> outputs dict.

        A list instead of ``images`` is taken as the backbone maps of :meth:`backbone_features`
        (cached features): the backbone is skipped.
        """
        if isinstance(images, (list, tuple)):
            return self.forward_features(list(images), mask)
        if not torch.jit.is_tracing():  # shape checks would be frozen into an ONNX trace
            _check_inputs(images, mask)
        if images.device.type == "cpu" and torch.is_autocast_enabled("cpu"):
            images = images.contiguous(memory_format=torch.channels_last)  # oneDNN's fast bf16 layout
        return self.forward_features(self.backbone_features(images), mask)

    def forward_features(self, features: list[torch.Tensor], mask: torch.Tensor | None = None) -> dict:
        """Backbone maps of :meth:`backbone_features` (+ optional image mask) -> outputs dict."""
        if not torch.is_autocast_enabled(features[-1].device.type):  # e.g. bf16 cached maps in an fp32 run
            features = [f.to(self.input_proj.weight.dtype) for f in features]
        if self.config.train_c5_stages:  # [C4] -> the trunk's compact [C4, C5] (or [C5])
            c5 = self.backbone.c5_from_c4(features[0])
            features = [features[0], c5] if self.input_proj_c4 is not None else [c5]
        features = self.backbone.neck(features)
        reference = proposals = None  # query selection's reference boxes and proposals
        src = self.input_proj(features[-1])  # (B, d, h32, w32)
        if self.input_proj_c4 is not None and self.config.hybrid_encoder:
            hs, memory, reference, proposals = self._hybrid(features[0], src, mask)
        else:
            memory = None
            if self.input_proj_c4 is not None:
                src = self._join_c4(features[0], src)  # (B, d, h16, w16)
            pos, key_padding_mask = self._positions(src, mask)
            hs = self.transformer(src.flatten(2).transpose(1, 2), pos, self.query_embed.weight, key_padding_mask)  # (L, B, N, d)
        aux = self.training and self.config.loss.aux_loss
        if not aux:  # only the aux losses read the earlier layers: skip their heads and RotEst
            hs = hs[-1:]
        device = hs.device.type
        mixed = torch.get_autocast_dtype(device) if torch.is_autocast_enabled(device) else None
        with torch.autocast(device, enabled=False):  # heads in full precision under bf16 autocast,
            dtype = self.input_proj.weight.dtype  # but for the box features' wide output projection
            per_layer = self.heads(hs.to(dtype), pose_grad=self.config.loss.pose_grad_to_decoder,
                                   memory=None if memory is None else memory.to(dtype), box_features_dtype=mixed,
                                   reference_logits=None if reference is None else inverse_sigmoid(reference.to(dtype)))
        per_layer["pred_rotation"] = self.rotest(per_layer["pred_keypoints"])  # (L, B, N, 3, 3), hidden layers autocast
        out: dict = {k: v[-1] for k, v in per_layer.items()}
        if aux:
            out["aux_outputs"] = [{k: v[i] for k, v in per_layer.items()} for i in range(hs.shape[0] - 1)]
        if self.training and proposals is not None:
            out["enc_outputs"] = proposals
        return out

    def _hybrid(self, c4: torch.Tensor, src: torch.Tensor, mask: torch.Tensor | None) -> tuple:
        """RT-DETR's efficient hybrid encoder: attention within the (B, d, h32, w32) tokens ``src`` only,
        then the stride-16 ``c4`` map joins them as the decoder's memory.

        Returns (L, B, N, d) decoder outputs, the (B, d, h16, w16) memory map, and with query
        selection the (B, N, 4) reference boxes and the proposals (else None, None).
        """
        memory = self._join_c4(c4, self._encode(src, mask))  # (B, d, h16, w16)
        pos, key_padding_mask = self._positions(memory, mask)
        tokens = memory.flatten(2).transpose(1, 2)  # (B, HW, d)
        if not self.config.query_selection:
            return self.transformer.decode(tokens, pos, self.query_embed.weight, key_padding_mask), memory, None, None
        tgt, query_pos, reference, proposals = self.query_selection(tokens, memory.shape[-2:], key_padding_mask)
        return self.transformer.decode(tokens, pos, query_pos, key_padding_mask, tgt=tgt), memory, reference, proposals

    def _join_c4(self, c4: torch.Tensor, coarse: torch.Tensor) -> torch.Tensor:
        """proj(C4) + the (B, d, h32, w32) map upsampled 2x (nearest) -> (B, d, h16, w16)."""
        c4 = self.input_proj_c4(c4)
        return c4 + F.interpolate(coarse, size=c4.shape[-2:], mode="nearest")

    def _positions(self, src: torch.Tensor, mask: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Sine positions (B, hw, d) of the (B, d, h, w) map ``src`` and its (B, hw) padding mask (or None)."""
        B, _, h, w = src.shape
        if mask is None:
            feat_mask = torch.zeros((1, h, w), dtype=torch.bool, device=src.device)
            return self.position_encoding(feat_mask).expand(B, -1, -1, -1).flatten(2).transpose(1, 2), None
        feat_mask = F.interpolate(mask[:, None].float(), size=(h, w))[:, 0] > 0.5  # (B, h, w)
        return self.position_encoding(feat_mask).flatten(2).transpose(1, 2), feat_mask.flatten(1)

    def _encode(self, src: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
        """(B, d, h, w) map -> the encoder's memory as a (B, d, h, w) map."""
        B, d, h, w = src.shape
        pos, key_padding_mask = self._positions(src, mask)
        memory = self.transformer.encode(src.flatten(2).transpose(1, 2), pos, key_padding_mask)  # (B, hw, d)
        return memory.transpose(1, 2).reshape(B, d, h, w)

    @classmethod
    def from_pretrained(cls, path: str | os.PathLike, device: str | torch.device = "cpu") -> "YOLOPose":
        """The network of a checkpoint (:func:`yolopose.engine.checkpoint.save`), on ``device`` in eval mode.

        ``path``: either file of the checkpoint, their prefix, a checkpoint folder or a training
        run folder (its newest checkpoint); see :func:`yolopose.checkpoint_format.resolve_checkpoint`.
        """
        return read_checkpoint(path).build(cls, device)

    def predict(self, images: np.ndarray | Sequence[np.ndarray], K: np.ndarray | Sequence[np.ndarray],
                score_threshold: float = DEFAULT_SCORE_THRESHOLD, precision: str = "auto") -> list[Detection] | list[list[Detection]]:
        """Detect objects and their 6D poses in uint8 RGB images; see :func:`yolopose.models.inference.predict`."""
        return predict(self, images, K, score_threshold=score_threshold, precision=precision)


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
