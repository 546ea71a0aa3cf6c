"""Hungarian loss of YOLOPose (paper Sec. "Loss Function"), DETR-style ``SetCriterion``.

After matching (:class:`yolopose.losses.matcher.HungarianMatcher`) every matched pair contributes
the paper's per-object formula; each sum over matched objects is divided by ``num_boxes``
(the number of ground-truth objects, averaged over ``torch.distributed`` ranks when running
distributed). With the default :class:`yolopose.config.LossConfig` weights the terms are::

    loss_ce          1    * NLL of the class, no-object class weighted 0.4 (weighted mean over queries);
                            with ``class_loss="focal"``: sigmoid focal loss (alpha 0.25, gamma 2) of
                            all N x C logits against one-hot targets, summed / num_boxes
    loss_bbox        5    * ||b - b^||_1 (cxcywh, normalised)
    loss_giou        2    * (1 - GIoU(b, b^))
    loss_keypoints   10   * ||K - K^||_1 over the 32 x 2 normalised keypoint coordinates
    loss_cross_ratio 1    * sum over the 12 IBB edges of smoothL1(CR^2_pred - 16/9)
    loss_rotation    0.02 * PLoss (mean_x ||R x - R^ x||_1) or, for symmetric classes,
                            SLoss (mean_x1 min_x2 ||R x1 - R^ x2||_1), model points in metres
    loss_translation 0.02 * ||t - t^||_1 on the (u/W, v/H, z[m]) encoding

Cross-ratio scale: the squared cross-ratio of four collinear points is invariant to any
scaling of the image plane, even an anisotropic one, so exact projections give 16/9 in
normalised as well as pixel coordinates. Predicted points are not exactly collinear,
though, and then the (W, H) aspect matters; the criterion therefore evaluates the ratio in
pixel units (normalised keypoints times the (W, H) of the network input), the image-plane geometry
of the paper's formula. The overall scale does not change the value.

With ``aux_loss`` every entry of ``outputs["aux_outputs"]`` (one per earlier decoder layer)
is matched and scored the same way; its terms get the suffix ``_<layer index>``. The proposals of
query selection (``outputs["enc_outputs"]``) are matched on their own and scored by the class and
box terms alone (suffix ``_enc``), as RT-DETR scores its encoder's top-k.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import torch
import torch.distributed as dist
import torch.nn.functional as F
from scipy.spatial import cKDTree

from yolopose.box_ops import box_cxcywh_to_xyxy, paired_generalized_box_iou
from yolopose.config import DEFAULT_IMAGE_SIZE, DEFAULT_NUM_CLASSES, LossConfig, YOLOPoseConfig
from yolopose.geometry.keypoints import CROSS_RATIO_SQ, EDGE_QUADS
from yolopose.losses.matcher import HungarianMatcher, Indices

OUTPUT_KEYS = ("pred_logits", "pred_boxes", "pred_keypoints", "pred_translation", "pred_rotation")
TARGET_KEYS = ("labels", "boxes", "keypoints", "translation", "rotation")
POSE_TERMS = ("loss_keypoints", "loss_cross_ratio", "loss_rotation", "loss_translation")
SLOSS_CHUNK = 512  # rows of the (P, P) SLoss distance matrix computed at once


def stack_model_points(points_by_id: Mapping[int, np.ndarray], num_classes: int = DEFAULT_NUM_CLASSES) -> torch.Tensor:
    """obj_id (1..C) -> (P, 3) model points (model frame, m) into the (C, P, 3) tensor the criterion takes."""
    missing = [i for i in range(1, num_classes + 1) if i not in points_by_id]
    if missing:
        raise ValueError(f"model points missing for obj_ids {missing}; the criterion needs all {num_classes} classes")
    sizes = {len(points_by_id[i]) for i in range(1, num_classes + 1)}
    if len(sizes) != 1:
        raise ValueError(f"every class needs the same number of model points, got sizes {sorted(sizes)}")
    return torch.as_tensor(np.stack([points_by_id[i] for i in range(1, num_classes + 1)]), dtype=torch.float32)


def pose_loss_scale(loss_config: LossConfig, iteration: int) -> float:
    """Weight of the pose terms at 0-based ``iteration``: 0 for ``pose_warmup_iters``, then a linear ramp to 1."""
    warmup = loss_config.pose_warmup_iters
    if warmup <= 0:
        return 1.0
    return float(min(max((iteration - warmup) / warmup, 0.0), 1.0))


def nearest_l1(query: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """(S, Q, 3) query and (S, P, 3) points -> (S, Q) index of each query's L1-nearest point.

    On CPU one k-d tree (scipy) over all S point sets, each shifted along x by its own multiple
    of a power-of-two spacing larger than 8x the largest coordinate, so a query's nearest point
    always lies in its own set (in-set L1 distances are at most 6x it, cross-set ones more) and
    the shifts are exact in float64: the same argmin as one tree per set, in one call on
    ``torch.get_num_threads()`` threads. On other devices the chunked dense ``cdist``.
    """
    if query.device.type == "cpu":
        S, Q, P = query.shape[0], query.shape[1], points.shape[1]
        if S == 0:
            return torch.empty(0, Q, dtype=torch.int64)
        q = query.detach().to(torch.float64, copy=True).numpy()  # copies: shifted in place below
        p = points.detach().to(torch.float64, copy=True).numpy()
        reach = max(float(np.abs(q).max()), float(np.abs(p).max()), 1e-6)
        shift = (2.0 ** np.ceil(np.log2(8 * reach + 1e-3))) * np.arange(S)  # (S,)
        q[..., 0] += shift[:, None]
        p[..., 0] += shift[:, None]
        # sliding-midpoint splits instead of medians, no node shrinking: built in 37 vs 58 ms for 150 x 1500
        # points, queried as fast, the same neighbours (measured)
        tree = cKDTree(p.reshape(-1, 3), balanced_tree=False, compact_nodes=False)
        _, flat = tree.query(q.reshape(-1, 3), p=1, workers=torch.get_num_threads())
        return torch.from_numpy(flat.reshape(S, Q) - P * np.arange(S)[:, None]).long()
    return torch.cat([torch.cdist(c, points, p=1).argmin(-1) for c in query.split(SLOSS_CHUNK, dim=1)], 1)


def rotation_loss(R_gt: torch.Tensor, R_pred: torch.Tensor, points: torch.Tensor, symmetric: torch.Tensor,
                  sloss_points: int | None = None) -> torch.Tensor:
    """PoseCNN's PLoss / SLoss per object (metres).

    Args:
        R_gt, R_pred: (M, 3, 3) rotations.
        points: (M, P, 3) model points of each object's class (model frame, m).
        symmetric: (M,) bool; True selects SLoss.
        sloss_points: SLoss averages over this many of the P points x1, drawn at random (torch's
            generator) for each call, the min still running over all P points x2: an unbiased
            estimate of the full SLoss at 1/P-th of the nearest-neighbour searches per point.
            None (the paper) = all P.

    Returns:
        (M,) mean over model points of the L1 distance (to the closest point for SLoss).
    """
    gt = points @ R_gt.transpose(1, 2)  # (M, P, 3)
    pred = points @ R_pred.transpose(1, 2)  # (M, P, 3)
    loss = (gt - pred).abs().sum(-1).mean(-1)  # (M,) PLoss
    if symmetric.any():
        gt_s, pred_s = gt[symmetric], pred[symmetric]  # (S, P, 3)
        if sloss_points is not None and sloss_points < gt_s.shape[1]:
            gt_s = gt_s[:, torch.randperm(gt_s.shape[1], device=gt_s.device)[:sloss_points]]  # (S, Q, 3) query points
        nearest = nearest_l1(gt_s.detach(), pred_s.detach())  # the min's gradient flows through the selected pair only
        closest = torch.gather(pred_s, 1, nearest[..., None].expand(-1, -1, 3))  # (S, Q, 3)
        loss = loss.masked_scatter(symmetric, (gt_s - closest).abs().sum(-1).mean(-1))  # SLoss rows
    return loss


def sigmoid_focal_loss(logits: torch.Tensor, targets: torch.Tensor, alpha: float = 0.25, gamma: float = 2.0) -> torch.Tensor:
    """Elementwise focal loss (Lin et al. 2017) of sigmoid ``logits`` against 0/1 ``targets``, same shape."""
    prob = logits.sigmoid()
    ce = F.binary_cross_entropy_with_logits(logits, targets, reduction="none")
    p_t = prob * targets + (1 - prob) * (1 - targets)
    return (alpha * targets + (1 - alpha) * (1 - targets)) * ce * (1 - p_t).pow(gamma)


def cross_ratio_sq(kp: torch.Tensor) -> torch.Tensor:
    """Squared cross-ratio of every edge: (..., 32, 2) keypoints -> (..., 12).

    Uses |c-a|^2 |d-b|^2 / (|c-b|^2 |d-a|^2); equals 16/9 for an exact projection.
    """
    q = torch.as_tensor(EDGE_QUADS, device=kp.device)
    a, b, c, d = (kp[..., q[:, i], :] for i in range(4))

    def sq(u, v):
        return ((u - v) ** 2).sum(-1)

    return sq(c, a) * sq(d, b) / (sq(c, b) * sq(d, a)).clamp_min(1e-12)


def cross_ratio_loss(keypoints: torch.Tensor, image_hw: tuple[int, int]) -> torch.Tensor:
    """(M, 32, 2) normalised keypoints -> (M,) sum over the 12 edges of smoothL1(CR^2 - 16/9)."""
    H, W = image_hw
    scale = keypoints.new_tensor([W, H])
    cr = cross_ratio_sq(keypoints * scale)  # (M, 12)
    return F.smooth_l1_loss(cr, torch.full_like(cr, CROSS_RATIO_SQ), reduction="none").sum(-1)


def num_boxes_across_ranks(targets: list[dict], device: torch.device) -> float:
    """Number of target objects per rank (summed over ranks / world size when distributed), at least 1."""
    n = torch.tensor([float(sum(len(t["labels"]) for t in targets))], device=device)
    if dist.is_available() and dist.is_initialized():
        dist.all_reduce(n)
        n = n / dist.get_world_size()
    return max(float(n.item()), 1.0)


class SetCriterion(torch.nn.Module):
    """All YOLOPose loss terms, weighted by :class:`LossConfig` (see the module docstring)."""

    def __init__(self, model_points: torch.Tensor, symmetric: torch.Tensor, loss_config: LossConfig | None = None,
                 num_classes: int = DEFAULT_NUM_CLASSES, image_hw: tuple[int, int] = DEFAULT_IMAGE_SIZE,
                 matcher: HungarianMatcher | None = None) -> None:
        """
        Args:
            model_points: (C, P, 3) points per class (index = label = obj_id - 1), model frame, metres.
            symmetric: (C,) bool; True = symmetric class (SLoss).
            image_hw: (H, W) of the network input (``config.image_size``); only used to measure
                cross-ratios in pixels.
        """
        super().__init__()
        self.cfg = loss_config or LossConfig()
        if model_points.ndim != 3 or model_points.shape[0] != num_classes or model_points.shape[2] != 3:
            raise ValueError(f"model_points must be (num_classes={num_classes}, P, 3), got {tuple(model_points.shape)}")
        if model_points.shape[1] != self.cfg.n_model_points:
            raise ValueError(f"model_points has {model_points.shape[1]} points per class but LossConfig.n_model_points "
                             f"is {self.cfg.n_model_points}; sample that many or change the config")
        if symmetric.shape != (num_classes,):
            raise ValueError(f"symmetric must be a (num_classes={num_classes},) bool tensor, got {tuple(symmetric.shape)}")
        self.num_classes = num_classes
        self.image_hw = tuple(image_hw)
        self.matcher = matcher or HungarianMatcher(self.cfg)
        self.register_buffer("model_points", model_points.float())
        self.register_buffer("symmetric", symmetric.bool())
        empty_weight = torch.ones(num_classes + 1)
        empty_weight[-1] = self.cfg.no_object_weight
        self.register_buffer("empty_weight", empty_weight)

    @classmethod
    def from_config(cls, config: YOLOPoseConfig, model_points: torch.Tensor, symmetric: torch.Tensor) -> "SetCriterion":
        return cls(model_points, symmetric, config.loss, config.num_classes, config.image_size)

    def class_losses(self, logits: torch.Tensor, matched: tuple[torch.Tensor, ...], labels: torch.Tensor,
                     num_boxes: float) -> torch.Tensor:
        """(L, B, N, num_logits) logits of L layers -> (L,) weighted-mean NLL (softmax) or summed focal / num_boxes.

        ``matched``: the (layer, image, query) indices of :func:`_matched`; ``labels``: (M,) their target classes.
        """
        L, B, N = logits.shape[:3]
        classes = torch.full((L, B, N), self.num_classes, dtype=torch.int64, device=logits.device)
        classes[matched] = labels
        if self.cfg.class_loss == "focal":
            onehot = F.one_hot(classes, self.num_classes + 1)[..., :-1].to(logits.dtype)  # no-object = all zeros
            focal = sigmoid_focal_loss(logits, onehot, self.cfg.focal_alpha, self.cfg.focal_gamma)
            return focal.flatten(1).sum(1) / num_boxes
        nll = F.cross_entropy(logits.flatten(0, 2), classes.flatten(), self.empty_weight, reduction="none")  # weighted
        return nll.view(L, -1).sum(1) / self.empty_weight[classes].view(L, -1).sum(1)  # = reduction "mean" per layer

    def forward(self, outputs: dict, targets: list[dict], pose_scale: float = 1.0) -> dict[str, torch.Tensor]:
        """Weighted terms of the last layer (and of each aux layer, suffixed ``_i``) plus their sum ``loss``.

        All layers are matched and scored together: each term is computed once for the matched
        pairs of every layer and summed per layer (one SLoss nearest-neighbour search in all).
        ``pose_scale`` multiplies the pose terms (:data:`POSE_TERMS`) in ``loss`` (detection warm-up,
        :func:`pose_loss_scale`); the returned terms themselves are unscaled.
        """
        cfg = self.cfg
        layers = [outputs] + (list(outputs.get("aux_outputs", [])) if cfg.aux_loss else [])
        for layer in layers:
            _check(layer, targets)
        device = outputs["pred_logits"].device
        num_boxes = num_boxes_across_ranks(targets, device)
        indices = self.matcher.match_layers(layers, targets)
        pred = {k: torch.stack([layer[k] for layer in layers]) for k in OUTPUT_KEYS}  # (L, B, N, ...)
        matched = layer, batch, query = _matched(indices)
        tgt = {k: torch.cat([t[k][j] for layer_idx in indices for t, (_, j) in zip(targets, layer_idx)]).to(device)
               for k in TARGET_KEYS}  # (M, ...) over all layers' matches
        boxes, kps = pred["pred_boxes"][layer, batch, query], pred["pred_keypoints"][layer, batch, query]
        rot = rotation_loss(tgt["rotation"], pred["pred_rotation"][layer, batch, query], self.model_points[tgt["labels"]],
                            self.symmetric[tgt["labels"]], cfg.sloss_points)
        per_match = {
            **self.box_terms(boxes, tgt["boxes"]),
            "loss_keypoints": cfg.keypoint_l1 * (kps - tgt["keypoints"]).abs().flatten(1).sum(1),
            "loss_cross_ratio": cfg.cross_ratio * cross_ratio_loss(kps, self.image_hw),
            "loss_rotation": cfg.pose * rot,
            "loss_translation": cfg.pose * (pred["pred_translation"][layer, batch, query] - tgt["translation"]).abs().sum(1),
        }
        per_layer = {"loss_ce": cfg.ce * self.class_losses(pred["pred_logits"], matched, tgt["labels"], num_boxes)}
        for k, v in per_match.items():
            per_layer[k] = torch.zeros(len(layers), dtype=v.dtype, device=device).index_add(0, layer, v) / num_boxes
        losses = {}
        for i in range(len(layers)):  # layer 0 is the final one (no suffix), layer i the aux layer i - 1
            losses.update({(k if i == 0 else f"{k}_{i - 1}"): v[i] for k, v in per_layer.items()})
        weights = torch.tensor([pose_scale if k in POSE_TERMS else 1.0 for k in per_layer], device=device)
        losses["loss"] = (torch.stack(list(per_layer.values())).sum(1) * weights).sum()
        if "enc_outputs" in outputs:
            proposal_terms = self.proposal_losses(outputs["enc_outputs"], targets, num_boxes)
            losses.update(proposal_terms)
            losses["loss"] = losses["loss"] + sum(proposal_terms.values())
        return losses

    def box_terms(self, boxes: torch.Tensor, target_boxes: torch.Tensor) -> dict[str, torch.Tensor]:
        """(M, 4) matched predicted and target boxes (cxcywh, normalised) -> weighted (M,) L1 and GIoU terms."""
        giou = paired_generalized_box_iou(box_cxcywh_to_xyxy(boxes), box_cxcywh_to_xyxy(target_boxes))
        return {"loss_bbox": self.cfg.bbox_l1 * (boxes - target_boxes).abs().flatten(1).sum(1),
                "loss_giou": self.cfg.bbox_giou * (1 - giou)}

    def proposal_losses(self, proposals: dict, targets: list[dict], num_boxes: float) -> dict[str, torch.Tensor]:
        """Class and box terms (suffix ``_enc``) of query selection's proposals, Hungarian-matched on their own.

        ``proposals``: ``pred_logits`` (B, N, num_logits) and ``pred_boxes`` (B, N, 4) of the selected tokens.
        """
        indices = self.matcher.match_layers([proposals], targets)
        matched = _matched(indices)
        device = proposals["pred_boxes"].device
        labels = torch.cat([t["labels"][j] for t, (_, j) in zip(targets, indices[0])]).to(device)
        target_boxes = torch.cat([t["boxes"][j] for t, (_, j) in zip(targets, indices[0])]).to(device)
        boxes = proposals["pred_boxes"][matched[1], matched[2]]
        terms = {"loss_ce_enc": self.cfg.ce * self.class_losses(proposals["pred_logits"][None], matched, labels, num_boxes)[0]}
        terms.update({f"{k}_enc": v.sum() / num_boxes for k, v in self.box_terms(boxes, target_boxes).items()})
        return terms


def _matched(indices: list[Indices]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(layer, image, query) index of every matched prediction of every layer, in target order."""
    layer = torch.cat([torch.full_like(src, i) for i, layer_idx in enumerate(indices) for src, _ in layer_idx])
    batch = torch.cat([torch.full_like(src, b) for layer_idx in indices for b, (src, _) in enumerate(layer_idx)])
    query = torch.cat([src for layer_idx in indices for src, _ in layer_idx])
    return layer, batch, query


def _check(outputs: dict, targets: list[dict]) -> None:
    missing = [k for k in OUTPUT_KEYS if k not in outputs]
    if missing:
        raise KeyError(f"model outputs lack {missing}; the criterion needs {list(OUTPUT_KEYS)}")
    for i, t in enumerate(targets):
        lacking = [k for k in TARGET_KEYS if k not in t]
        if lacking:
            raise KeyError(f"targets[{i}] lacks {lacking}; build targets with yolopose.data.targets.build_target")
