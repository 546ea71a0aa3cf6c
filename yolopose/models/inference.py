"""Inference: uint8 camera images + intrinsics -> detections with 6D poses.

Images of any size are resized (aspect ratio not kept) to the network input
``config.image_size``. All network outputs are normalised image coordinates, which a resize
does not change, so boxes, keypoints and translations are decoded directly with the ORIGINAL
image size and camera matrix ``K``. The depth the network reads is the YCB-V camera's, scaled by
the image's focal length over that camera's (:func:`yolopose.pose_coding.focal_ratio`): a
wide-angle camera's objects look farther than they are, and ``K`` says by how much.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from yolopose.box_ops import box_cxcywh_to_xyxy
from yolopose.imaging import normalise, resize_batch
from yolopose.models.heads import class_probabilities
from yolopose.pose_coding import decode_translation
from yolopose.precision import autocast

#: Detection threshold of :func:`predict` (a class probability in [0, 1)) for a network without a
#: calibrated one; a checkpoint's calibrated value (``yolopose convert --score-threshold``) is
#: :attr:`yolopose.engine.checkpoint.Checkpoint.score_threshold`.
DEFAULT_SCORE_THRESHOLD = 0.5


@dataclass(frozen=True, eq=False)
class Detection:
    """One detected object; pixels are those of the original image, poses in the camera frame.

    Attributes:
        obj_id: 1-based object id (YCB-V obj_id order of the checkpoint's class list).
        name: class name from the checkpoint, or None for a model without class names.
        score: softmax probability of ``obj_id``, in (0, 1].
        bbox: (4,) x1, y1, x2, y2 in pixels.
        R: (3, 3) rotation model frame (bbox-centred) -> camera frame.
        t: (3,) translation of the model-frame origin in the camera frame, metres.
        keypoints: (32, 2) predicted IBB keypoints in pixels (x, y).
        query: index of the decoder query it came from (-1: unknown). One query gives one detection,
            except that ``predict(classes=...)`` may add a second one under another class.
    """

    obj_id: int
    name: str | None
    score: float
    bbox: np.ndarray
    R: np.ndarray
    t: np.ndarray
    keypoints: np.ndarray
    query: int = -1


def as_image_list(images: np.ndarray | Sequence[np.ndarray]) -> tuple[list[np.ndarray], bool]:
    """Validate ``images``: one (H, W, 3), a (B, H, W, 3) batch, or a list of (H, W, 3) uint8 RGB.

    Returns the list of images and whether a single image was given.
    """
    single = isinstance(images, np.ndarray) and images.ndim == 3
    if isinstance(images, np.ndarray):
        items = [images] if single else list(images) if images.ndim == 4 else None
        if items is None:
            raise ValueError(f"images must be (H, W, 3) or (B, H, W, 3), got an array of shape {images.shape}")
    elif isinstance(images, (list, tuple)) and images:
        items = list(images)
    else:
        raise ValueError(f"images must be a uint8 numpy array or a non-empty list of them, got {type(images).__name__}")
    for i, img in enumerate(items):
        if not isinstance(img, np.ndarray) or img.ndim != 3 or img.shape[2] != 3:
            raise ValueError(f"image {i} must be an (H, W, 3) RGB array, got {getattr(img, 'shape', type(img).__name__)}")
        if img.dtype != np.uint8:
            raise ValueError(f"image {i} must be uint8 (0..255), got {img.dtype}; convert with (img * 255).round().astype(np.uint8) if it is in [0, 1]")
        if min(img.shape[:2]) < 1:
            raise ValueError(f"image {i} is empty: shape {img.shape}")
    return items, single


def as_camera_list(K: np.ndarray | Sequence[np.ndarray], n: int) -> list[np.ndarray]:
    """Validate ``K``: one (3, 3) matrix for all ``n`` images, an (n, 3, 3) array or a list of n."""
    Ks = np.asarray(K, dtype=np.float64)
    if Ks.shape == (3, 3):
        Ks = np.repeat(Ks[None], n, axis=0)
    if Ks.shape != (n, 3, 3):
        raise ValueError(f"K must be (3, 3) or one (3, 3) per image ({n}, 3, 3), got shape {Ks.shape}")
    for i, k in enumerate(Ks):
        if not np.isfinite(k).all() or k[0, 0] <= 0 or k[1, 1] <= 0 or not np.allclose(k[2], [0, 0, 1]):
            raise ValueError(f"K[{i}] is not a pinhole camera matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0 (pixels): {k.tolist()}")
    return list(Ks)


def select(logits: torch.Tensor, score_threshold: float, class_loss: str = "softmax",
           classes: Sequence[int | None] | None = None) -> list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]]:
    """(B, N, num_logits) logits -> per image (query indices, class indices 0..C-1, scores) above the threshold.

    Score = probability of the best real class (:func:`yolopose.models.heads.class_probabilities`:
    softmax without the no-object class, or the focal model's sigmoid). ``classes``: per image a class
    index (or None) whose most probable query is kept too, labelled with that class and scored by its
    probability of it, when that exceeds the threshold and the query's best class is another one.
    """
    probs = class_probabilities(logits, class_loss)  # (B, N, C)
    scores, labels = probs.max(-1)  # (B, N)
    keep = scores > score_threshold
    out = [(k.nonzero()[:, 0], labels[b, k], scores[b, k]) for b, k in enumerate(keep)]
    for b, c in enumerate(classes or []):
        if c is None:
            continue
        q = int(probs[b, :, c].argmax())
        if probs[b, q, c] > score_threshold and labels[b, q] != c:
            idx, lab, sc = out[b]
            out[b] = (torch.cat([idx, idx.new_tensor([q])]), torch.cat([lab, lab.new_tensor([c])]),
                      torch.cat([sc, probs[b, q, c].reshape(1).to(sc.dtype)]))
    return out


@torch.inference_mode()
def predict(model, images: np.ndarray | Sequence[np.ndarray], K: np.ndarray | Sequence[np.ndarray],
            score_threshold: float = DEFAULT_SCORE_THRESHOLD, precision: str = "auto",
            classes: Sequence[int | None] | None = None) -> list[Detection] | list[list[Detection]]:
    """Run ``model`` on uint8 RGB images with original-image intrinsics ``K`` (pixels).

    Args:
        model: a YOLOPose (torch), or a compiled runtime of one such as
            :class:`yolopose.engine.openvino_runtime.OpenVINOYOLOPose` (its precision was fixed when
            it was compiled: ``precision`` must then be ``auto`` or that one).
        images: one (H, W, 3) uint8 RGB image, a (B, H, W, 3) batch, or a list of images of any sizes.
        K: (3, 3) camera matrix of the original images, or one per image ((B, 3, 3) or a list).
        score_threshold: keep detections whose class probability exceeds this, in [0, 1).
        precision: ``auto`` (bfloat16 autocast where the device runs it natively, see
            :mod:`yolopose.precision`), ``bf16`` or ``fp32``.
        classes: per image an obj_id known to be in it (or None): its most probable query is also
            returned as a detection of it (scored by its probability of that class, above the threshold)
            when that query's best class is another one, so one query may give two detections.

    Returns:
        For a single image, its list of :class:`Detection`; otherwise one list per image.
    """
    if not 0.0 <= score_threshold < 1.0:
        raise ValueError(f"score_threshold must be in [0, 1), got {score_threshold}")
    items, single = as_image_list(images)
    Ks = as_camera_list(K, len(items))
    if classes is not None and len(classes) != len(items):
        raise ValueError(f"classes needs one obj_id (or None) per image: {len(classes)} for {len(items)} images")
    out = network_outputs(model, resize_batch(items, model.config.image_size), precision)
    indices = None if classes is None else [None if c is None else int(c) - 1 for c in classes]
    selected = select(out["pred_logits"], score_threshold, model.config.loss.class_loss, indices)
    results = [
        _detections(out, b, idx, labels, scores, items[b].shape[:2], Ks[b], model.class_names)
        for b, (idx, labels, scores) in enumerate(selected)
    ]
    return results[0] if single else results


@torch.inference_mode()
def network_outputs(model, batch: np.ndarray, precision: str = "auto") -> dict[str, torch.Tensor]:
    """(B, h, w, 3) uint8 resized images -> the five final outputs as float32 CPU tensors, in eval mode.

    ``model``: a torch YOLOPose (the images normalised here, run under ``precision``'s autocast
    on its device) or a compiled runtime (``model.runtime``; it normalises inside its graph, and
    ``precision`` must be ``auto`` or the one it was compiled with).
    """
    if not isinstance(model, torch.nn.Module):
        if precision not in ("auto", model.precision):
            raise ValueError(f"this {model.runtime} model was compiled for {model.precision}; "
                             f"precision {precision!r} needs another compile (or pass precision='auto')")
        return model(batch)
    device = next(model.parameters()).device
    was_training = model.training
    model.eval()
    try:
        with autocast(precision, device):
            out = model(normalise(torch.from_numpy(batch).to(device)))  # uint8 to the device, normalised there
    finally:
        model.train(was_training)
    return {k: v.float().cpu() for k, v in out.items() if k != "aux_outputs"}


def _detections(out: dict, b: int, idx: torch.Tensor, labels: torch.Tensor, scores: torch.Tensor,
                image_hw: tuple[int, int], K: np.ndarray, class_names: tuple[str, ...] | None) -> list[Detection]:
    """Decode the kept queries ``idx`` of image ``b`` to pixels of the (H, W) original image and metres."""
    H, W = image_hw
    boxes = (box_cxcywh_to_xyxy(out["pred_boxes"][b, idx]) * torch.tensor([W, H, W, H])).numpy()  # (n, 4)
    kps = (out["pred_keypoints"][b, idx] * torch.tensor([W, H])).numpy()  # (n, K, 2)
    t = decode_translation(out["pred_translation"][b, idx].double(), torch.from_numpy(K), (H, W)).numpy()  # (n, 3)
    R = out["pred_rotation"][b, idx].double().numpy()  # (n, 3, 3)
    return [
        Detection(
            obj_id=int(c) + 1,
            name=class_names[int(c)] if class_names is not None else None,
            score=float(s),
            bbox=boxes[i],
            R=R[i],
            t=t[i],
            keypoints=kps[i],
            query=int(q),
        )
        for i, (q, c, s) in enumerate(zip(idx, labels, scores))
    ]
