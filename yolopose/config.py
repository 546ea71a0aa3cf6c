"""Typed configuration of YOLOPose: one design, three presets (``paper``, ``small``, ``cpu``).

Every number of the paper (Amini, Periyasamy, Behnke 2022, Method and Hyperparameters) is a
field here, and ``paper`` is exactly the paper. ``small`` shrinks sizes (and averages the SLoss
over 300 of its 1500 points per step); ``cpu`` adds the options that make training converge on
a 2-core CPU (frozen pretrained EfficientNet-Lite, stride-16 tokens, focal classification). No
preset drops a part of the paper's design. The class count and input size default to the YCB-V
catalogue's (:data:`DEFAULT_NUM_CLASSES`, :data:`DEFAULT_IMAGE_SIZE`).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path

from ycbv import CLASS_NAMES as YCBV_CLASS_NAMES

#: The YCB-V objects: the class count of every default (index ``num_classes`` is no-object).
DEFAULT_NUM_CLASSES = len(YCBV_CLASS_NAMES)
#: (H, W) of the network input by default: the 640 x 480 images of the YCB-V camera, the paper's input.
DEFAULT_IMAGE_SIZE: tuple[int, int] = (480, 640)


@dataclass
class LossConfig:
    """Loss and matcher weights (paper, Sec. Loss Function and Hyperparameters)."""

    # Hungarian matcher costs (DETR): class probability, bbox L1, bbox GIoU.
    cost_class: float = 1.0
    cost_bbox: float = 5.0
    cost_giou: float = 2.0
    # Classification: "softmax" = the paper's NLL over C + 1 classes (no-object weighted 0.4);
    # "focal" = sigmoid focal loss over C classes (Deformable DETR; alpha, gamma below; the
    # matcher then uses the focal class cost and the class head starts at prior probability 0.01).
    class_loss: str = "softmax"
    focal_alpha: float = 0.25
    focal_gamma: float = 2.0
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
    # SLoss query points: None = all n_model_points (the paper); k = an unbiased estimate from k
    # points x1 drawn per step, the min over all points x2 (yolopose.losses.criterion.rotation_loss).
    sloss_points: int | None = None
    # DETR-style auxiliary losses on every decoder layer.
    aux_loss: bool = True
    # Detection warm-up (0 = off, the paper): the keypoint, cross-ratio, rotation and translation
    # terms are off for the first pose_warmup_iters iterations, then ramp linearly to their full
    # weights over as many more; at full weight every term is the paper's.
    pose_warmup_iters: int = 0
    # The fraction of the pose terms' gradient that reaches the decoder through the keypoint and
    # translation heads: 1 (or true) = the paper, end to end; 0 (or false) = those heads read the
    # decoder output detached, so the pose terms train them and RotEst only and the decoder
    # learns from the detection terms; in between, the decoder sees that share of it.
    pose_grad_to_decoder: float = 1.0


@dataclass
class YOLOPoseConfig:
    """Model sizes. Defaults are the paper's (ResNet50, d=256, 6+6 layers, 8 heads, N=20)."""

    backbone: str = "resnet50"  # resnet18/34/50 or efficientnet_lite0/1/2 (yolopose.models.backbone_specs.BACKBONES)
    # "frozen": FrozenBatchNorm2d + frozen stem/layer1 (DETR; for ImageNet-pretrained weights).
    # "batch": trainable BatchNorm2d, everything trains (for training from scratch).
    backbone_norm: str = "frozen"
    # True: the whole backbone is fixed (frozen BN, no gradients), so its features depend on the
    # image alone and training may cache them (``yolopose train --cache-features``).
    freeze_backbone: bool = False
    # With freeze_backbone: the backbone's stages after the stride-16 level (ResNet layer4;
    # EfficientNet-Lite stages 6-7 and the head conv) train again, at the backbone's learning rate
    # (their BatchNorm statistics stay fixed); the rest stays fixed, so a feature cache holds the
    # stride-16 map and each step runs the stride-32 stages. An option past the paper's frozen-BN
    # ResNet for the cached-feature CPU recipe: it adapts the last ImageNet stages to the renders.
    train_c5_stages: bool = False
    # Backbone strides fed to the transformer: (32,) = the paper's C5; (16, 32) adds C4, and the
    # tokens are proj(C4) + 2x-upsampled proj(C5) on the stride-16 grid (4x the tokens).
    feature_strides: tuple[int, ...] = (32,)
    # With (16, 32): RT-DETR's efficient hybrid encoder. Self-attention runs within the stride-32
    # tokens only; the projected stride-16 map plus the upsampled encoder output is the memory
    # the decoder attends to (the encoder's cost stays that of the stride-32 grid).
    hybrid_encoder: bool = False
    d_model: int = 256
    n_heads: int = 8
    enc_layers: int = 6
    dec_layers: int = 6
    dim_feedforward: int = 2048
    dropout: float = 0.1
    num_queries: int = 20
    # True: the object queries are the num_queries memory tokens whose own class/box proposals are the
    # most confident, their proposal boxes the decoder's reference boxes (RT-DETR's query selection,
    # yolopose.models.query_selection; needs hybrid_encoder); False: learned queries (the paper).
    query_selection: bool = False
    num_classes: int = DEFAULT_NUM_CLASSES  # YCB-V objects; index num_classes is the no-object class
    num_keypoints: int = 32  # interpolated bounding box: 8 corners + 24 edge points
    # Where the keypoint head's output is placed: "image" = the paper, (x/W, y/H) = 0.5 + a;
    # "box" = (cx, cy) + (w, h) * a around the query's predicted box (yolopose.models.heads).
    keypoint_anchor: str = "image"
    # Where the translation head's projected centre (u/W, v/H) is placed: "image" = the paper, 0.5 + a;
    # "box" = (cx, cy) + (w, h) * a around the query's predicted box (detached), as keypoint_anchor="box"
    # does for the keypoints. The depth code is the paper's either way.
    translation_anchor: str = "image"
    # True: the translation head also reads an embedding of the query's predicted box and class
    # probabilities (detached), the apparent size and image position its depth follows from
    # (yolopose.models.heads). Not the paper's.
    translation_box_input: bool = False
    # True: the keypoint head also reads the decoder's memory pooled under the query's predicted
    # box (7 x 7 bilinear samples, yolopose.models.roi_features; needs hybrid_encoder). Not the paper's.
    keypoint_box_features: bool = False
    # (H, W) of the network input (the env's camera_size is (W, H)); stored under this name in checkpoints
    # and training states, and set with --set image_size=[H,W]
    image_size: tuple[int, int] = DEFAULT_IMAGE_SIZE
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
        for key in ("image_size", "feature_strides"):
            if key in data:
                data[key] = tuple(data[key])
        return cls(**data, loss=LossConfig(**loss))

    def validate(self) -> None:
        """Raise ``ValueError`` naming the field for values no part of the model accepts."""
        if self.feature_strides not in ((32,), (16, 32)):
            raise ValueError(f"feature_strides must be [32] or [16, 32], got {list(self.feature_strides)}")
        if self.loss.class_loss not in CLASS_LOSSES:
            raise ValueError(f"loss.class_loss must be one of {CLASS_LOSSES}, got {self.loss.class_loss!r}")
        if self.hybrid_encoder and self.feature_strides != (16, 32):
            raise ValueError("hybrid_encoder=true needs feature_strides=[16, 32] (it joins the stride-16 map)")
        if not 0.0 <= float(self.loss.pose_grad_to_decoder) <= 1.0:
            raise ValueError(f"loss.pose_grad_to_decoder must lie in [0, 1] (a gradient fraction), "
                             f"got {self.loss.pose_grad_to_decoder!r}")
        if self.loss.sloss_points is not None and not 1 <= self.loss.sloss_points <= self.loss.n_model_points:
            raise ValueError(f"loss.sloss_points must be null (all points) or in 1..n_model_points="
                             f"{self.loss.n_model_points}, got {self.loss.sloss_points!r}")
        for name in ("keypoint_anchor", "translation_anchor"):
            if getattr(self, name) not in KEYPOINT_ANCHORS:
                raise ValueError(f"{name} must be one of {KEYPOINT_ANCHORS}, got {getattr(self, name)!r}")
        if self.keypoint_box_features and not self.hybrid_encoder:
            raise ValueError("keypoint_box_features=true needs hybrid_encoder=true (it pools the stride-16 memory map)")
        if self.query_selection and not self.hybrid_encoder:
            raise ValueError("query_selection=true needs hybrid_encoder=true (it selects tokens of the stride-16 memory map)")
        if self.freeze_backbone and self.backbone_norm != "frozen":
            raise ValueError("freeze_backbone=true needs backbone_norm=frozen (fixed BatchNorm statistics)")
        if self.train_c5_stages and not self.freeze_backbone:
            raise ValueError("train_c5_stages=true needs freeze_backbone=true (it trains the stages after the "
                             "stride-16 level of a frozen backbone; without freeze_backbone every stage trains)")

    @property
    def num_logits(self) -> int:
        """Class logits per query: C + 1 (no-object last) for softmax, C for focal."""
        return self.num_classes + (self.loss.class_loss == "softmax")


CLASS_LOSSES = ("softmax", "focal")
KEYPOINT_ANCHORS = ("image", "box")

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
        # an unbiased SLoss from 300 of the 1500 points per step: 1/5 of its nearest-neighbour searches,
        # which take ~60 % of the criterion's time with all points (yolopose.losses.criterion.rotation_loss)
        loss=LossConfig(sloss_points=300),
    ),
    # This CPU (2 cores, bf16 AMX): a frozen ImageNet EfficientNet-Lite0 whose features are
    # computed once per image, C4 + C5 tokens through RT-DETR's hybrid encoder, a 3 + 3 layer
    # transformer without dropout (the dropout masks cost ~45 % of a CPU forward; RotEst keeps
    # its 0.5), focal classification (Deformable DETR's weights 2 / 2), a detection warm-up
    # (pose terms off for 700 iterations, then ramped in over 700) and pose terms that train the
    # pose heads and RotEst but not the decoder: reaching the decoder, they hold the class term at
    # chance from the start, and ramped in they undo its progress (docs/yolopose.md); and a
    # keypoint head that places the keypoints around the query's box and reads the memory under it
    # (the paper's head, trained this way, leaves the keypoints at the box centre).
    # The IBB keypoints, RotEst, the translation head and the Hungarian terms and weights are the paper's.
    "cpu": lambda: YOLOPoseConfig(
        backbone="efficientnet_lite0",
        freeze_backbone=True,
        feature_strides=(16, 32),
        hybrid_encoder=True,
        dropout=0.0,
        enc_layers=3,
        dec_layers=3,
        dim_feedforward=1024,
        image_size=(240, 320),
        keypoint_anchor="box",
        keypoint_box_features=True,
        loss=LossConfig(class_loss="focal", ce=2.0, cost_class=2.0, pose_warmup_iters=700, pose_grad_to_decoder=0.0),
    ),
}


def get_config(name: str) -> YOLOPoseConfig:
    """Return a fresh copy of the preset ``"paper"``, ``"small"`` or ``"cpu"``."""
    if name not in PRESETS:
        raise ValueError(f"unknown YOLOPose preset {name!r}; choose one of {sorted(PRESETS)}")
    return PRESETS[name]()


def load_config(name: str, overrides: list[str]) -> YOLOPoseConfig:
    """Preset name or JSON file, then ``KEY=VALUE`` overrides (values parsed as JSON, else kept as strings)."""
    if name in PRESETS:
        data = get_config(name).to_dict()
    elif Path(name).suffix == ".json" and Path(name).is_file():
        data = json.loads(Path(name).read_text())
    else:
        raise ValueError(f"config must be one of {sorted(PRESETS)} or an existing .json file, got {name!r}")
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise ValueError(f"override expects KEY=VALUE, got {item!r}")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        node, parts = data, key.split(".")
        for part in parts[:-1]:
            if not isinstance(node.get(part), dict):
                raise ValueError(f"override {item!r}: {part!r} is not a config section")
            node = node[part]
        if parts[-1] not in node:
            raise ValueError(f"override {item!r}: unknown config key {key!r}; known: {sorted(data)}")
        node[parts[-1]] = value
    return YOLOPoseConfig.from_dict(data)
