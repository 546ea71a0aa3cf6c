"""The network's image input: resizing to the input size and ImageNet normalisation.

One definition shared by inference (:mod:`yolopose.models.inference`), the training data
(:mod:`yolopose.data.dataset`, :mod:`yolopose.data.feature_cache`), training, backbone
pretraining, the EfficientNet-Lite trunk (which maps the normalised input to its own
scaling) and the OpenVINO graph (which normalises inside the graph with the same constants).
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
import torch

#: Per-channel (R, G, B) mean and standard deviation of ImageNet on 0..1, float32: the input
#: statistics of the backbones' pretrained weights and so of the network's input.
IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)


def resize_batch(images: Sequence[np.ndarray], image_hw: tuple[int, int]) -> np.ndarray:
    """uint8 (H, W, 3) RGB images -> (B, h, w, 3) uint8, each resized to ``image_hw`` = (h, w).

    Shrinking uses area interpolation, enlarging bilinear.
    """
    h, w = image_hw
    batch = np.empty((len(images), h, w, 3), dtype=np.uint8)
    for i, img in enumerate(images):
        shrink = img.shape[0] > h or img.shape[1] > w
        batch[i] = img if img.shape[:2] == (h, w) else cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
    return batch


def normalise(batch: np.ndarray | torch.Tensor, memory_format: torch.memory_format = torch.contiguous_format) -> torch.Tensor:
    """(B, h, w, 3) uint8 RGB (an array, or a tensor on any device) -> (B, 3, h, w) float32, ImageNet-normalised.

    The network's input, computed where ``batch`` lives (training sends uint8 batches, 1/4 of the
    bytes, and normalises them there). ``torch.channels_last`` keeps the (h, w, 3) memory order
    without a copy (oneDNN's fast layout on CPU).
    """
    x = torch.as_tensor(batch)
    if x.dtype != torch.uint8 or x.ndim != 4 or x.shape[-1] != 3:
        raise ValueError(f"expected (B, h, w, 3) uint8 RGB images, got {tuple(x.shape)} {x.dtype}")
    scale = torch.as_tensor(1.0 / (255.0 * IMAGENET_STD), device=x.device).view(1, 3, 1, 1)
    offset = torch.as_tensor(-IMAGENET_MEAN / IMAGENET_STD, device=x.device).view(1, 3, 1, 1)
    # (x / 255 - mean) / std as one fused pass (within 5e-7 of the three-step form; 2x faster)
    return torch.addcmul(offset, x.permute(0, 3, 1, 2), scale).contiguous(memory_format=memory_format)


def preprocess(images: Sequence[np.ndarray], image_hw: tuple[int, int]) -> torch.Tensor:
    """uint8 (H, W, 3) RGB images -> (B, 3, h, w) float32, resized to ``image_hw`` = (h, w), ImageNet-normalised."""
    return normalise(resize_batch(images, image_hw))
