"""A tiny BOP dataset for the yolopose training and evaluation tests, rendered by the environment.

``ycb-grasp render-dataset`` (:func:`ycb_grasp.tools.render_dataset.render_dataset`) writes a
``train`` split (8 images) and a ``test`` split (6 images) of three objects at 96 x 72 pixels
into the session's temporary folder; the first test module that asks renders it, later ones
reuse it (the renderer skips complete scenes).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from ycb_grasp.tools.render_dataset import RenderConfig, render_dataset

OBJ_IDS = (2, 5, 13)  # cracker box, mustard bottle, bowl (symmetric: exercises SLoss and ADD-S)
CAMERA_SIZE = (96, 72)  # (W, H) pixels
NETWORK_OVERRIDES = ["image_size=[72,96]"]  # the small preset at the camera's size
SPLITS = {"train": (8, 0), "test": (6, 1)}  # split -> (images, seed)


def tiny_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Root of the rendered dataset (``models/``, ``train/``, ``test/``)."""
    root = tmp_path_factory.getbasetemp() / "yolopose_tiny_bop"
    for split, (images, seed) in SPLITS.items():
        render_dataset(root, RenderConfig(images=images, seed=seed, split=split, objects=OBJ_IDS,
                                          camera_size=CAMERA_SIZE), progressbar=False)
    return root
