"""ResNet backbone (ResNet18/34/50) with torchvision's module and parameter names.

The layout (``conv1``, ``bn1``, ``layer1`` .. ``layer4``, blocks ``layerK.i.conv1`` ...,
``layerK.0.downsample.0/1``) is exactly torchvision's ``resnet18/34/50`` (v1.5: the stride of a
bottleneck sits on its 3x3 conv), without ``avgpool`` and ``fc``. A torchvision state dict
therefore loads as is (``fc.*`` is skipped). The output is the stride-32 ``layer4`` feature map
with 512 (ResNet18/34) or 2048 (ResNet50) channels.

Normalisation, chosen by ``YOLOPoseConfig.backbone_norm``:

* ``"frozen"`` (DETR, for ImageNet-pretrained weights): :class:`FrozenBatchNorm2d` with fixed
  statistics and affine parameters, and the stem (``conv1``) and ``layer1`` do not train.
* ``"batch"`` (training from scratch): ordinary ``nn.BatchNorm2d``; everything trains.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file
from torch import nn

from yolopose.models.backbone_specs import ARCHS, BACKBONES
from yolopose.models.efficientnet_lite import EfficientNetLite

NORMS = ("frozen", "batch")


class FrozenBatchNorm2d(nn.Module):
    """BatchNorm2d with fixed statistics and affine parameters (buffers, never trained).

    Buffers ``weight``, ``bias``, ``running_mean``, ``running_var`` match ``nn.BatchNorm2d``;
    a ``num_batches_tracked`` entry in a loaded state dict is ignored.
    """

    def __init__(self, n: int, eps: float = 1e-5):
        super().__init__()
        self.eps = eps
        self.register_buffer("weight", torch.ones(n))
        self.register_buffer("bias", torch.zeros(n))
        self.register_buffer("running_mean", torch.zeros(n))
        self.register_buffer("running_var", torch.ones(n))

    def _load_from_state_dict(self, state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys, error_msgs):
        state_dict.pop(prefix + "num_batches_tracked", None)
        super()._load_from_state_dict(state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys, error_msgs)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        scale = self.weight * (self.running_var + self.eps).rsqrt()  # (C,)
        shift = self.bias - self.running_mean * scale
        return x * scale[None, :, None, None] + shift[None, :, None, None]


def _conv(cin: int, cout: int, k: int, stride: int = 1) -> nn.Conv2d:
    return nn.Conv2d(cin, cout, k, stride=stride, padding=k // 2, bias=False)


class BasicBlock(nn.Module):
    """Two 3x3 convs with a residual (ResNet18/34)."""

    expansion = 1

    def __init__(self, cin: int, planes: int, stride: int, norm: type[nn.Module]):
        super().__init__()
        self.conv1, self.bn1 = _conv(cin, planes, 3, stride), norm(planes)
        self.conv2, self.bn2 = _conv(planes, planes, 3), norm(planes)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = _downsample(cin, planes * self.expansion, stride, norm)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        return self.relu(self.bn2(self.conv2(out)) + identity)


class Bottleneck(nn.Module):
    """1x1 reduce, 3x3 (carries the stride), 1x1 expand x4, with a residual (ResNet50)."""

    expansion = 4

    def __init__(self, cin: int, planes: int, stride: int, norm: type[nn.Module]):
        super().__init__()
        self.conv1, self.bn1 = _conv(cin, planes, 1), norm(planes)
        self.conv2, self.bn2 = _conv(planes, planes, 3, stride), norm(planes)
        self.conv3, self.bn3 = _conv(planes, planes * self.expansion, 1), norm(planes * self.expansion)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = _downsample(cin, planes * self.expansion, stride, norm)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        return self.relu(self.bn3(self.conv3(out)) + identity)


def _downsample(cin: int, cout: int, stride: int, norm: type[nn.Module]) -> nn.Sequential | None:
    if stride == 1 and cin == cout:
        return None
    return nn.Sequential(_conv(cin, cout, 1, stride), norm(cout))


class ResNet(nn.Module):
    """ResNet trunk: (B, 3, H, W) ImageNet-normalised images -> (B, C, ceil(H/32), ceil(W/32))."""

    def __init__(self, name: str = "resnet50", norm: str = "frozen"):
        super().__init__()
        if name not in ARCHS:
            raise ValueError(f"unknown backbone {name!r}; choose one of {sorted(ARCHS)}")
        if norm not in NORMS:
            raise ValueError(f"unknown backbone_norm {norm!r}; choose one of {NORMS}")
        kind, depths = ARCHS[name]
        block = BasicBlock if kind == "basic" else Bottleneck
        norm_layer = FrozenBatchNorm2d if norm == "frozen" else nn.BatchNorm2d
        self.name, self.norm = name, norm
        self.conv1 = nn.Conv2d(3, 64, 7, stride=2, padding=3, bias=False)
        self.bn1 = norm_layer(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, stride=2, padding=1)
        cin = 64
        for i, (planes, depth) in enumerate(zip((64, 128, 256, 512), depths)):
            blocks = []
            for j in range(depth):
                blocks.append(block(cin, planes, 2 if (j == 0 and i > 0) else 1, norm_layer))
                cin = planes * block.expansion
            setattr(self, f"layer{i + 1}", nn.Sequential(*blocks))
        self.num_channels = cin
        self.channels = (cin // 2, cin)  # layer3, layer4: strides 16, 32
        self._init_weights()
        if norm == "frozen":
            for module in (self.conv1, self.layer1):
                module.requires_grad_(False)

    def _init_weights(self) -> None:
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) -> (B, C, H/32, W/32), the stride-32 ``layer4`` map."""
        return self.forward_levels(x)[-1]

    def forward_levels(self, x: torch.Tensor) -> list[torch.Tensor]:
        """(B, 3, H, W) -> [``layer3`` (B, C/2, H/16, W/16), ``layer4`` (B, C, H/32, W/32)]."""
        c4 = self.c4_map(x)
        return [c4, self.c5_from_c4(c4)]

    trunk_levels = forward_levels  # the ResNet's maps are already compact

    def c4_map(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) -> the ``layer3`` map (B, C/2, H/16, W/16)."""
        # ReLU after the max-pool: the same values and gradients as torchvision's conv-bn-relu-pool (max
        # commutes with a monotone map), with the ReLU's two passes on 1/4 of the elements
        x = self.relu(self.maxpool(self.bn1(self.conv1(x))))  # (B, 64, H/4, W/4)
        return self.layer3(self.layer2(self.layer1(x)))

    def c5_from_c4(self, c4: torch.Tensor) -> torch.Tensor:
        """The ``layer3`` map -> the ``layer4`` map (B, C, H/32, W/32)."""
        return self.layer4(c4)

    def c5_modules(self) -> list[nn.Module]:
        """What runs after the stride-16 level: ``layer4``."""
        return [self.layer4]

    def neck(self, levels: list[torch.Tensor]) -> list[torch.Tensor]:
        """Identity (the EfficientNet-Lite trunk applies its head conv here)."""
        return levels

    def load_torchvision_state_dict(self, state_dict: dict[str, torch.Tensor], source: str = "state dict") -> None:
        """Load a torchvision ``resnet*`` state dict; ``fc.*`` is skipped, everything else must match.

        Raises ``ValueError`` naming ``source`` and the offending keys on any mismatch.
        """
        state = {k: v for k, v in state_dict.items() if not k.startswith("fc.")}
        if self.norm == "frozen":
            state = {k: v for k, v in state.items() if not k.endswith("num_batches_tracked")}
        own = self.state_dict()
        missing, unexpected = sorted(set(own) - set(state)), sorted(set(state) - set(own))
        wrong = [f"{k}: {tuple(state[k].shape)} != {tuple(own[k].shape)}" for k in own if k in state and state[k].shape != own[k].shape]
        if missing or unexpected or wrong:
            raise ValueError(
                f"{source} is not a torchvision {self.name} state dict: missing {missing[:5]} ({len(missing)}), "
                f"unexpected {unexpected[:5]} ({len(unexpected)}), shape mismatches {wrong[:5]} ({len(wrong)})"
            )
        self.load_state_dict(state)


def build_backbone(name: str, norm: str = "frozen", freeze: bool = False, train_c5: bool = False) -> nn.Module:
    """The trunk ``name`` (:data:`BACKBONES`) with ``norm`` ("frozen" or "batch") normalisation.

    Every trunk has ``forward(x)`` -> the stride-32 map, ``forward_levels(x)`` -> [stride 16,
    stride 32] maps, their compact form ``trunk_levels(x)`` completed by ``neck(levels)``, the
    split at the stride-16 level ``c4_map(x)`` / ``c5_from_c4(c4)`` / ``c5_modules()``, and
    ``channels`` (C4, C5). ``freeze`` fixes every parameter (needs "frozen"); ``train_c5`` (with
    ``freeze``) then lets the modules after the stride-16 level train again.
    """
    if name not in BACKBONES:
        raise ValueError(f"unknown backbone {name!r}; choose one of {list(BACKBONES)}")
    if norm not in NORMS:
        raise ValueError(f"unknown backbone_norm {norm!r}; choose one of {NORMS}")
    if freeze and norm != "frozen":
        raise ValueError("a frozen backbone needs backbone_norm='frozen' (fixed BatchNorm statistics)")
    if name in ARCHS:
        trunk = ResNet(name, norm)
    else:
        trunk = EfficientNetLite(name, FrozenBatchNorm2d if norm == "frozen" else nn.BatchNorm2d)
        trunk.norm = norm
    if train_c5 and not freeze:
        raise ValueError("train_c5 trains the stages after the stride-16 level of a frozen backbone; it needs freeze")
    if freeze:
        trunk.requires_grad_(False)
    if train_c5:
        for module in trunk.c5_modules():
            module.requires_grad_(True)
    return trunk


def read_weights_file(path: str | os.PathLike) -> dict[str, torch.Tensor]:
    """Read a state dict from a ``.safetensors`` file or a ``.pth``/``.pt`` file (tensors only, no unpickling of code).

    ``.pth`` files are read with ``torch.load(weights_only=True)``; a ``{"state_dict": ...}`` or
    ``{"model": ...}`` wrapper is unwrapped.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"backbone weights file {path} does not exist")
    if path.suffix == ".safetensors":
        try:
            return load_file(str(path))
        except SafetensorError as err:
            raise ValueError(f"backbone weights file {path} is not a valid safetensors file: {err}") from err
    if path.suffix not in (".pth", ".pt"):
        raise ValueError(f"backbone weights file {path} must end in .safetensors, .pth or .pt")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises several types for corrupt or code-carrying pickles
        raise ValueError(f"cannot read backbone weights {path} with torch.load(weights_only=True): {err}") from err
    for key in ("state_dict", "model"):
        if isinstance(data, dict) and isinstance(data.get(key), dict):
            data = data[key]
    if not isinstance(data, dict) or not all(isinstance(v, torch.Tensor) for v in data.values()):
        raise ValueError(f"backbone weights file {path} does not hold a state dict of tensors")
    return data


def load_backbone_weights(backbone: nn.Module, path: str | os.PathLike) -> None:
    """``--backbone-weights``: load a state dict from ``path`` into ``backbone``.

    A ResNet takes a torchvision ``resnet*`` state dict; an EfficientNet-Lite the file written
    by ``yolopose convert-backbone`` (its own parameter names, ``fc.*`` skipped).
    """
    state = read_weights_file(path)
    if isinstance(backbone, ResNet):
        backbone.load_torchvision_state_dict(state, source=str(path))
        return
    own = backbone.state_dict()
    state = {k: v for k, v in state.items()
             if not k.startswith("fc.") and (k in own or not k.endswith("num_batches_tracked"))}
    missing, unexpected = sorted(set(own) - set(state)), sorted(set(state) - set(own))
    wrong = [k for k in own if k in state and state[k].shape != own[k].shape]
    if missing or unexpected or wrong:
        raise ValueError(f"{path} does not hold {backbone.name} weights: missing {missing[:5]} ({len(missing)}), "
                         f"unexpected {unexpected[:5]} ({len(unexpected)}), shape mismatches {wrong[:5]}; "
                         f"write them with `yolopose convert-backbone --arch {backbone.name}`")
    backbone.load_state_dict(state)
