"""Training losses: the Hungarian matcher and the set criterion (classification, box, keypoint,
cross-ratio, rotation and translation terms).

Modules are imported on use (nothing here).
"""
