"""Data: the BOP reader and results writer, the training dataset with its augmentation, sampling
and targets, object models (points, meshes) and the backbone feature cache. The YCB-V catalogue
is the shared package :mod:`ycbv`.

Modules are imported on use (nothing here); :mod:`yolopose.data.bop` does not import torch.
"""
