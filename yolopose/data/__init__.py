"""Data: the BOP reader and results writer, the YCB-Video catalogue, the training dataset with its
augmentation, sampling and targets, object models (points, meshes) and the backbone feature cache.

Modules are imported on use (nothing here): :mod:`yolopose.data.bop` and :mod:`yolopose.data.ycbv`
do not import torch.
"""
