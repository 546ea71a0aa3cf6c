"""Torch-free geometry (numpy, scipy, OpenCV): IBB keypoints and their projection, pose metrics
(ADD, ADD-S, AUC) and EPnP from keypoints.

Nothing here imports torch, so the env side (an oracle ``obs_mode="pose"`` env) can use it.
"""
