"""Typed configuration of YOLOPose: one design, two presets (``paper`` and ``small``).

Every number of the paper (Amini, Periyasamy, Behnke 2022, Method and Hyperparameters) is a
field here. ``small`` shrinks sizes for CPU training; it never changes the design.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field


@dataclass
class LossConfig:
    """Loss and matcher weights (paper, Sec. Loss Function and Hyperparameters)."""

    # Hungarian matcher costs (DETR): class probability, bbox L1, bbox GIoU.
    cost_class: float = 1.0
    cost_bbox: float = 5.0
    cost_giou: float = 2.0
    # Class NLL; the no-object class is down-weighted by 0.4.
    ce: float = 1.0
    no_object_weight: float = 0.4
    # Bounding box: GIoU x2 + L1 x5.
    bbox_giou: float = 2.0
    bbox_l1: float = 5.0
    # Keypoints: gamma * L1 + delta * cross-ratio smooth-L1 (CR^2 = 16/9).
    keypoint_l1: float = 10.0
    cross_ratio: float = 1.0
    # Pose: 0.02 * (PLoss/SLoss on model points + L1 translation).
    pose: float = 0.02
    n_model_points: int = 1500
    # DETR-style auxiliary losses on every decoder layer.
    aux_loss: bool = True


@dataclass
class YOLOPoseConfig:
    """Model sizes. Defaults are the paper's (ResNet50, d=256, 6+6 layers, 8 heads, N=20)."""

    backbone: str = "resnet50"
    # "frozen": FrozenBatchNorm2d + frozen stem/layer1 (DETR; for ImageNet-pretrained weights).
    # "batch": trainable BatchNorm2d, everything trains (for training from scratch).
    backbone_norm: str = "frozen"
    d_model: int = 256
    n_heads: int = 8
    enc_layers: int = 6
    dec_layers: int = 6
    dim_feedforward: int = 2048
    dropout: float = 0.1
    num_queries: int = 20
    num_classes: int = 21  # YCB-V objects; index num_classes is the no-object class
    num_keypoints: int = 32  # interpolated bounding box: 8 corners + 24 edge points
    image_size: tuple[int, int] = (480, 640)  # (H, W) of the network input
    head_hidden: int = 256
    head_layers: int = 3
    rotest_layers: int = 6
    rotest_hidden: int = 1024
    rotest_dropout: float = 0.5
    loss: LossConfig = field(default_factory=LossConfig)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "YOLOPoseConfig":
        """Build from :meth:`to_dict` output; unknown keys raise ``ValueError``."""
        data = dict(data)
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown YOLOPose config keys {sorted(unknown)}; known: {sorted(known)}")
        loss = data.pop("loss", {})
        loss_known = {f.name for f in dataclasses.fields(LossConfig)}
        if set(loss) - loss_known:
            raise ValueError(f"unknown loss config keys {sorted(set(loss) - loss_known)}")
        if "image_size" in data:
            data["image_size"] = tuple(data["image_size"])
        return cls(**data, loss=LossConfig(**loss))


PRESETS = {
    "paper": YOLOPoseConfig,
    "small": lambda: YOLOPoseConfig(
        backbone="resnet18",
        backbone_norm="batch",
        d_model=128,
        n_heads=8,
        enc_layers=3,
        dec_layers=3,
        dim_feedforward=512,
        num_queries=10,
        image_size=(240, 320),
        head_hidden=128,
        rotest_hidden=256,
    ),
}


def get_config(name: str) -> YOLOPoseConfig:
    """Return a fresh copy of the preset ``"paper"`` or ``"small"``."""
    if name not in PRESETS:
        raise ValueError(f"unknown YOLOPose preset {name!r}; choose one of {sorted(PRESETS)}")
    return PRESETS[name]()
