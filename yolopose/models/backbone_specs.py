"""The backbones by name, with what distinguishes each variant; no torch.

The command line lists them (``yolopose convert-backbone --arch``) without loading the network
code; :mod:`yolopose.models.backbone` (ResNet) and :mod:`yolopose.models.efficientnet_lite` build
the trunks from them.
"""

from __future__ import annotations

# ResNet (torchvision's resnet18/34/50): name -> (block type, blocks per stage).
ARCHS: dict[str, tuple[str, tuple[int, int, int, int]]] = {
    "resnet18": ("basic", (2, 2, 2, 2)),
    "resnet34": ("basic", (3, 4, 6, 3)),
    "resnet50": ("bottleneck", (3, 4, 6, 3)),
}
# EfficientNet-Lite: name -> (width multiplier, depth multiplier) of the official builder.
VARIANTS = {"efficientnet_lite0": (1.0, 1.0), "efficientnet_lite1": (1.0, 1.1), "efficientnet_lite2": (1.1, 1.2)}
# Every value of YOLOPoseConfig.backbone.
BACKBONES = (*ARCHS, *VARIANTS)
