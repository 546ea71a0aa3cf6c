"""The YCB-Video object set: the one catalogue that the env (``ycb_grasp``) and the estimator
(``yolopose``) share, and the one way to name an object.

The 21 objects in BOP obj_id order (index i is obj_id i + 1) and the five the YOLOPose paper
(Table 1, marked *) and PoseCNN treat as symmetric: evaluated with ADD-S inside ADD(-S) and
trained with SLoss. BOP's ``models_info.json`` lists symmetries for more YCB-V objects (e.g. the
cans); the paper's protocol uses these five.

An object is named by (:func:`obj_id_of`):

* its BOP obj_id, an ``int`` 1..21 (``14``), or a string of one or two digits (``"14"``) where that
  is not also a YCB code;
* its YCB code, three digits (``"025"``);
* its full YCB name (``"025_mug"``) or short name (``"mug"``).

A bare number that is both an obj_id and a YCB code (``"11"``: obj_id 11 is 019_pitcher_base,
YCB code 011 is 011_banana) is refused as ambiguous, with both readings in the message.
"""

from __future__ import annotations

from numbers import Integral

CLASS_NAMES: tuple[str, ...] = (
    "002_master_chef_can", "003_cracker_box", "004_sugar_box", "005_tomato_soup_can", "006_mustard_bottle",
    "007_tuna_fish_can", "008_pudding_box", "009_gelatin_box", "010_potted_meat_can", "011_banana",
    "019_pitcher_base", "021_bleach_cleanser", "024_bowl", "025_mug", "035_power_drill", "036_wood_block",
    "037_scissors", "040_large_marker", "051_large_clamp", "052_extra_large_clamp", "061_foam_brick",
)
#: The YCB-Video camera (Xiang et al. 2018): fx, fy, cx, cy in pixels of its (W, H) = CAMERA_WH images.
CAMERA_INTRINSICS: tuple[float, float, float, float] = (1066.778, 1067.487, 312.9869, 241.3109)
CAMERA_WH: tuple[int, int] = (640, 480)
#: Number of object classes (obj_ids 1..NUM_CLASSES).
NUM_CLASSES: int = len(CLASS_NAMES)
#: obj_ids of the paper's symmetric objects: bowl, wood_block, both clamps, foam_brick.
SYMMETRIC_IDS: frozenset[int] = frozenset({13, 16, 19, 20, 21})

_BY_NAME = {name: i for i, name in enumerate(CLASS_NAMES, 1)}
_BY_SHORT = {name[4:]: i for i, name in enumerate(CLASS_NAMES, 1)}
_BY_CODE = {name[:3]: i for i, name in enumerate(CLASS_NAMES, 1)}


def _choices() -> str:
    return ", ".join(CLASS_NAMES)


def obj_id_of(key: int | str) -> int:
    """The obj_id (1..21) an object name, short name, YCB code or obj_id stands for.

    Raises:
        ValueError: unknown or ambiguous, with the accepted forms in the message.
    """
    if isinstance(key, bool):
        raise ValueError(f"unknown YCB-Video object {key!r}")
    if isinstance(key, Integral):  # Python and numpy integers
        if 1 <= int(key) <= NUM_CLASSES:
            return int(key)
        raise ValueError(f"obj_id {int(key)} is out of range: YCB-V obj_ids are 1..{NUM_CLASSES} "
                         f"({CLASS_NAMES[0]} .. {CLASS_NAMES[-1]})")
    if not isinstance(key, str):
        raise ValueError(f"a YCB-Video object is named by an int obj_id or a string, got {type(key).__name__}")
    text = key.strip()
    if text in _BY_NAME:
        return _BY_NAME[text]
    if text in _BY_SHORT:
        return _BY_SHORT[text]
    if text.isdigit():
        if len(text) == 3:
            if text in _BY_CODE:
                return _BY_CODE[text]
            raise ValueError(f"no YCB-Video object has YCB code {text!r}; the codes are "
                             f"{', '.join(sorted(_BY_CODE))}")
        as_id = int(text)
        code = f"{as_id:03d}"
        if code in _BY_CODE and 1 <= as_id <= NUM_CLASSES and _BY_CODE[code] != as_id:
            raise ValueError(f"{text!r} is ambiguous: obj_id {as_id} is {CLASS_NAMES[as_id - 1]}, YCB code {code} is "
                             f"{CLASS_NAMES[_BY_CODE[code] - 1]}; write the YCB code with three digits ({code!r}) "
                             f"or the name")
        if 1 <= as_id <= NUM_CLASSES:
            return as_id
        raise ValueError(f"{text!r} is neither an obj_id (1..{NUM_CLASSES}) nor a three-digit YCB code; "
                         f"objects: {_choices()}")
    raise ValueError(f"unknown YCB-Video object {key!r}; use a name ({_choices()}), a short name (e.g. 'mug'), "
                     f"a three-digit YCB code (e.g. '025') or an obj_id 1..{NUM_CLASSES}")


def name_of(key: int | str) -> str:
    """The full YCB name (e.g. ``"025_mug"``) of any accepted key (:func:`obj_id_of`)."""
    return CLASS_NAMES[obj_id_of(key) - 1]
