"""Hungarian matching of predicted set elements to ground-truth objects (DETR style).

The paper (Sec. "Multi-Object Keypoint Regression as Set Prediction") uses only the class
probability and the 2D bounding box in the matching cost::

    C = cost_class * (-p[target class]) + cost_bbox * L1(box, box^) + cost_giou * (-GIoU(box, box^))

With focal classification (``LossConfig.class_loss = "focal"``) the class term is Deformable
DETR's: the focal loss of calling the query the target class minus that of calling it not.

Boxes are cxcywh in normalised image coordinates. Each image is solved independently with
:func:`scipy.optimize.linear_sum_assignment`.
"""

from __future__ import annotations

import torch
from scipy.optimize import linear_sum_assignment

from yolopose.box_ops import box_cxcywh_to_xyxy, generalized_box_iou
from yolopose.config import LossConfig

Indices = list[tuple[torch.Tensor, torch.Tensor]]


class HungarianMatcher(torch.nn.Module):
    """One-to-one assignment of the N predictions of each image to its n <= N targets."""

    def __init__(self, loss_config: LossConfig | None = None) -> None:
        super().__init__()
        cfg = loss_config or LossConfig()
        self.cost_class = cfg.cost_class
        self.cost_bbox = cfg.cost_bbox
        self.cost_giou = cfg.cost_giou
        self.class_loss, self.alpha, self.gamma = cfg.class_loss, cfg.focal_alpha, cfg.focal_gamma
        if self.cost_class == 0 and self.cost_bbox == 0 and self.cost_giou == 0:
            raise ValueError("all matcher costs are 0; set cost_class, cost_bbox or cost_giou in LossConfig")

    def cost_matrix(self, outputs: dict, targets: list[dict]) -> torch.Tensor:
        """(B, N, T) cost of every prediction against all T targets of the batch."""
        B, N = outputs["pred_logits"].shape[:2]
        logits = outputs["pred_logits"].flatten(0, 1).float()  # (B*N, num_logits)
        boxes = outputs["pred_boxes"].flatten(0, 1)  # (B*N, 4)
        tgt_ids = torch.cat([t["labels"] for t in targets])  # (T,)
        tgt_boxes = torch.cat([t["boxes"] for t in targets]).to(boxes)  # (T, 4)
        if self.class_loss == "focal":  # Deformable DETR: focal loss of "positive" minus that of "negative"
            prob = logits[:, tgt_ids].sigmoid()  # (B*N, T)
            neg = (1 - self.alpha) * prob.pow(self.gamma) * -(1 - prob + 1e-8).log()
            pos = self.alpha * (1 - prob).pow(self.gamma) * -(prob + 1e-8).log()
            cost_class = pos - neg
        else:
            cost_class = -logits.softmax(-1)[:, tgt_ids]  # (B*N, T)
        cost_bbox = torch.cdist(boxes, tgt_boxes, p=1)  # (B*N, T)
        cost_giou = -generalized_box_iou(box_cxcywh_to_xyxy(boxes), box_cxcywh_to_xyxy(tgt_boxes))
        cost = self.cost_class * cost_class + self.cost_bbox * cost_bbox + self.cost_giou * cost_giou
        return cost.view(B, N, -1)

    @torch.no_grad()
    def forward(self, outputs: dict, targets: list[dict]) -> Indices:
        """Match predictions to targets.

        Args:
            outputs: ``pred_logits`` (B, N, C+1) and ``pred_boxes`` (B, N, 4) cxcywh normalised.
            targets: B dicts with ``labels`` (n,) int64 and ``boxes`` (n, 4) cxcywh normalised.

        Returns:
            B pairs ``(pred_idx, tgt_idx)`` of int64 tensors of length min(N, n): prediction
            ``pred_idx[k]`` is assigned to target ``tgt_idx[k]``.
        """
        return self.match_layers([outputs], targets)[0]

    @torch.no_grad()
    def match_layers(self, layers: list[dict], targets: list[dict]) -> list[Indices]:
        """:meth:`forward` for each of several decoder layers' outputs; one cost computation for all."""
        for outputs in layers:
            _check_inputs(outputs, targets)
        sizes = [len(t["boxes"]) for t in targets]
        if sum(sizes) == 0:
            empty = torch.empty(0, dtype=torch.int64)
            return [[(empty, empty) for _ in targets] for _ in layers]
        stacked = {k: torch.cat([outputs[k] for outputs in layers]) for k in ("pred_logits", "pred_boxes")}  # (L*B, N, .)
        cost = self.cost_matrix(stacked, targets).cpu().view(len(layers), len(targets), -1, sum(sizes))  # (L, B, N, T)
        return [_assign(layer_cost, sizes) for layer_cost in cost]


def _assign(cost: torch.Tensor, sizes: list[int]) -> Indices:
    """(B, N, T) costs against the batch's T targets, ``sizes`` targets per image -> Hungarian indices per image."""
    indices = []
    for b, block in enumerate(cost.split(sizes, dim=-1)):
        rows, cols = linear_sum_assignment(block[b].numpy())
        indices.append((torch.as_tensor(rows, dtype=torch.int64), torch.as_tensor(cols, dtype=torch.int64)))
    return indices


def _check_inputs(outputs: dict, targets: list[dict]) -> None:
    for key in ("pred_logits", "pred_boxes"):
        if key not in outputs:
            raise KeyError(f"matcher needs outputs[{key!r}]; got keys {sorted(outputs)}")
    B = outputs["pred_logits"].shape[0]
    if len(targets) != B:
        raise ValueError(f"got {len(targets)} target dicts for a batch of {B} images; pass one dict per image")
    for i, t in enumerate(targets):
        if "labels" not in t or "boxes" not in t:
            raise KeyError(f"targets[{i}] needs 'labels' and 'boxes' (build them with yolopose.data.targets)")
        if len(t["labels"]) != len(t["boxes"]):
            raise ValueError(f"targets[{i}] has {len(t['labels'])} labels but {len(t['boxes'])} boxes")
