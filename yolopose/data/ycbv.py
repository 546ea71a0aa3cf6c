"""Facts of the YCB-Video object set used by training and evaluation.

The 21 classes in BOP obj_id order (index i is obj_id i + 1) and the five objects the paper
(Table 1, marked *) and PoseCNN treat as symmetric: evaluated with ADD-S inside ADD(-S) and
trained with SLoss. BOP's ``models_info.json`` lists symmetries for more YCB-V objects (e.g.
the cans); the paper's protocol uses these five.
"""

from __future__ import annotations

YCBV_CLASS_NAMES: tuple[str, ...] = (
    "002_master_chef_can", "003_cracker_box", "004_sugar_box", "005_tomato_soup_can", "006_mustard_bottle",
    "007_tuna_fish_can", "008_pudding_box", "009_gelatin_box", "010_potted_meat_can", "011_banana",
    "019_pitcher_base", "021_bleach_cleanser", "024_bowl", "025_mug", "035_power_drill", "036_wood_block",
    "037_scissors", "040_large_marker", "051_large_clamp", "052_extra_large_clamp", "061_foam_brick",
)
YCBV_SYMMETRIC_IDS: frozenset[int] = frozenset({13, 16, 19, 20, 21})  # bowl, wood_block, both clamps, foam_brick
