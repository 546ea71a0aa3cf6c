"""Read BOP-format datasets: our rendered sets and the real YCB-Video BOP release alike.

Layout (https://github.com/thodan/bop_toolkit/blob/master/docs/bop_datasets_format.md)::

    root/models/models_info.json                    (optional; see load_models_info)
    root/test_targets_bop19.json                    (optional test target list)
    root/<split>/<scene_id:06d>/scene_camera.json   per image: cam_K (3x3 row-major), depth_scale
                               /scene_gt.json       per image: [{cam_R_m2c, cam_t_m2c (mm), obj_id}]
                               /scene_gt_info.json  per image: [{bbox_obj, bbox_visib, visib_fract, ...}]
                               /rgb/<im_id:06d>.png|.jpg
                               /mask_visib/<im_id:06d>_<gt_index:06d>.png   (optional)

``split`` is any folder under ``root``: YCB-V has ``train_real``, ``train_synt`` and
``test`` (``train_pbr`` too). Intrinsics come from each image's ``cam_K``, so YCB-V's two
real cameras (``camera_uw.json`` and ``camera_cmu.json``, used by different scenes) and any
rendered camera are handled alike; the root ``camera*.json`` files are not needed.

Units and frames (what callers get)
-----------------------------------
* ``R`` (3, 3): model -> camera rotation (``cam_R_m2c``); the model frame is the BOP
  model's (bbox-centred for YCB-V).
* ``t`` (3,): model origin in the camera frame in **metres** (BOP stores millimetres).
* ``K`` (3, 3): pixels; boxes ``bbox_obj``/``bbox_visib`` are BOP's ``[x, y, w, h]`` in
  pixels (``[-1, -1, 0, 0]`` when not visible); ``visib_fract`` in [0, 1].
* Models info: lengths in metres (converted from mm), symmetry transforms' translation
  in metres.

Objects whose ``visib_fract`` is below ``visib_threshold`` (default 0.1, the YOLOPose /
BOP protocol) are dropped from a sample; images with no object left are kept (they are
valid negatives). Every file is parsed and checked when the dataset is opened, and a
malformed one raises :class:`BopFormatError` naming the file, image, object and field.

No simulator or torch imports here: numpy, json and OpenCV only.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import NoReturn

import cv2
import numpy as np
from PIL import Image

MM_TO_M = 1e-3
DEFAULT_VISIB_THRESHOLD = 0.1
BOP19_TARGETS = "test_targets_bop19.json"
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
_ROTATION_TOL = 1e-3  # max |R R^T - I| accepted for cam_R_m2c


class BopFormatError(ValueError):
    """A BOP file is missing, unreadable or malformed; the message names file and field."""


# (factor, imread flag) of the reduced JPEG decodes, largest reduction first
REDUCED_DECODES = ((8, cv2.IMREAD_REDUCED_COLOR_8), (4, cv2.IMREAD_REDUCED_COLOR_4), (2, cv2.IMREAD_REDUCED_COLOR_2))


@dataclass(frozen=True)
class ModelInfo:
    """One ``models_info.json`` record, in metres.

    Attributes:
        obj_id: BOP object id.
        diameter: largest vertex distance, metres.
        min_corner: (3,) bbox minimum in the model frame, metres.
        size: (3,) bbox extents, metres.
        symmetries_discrete: (K, 4, 4) model -> model transforms, translation in metres.
        symmetries_continuous: (axis (3,) unit vector, offset (3,) metres) pairs.
    """

    obj_id: int
    diameter: float
    min_corner: np.ndarray
    size: np.ndarray
    symmetries_discrete: np.ndarray
    symmetries_continuous: tuple[tuple[np.ndarray, np.ndarray], ...]

    @property
    def symmetric(self) -> bool:
        return len(self.symmetries_discrete) > 0 or len(self.symmetries_continuous) > 0


@dataclass(frozen=True)
class BopObject:
    """One annotated object instance of an image.

    Attributes:
        obj_id: BOP object id.
        gt_index: position in the image's ``scene_gt.json`` list (names its mask files).
        R: (3, 3) model -> camera rotation.
        t: (3,) translation, metres, camera frame.
        bbox_obj: (4,) int ``[x, y, w, h]`` pixels of the full projected silhouette.
        bbox_visib: (4,) int ``[x, y, w, h]`` pixels of the visible part.
        visib_fract: visible fraction of the silhouette, 0..1.
        px_count_visib: visible pixels, or None when the file does not say.
        mask_visib_path: ``mask_visib/<im_id>_<gt_index>.png`` if the file exists.
    """

    obj_id: int
    gt_index: int
    R: np.ndarray
    t: np.ndarray
    bbox_obj: np.ndarray
    bbox_visib: np.ndarray
    visib_fract: float
    px_count_visib: int | None
    mask_visib_path: Path | None


@dataclass(frozen=True)
class BopSample:
    """One image and its (visibility-filtered) annotations.

    Attributes:
        split, scene_id, im_id: where it comes from.
        image_path: the RGB file.
        K: (3, 3) intrinsics of this image, pixels.
        depth_scale: ``depth_scale`` of scene_camera.json (mm per depth unit) or None.
        objects: annotated instances that passed the filters.
    """

    split: str
    scene_id: int
    im_id: int
    image_path: Path
    K: np.ndarray
    depth_scale: float | None
    objects: tuple[BopObject, ...]

    @cached_property
    def image_hw(self) -> tuple[int, int]:
        """(H, W) of the RGB file in pixels, from its header (the pixels are not decoded)."""
        try:
            with Image.open(self.image_path) as im:
                width, height = im.size
        except (OSError, ValueError) as err:
            raise BopFormatError(f"{self.image_path}: cannot be read as an image ({err})") from err
        return height, width

    def load_image(self, at_least: tuple[int, int] | None = None) -> np.ndarray:
        """(H, W, 3) uint8 RGB, row 0 at the top (OpenCV convention, matching ``K``).

        ``at_least`` = (h, w), for callers that shrink the image to that size anyway: a JPEG is
        then decoded at 1/2, 1/4 or 1/8 of its size (libjpeg's scaled inverse DCT, as PIL's
        ``draft`` mode; 1.1 vs 2.4 ms for 640 x 480 at 1/2, measured) when that is still at least
        (h, w); at 1/2 it differs from an area resize of the full decode by 0.23 grey levels
        on average (measured on 40 rendered training images). The result is then smaller than
        ``image_hw``, which stays the file's size.
        """
        flag = cv2.IMREAD_COLOR
        if at_least is not None and self.image_path.suffix.lower() in (".jpg", ".jpeg"):
            H, W = self.image_hw
            flag = next((f for r, f in REDUCED_DECODES if H // r >= at_least[0] and W // r >= at_least[1]), flag)
        bgr = cv2.imread(str(self.image_path), flag)
        if bgr is None:
            raise BopFormatError(f"{self.image_path}: cannot be read as an image")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)

    def load_mask_visib(self, index: int) -> np.ndarray:
        """(H, W) bool visible mask of ``objects[index]``."""
        path = self.objects[index].mask_visib_path
        if path is None:
            raise BopFormatError(f"scene {self.scene_id} image {self.im_id}: no mask_visib file for object "
                                 f"gt index {self.objects[index].gt_index}")
        mask = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if mask is None:
            raise BopFormatError(f"{path}: cannot be read as an image")
        return mask > 127


def _read_json(path: Path):
    if not path.is_file():
        raise BopFormatError(f"{path}: file is missing")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise BopFormatError(f"{path}: invalid JSON ({err})") from err
    except (OSError, UnicodeDecodeError) as err:
        raise BopFormatError(f"{path}: cannot be read ({err})") from err


def _numbers(value, count: int, where: str, key: str) -> np.ndarray:
    """A list of ``count`` finite numbers as float64, or BopFormatError."""
    if not isinstance(value, list) or len(value) != count or not all(
        isinstance(v, (int, float)) and math.isfinite(v) for v in value
    ):
        raise BopFormatError(f"{where}: '{key}' must be a list of {count} finite numbers, got {value!r:.80}")
    return np.asarray(value, dtype=np.float64)


def _field(entry, key: str, where: str):
    if not isinstance(entry, dict):
        raise BopFormatError(f"{where}: expected an object with '{key}', got {entry!r:.80}")
    if key not in entry:
        raise BopFormatError(f"{where}: missing '{key}'")
    return entry[key]


def _int(value, where: str, key: str, minimum: int) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
        raise BopFormatError(f"{where}: '{key}' must be an integer >= {minimum}, got {value!r}")
    return value


def _int_keyed(data, path: Path, what: str = "image id") -> dict[int, object]:
    """Map a JSON object's decimal keys ("12") to ints; ``what`` names the keys in errors."""
    if not isinstance(data, dict):
        raise BopFormatError(f"{path}: expected an object keyed by {what}")
    out = {}
    for key, value in data.items():
        if not re.fullmatch(r"\d+", str(key)):
            raise BopFormatError(f"{path}: key {key!r} is not an {what}")
        out[int(key)] = value
    return out


def load_models_info(path: str | Path) -> dict[int, ModelInfo]:
    """Read ``models_info.json`` (mm) into :class:`ModelInfo` records in metres, keyed by obj_id."""
    path = Path(path)
    out = {}
    for key, entry in _int_keyed(_read_json(path), path, "obj_id").items():
        where = f"{path.name}: object {key}"
        diameter = float(_numbers([_field(entry, "diameter", where)], 1, where, "diameter")[0])
        lo = np.array([float(_numbers([_field(entry, f"min_{a}", where)], 1, where, f"min_{a}")[0]) for a in "xyz"])
        size = np.array([float(_numbers([_field(entry, f"size_{a}", where)], 1, where, f"size_{a}")[0]) for a in "xyz"])
        discrete = []
        for k, T in enumerate(entry.get("symmetries_discrete", [])):
            T = _numbers(T, 16, f"{where}, symmetries_discrete[{k}]", "transform").reshape(4, 4)
            T[:3, 3] *= MM_TO_M
            discrete.append(T)
        continuous = []
        for k, sym in enumerate(entry.get("symmetries_continuous", [])):
            w = f"{where}, symmetries_continuous[{k}]"
            axis = _numbers(_field(sym, "axis", w), 3, w, "axis")
            offset = _numbers(_field(sym, "offset", w), 3, w, "offset") * MM_TO_M
            if np.linalg.norm(axis) == 0:
                raise BopFormatError(f"{w}: 'axis' is the zero vector")
            continuous.append((axis / np.linalg.norm(axis), offset))
        out[key] = ModelInfo(key, diameter * MM_TO_M, lo * MM_TO_M, size * MM_TO_M,
                                  np.array(discrete).reshape(-1, 4, 4), tuple(continuous))
    return out


def load_target_images(path: str | Path) -> set[tuple[int, int]]:
    """(scene_id, im_id) pairs of a BOP target list (``test_targets_bop19.json``) or a YCB-Video
    ``keyframe.txt`` (lines ``SSSS/IIIIII``)."""
    path = Path(path)
    if path.suffix == ".json":
        data = _read_json(path)
        if not isinstance(data, list):
            raise BopFormatError(f"{path}: expected a list of targets")
        pairs = set()
        for k, entry in enumerate(data):
            where = f"{path.name}: target {k}"
            pairs.add((_int(_field(entry, "scene_id", where), where, "scene_id", 0),
                       _int(_field(entry, "im_id", where), where, "im_id", 0)))
        return pairs
    if not path.is_file():
        raise BopFormatError(f"{path}: file is missing")
    pairs = set()
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        match = re.fullmatch(r"\s*(\d+)/(\d+)\s*", line)
        if not match:
            raise BopFormatError(f"{path}: line {lineno}: expected 'SCENE/IMAGE' like '0048/000001', got {line!r}")
        pairs.add((int(match.group(1)), int(match.group(2))))
    return pairs


@dataclass
class _Scene:
    """Parsed, validated annotations of one scene folder, stored as arrays."""

    scene_id: int
    folder: Path
    im_ids: list[int]
    images: dict[int, Path]
    K: np.ndarray  # (M, 3, 3), row i for im_ids[i]
    depth_scale: list[float | None]
    start: np.ndarray  # (M + 1,) rows of image i are start[i]:start[i + 1]
    obj_id: np.ndarray  # (N,) int
    gt_index: np.ndarray  # (N,) int
    R: np.ndarray  # (N, 3, 3)
    t: np.ndarray  # (N, 3) metres
    bbox_obj: np.ndarray  # (N, 4) int
    bbox_visib: np.ndarray  # (N, 4) int
    visib_fract: np.ndarray  # (N,)
    px_count_visib: np.ndarray  # (N,) int, -1 = unknown
    has_masks: bool


def _check_camera(entry, where: str) -> None:
    """Full check of one scene_camera.json entry (raises BopFormatError)."""
    K = _numbers(_field(entry, "cam_K", where), 9, where, "cam_K").reshape(3, 3)
    if K[0, 0] <= 0 or K[1, 1] <= 0 or not np.allclose(K[2], [0, 0, 1]):
        raise BopFormatError(f"{where}: 'cam_K' is not an intrinsics matrix (fx, fy > 0, last row 0 0 1): "
                             f"{K.reshape(-1).tolist()}")
    if entry.get("depth_scale") is not None:
        _numbers([entry["depth_scale"]], 1, where, "depth_scale")


def _check_annotation(gt, info, gt_where: str, info_where: str) -> None:
    """Full check of one scene_gt.json / scene_gt_info.json pair (raises BopFormatError)."""
    R = _numbers(_field(gt, "cam_R_m2c", gt_where), 9, gt_where, "cam_R_m2c").reshape(3, 3)
    _numbers(_field(gt, "cam_t_m2c", gt_where), 3, gt_where, "cam_t_m2c")
    _int(_field(gt, "obj_id", gt_where), gt_where, "obj_id", 1)
    if np.abs(R @ R.T - np.eye(3)).max() > _ROTATION_TOL or np.linalg.det(R) < 0:
        raise BopFormatError(f"{gt_where}: 'cam_R_m2c' is not a rotation matrix")
    _numbers(_field(info, "bbox_obj", info_where), 4, info_where, "bbox_obj")
    _numbers(_field(info, "bbox_visib", info_where), 4, info_where, "bbox_visib")
    visib = float(_numbers([_field(info, "visib_fract", info_where)], 1, info_where, "visib_fract")[0])
    if not 0.0 <= visib <= 1.0:
        raise BopFormatError(f"{info_where}: 'visib_fract' must be in [0, 1], got {visib}")
    _int(info.get("px_count_visib", -1), info_where, "px_count_visib", -1)


def _as_array(rows: list, dtype, width: int | None) -> np.ndarray | None:
    """Rows as an array of the given width, or None when they do not form one."""
    expected = (len(rows),) if width is None else (len(rows), width)
    if not rows:
        return np.zeros(expected, dtype=dtype)
    try:
        arr = np.asarray(rows, dtype=dtype)
    except (ValueError, TypeError):
        return None
    return arr if arr.shape == expected else None


def _all_ints(values: list, minimum: int) -> np.ndarray | None:
    if not all(type(v) is int for v in values):
        return None
    arr = np.asarray(values, dtype=np.int64).reshape(-1)
    return arr if arr.size == 0 or arr.min() >= minimum else None


def _read_scene(folder: Path, visib_threshold: float, obj_ids: set[int] | None,
                wanted_images: set[int] | None) -> _Scene:
    """Parse one scene. Numbers are checked in bulk; when a check fails, every entry is checked
    one by one to name the first bad file, image, object and field."""
    cam_path, gt_path, info_path = (folder / f for f in ("scene_camera.json", "scene_gt.json", "scene_gt_info.json"))
    cams = _int_keyed(_read_json(cam_path), cam_path)
    gts = _int_keyed(_read_json(gt_path), gt_path)
    infos = _int_keyed(_read_json(info_path), info_path)
    rgb_dir = folder / "rgb"
    files = {p.stem: p for p in rgb_dir.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES} if rgb_dir.is_dir() else {}
    im_ids, images, counts = [], {}, []
    pairs: list[tuple[dict, dict]] = []
    for im_id in sorted(gts):
        if wanted_images is not None and im_id not in wanted_images:
            continue
        if im_id not in cams:
            raise BopFormatError(f"{cam_path}: image {im_id} (listed in scene_gt.json) has no entry")
        if im_id not in infos:
            raise BopFormatError(f"{info_path}: image {im_id} (listed in scene_gt.json) has no entry")
        image = files.get(f"{im_id:06d}")
        if image is None:
            raise BopFormatError(f"{rgb_dir}: no {im_id:06d}.png or .jpg for image {im_id} of scene_gt.json")
        gt_list, info_list = gts[im_id], infos[im_id]
        if not isinstance(gt_list, list):
            raise BopFormatError(f"{gt_path.name}: image {im_id}: expected a list of objects")
        if not isinstance(info_list, list) or len(info_list) != len(gt_list):
            n = len(info_list) if isinstance(info_list, list) else "no list of"
            raise BopFormatError(f"{info_path.name}: image {im_id} has {n} entries but scene_gt.json has "
                                 f"{len(gt_list)}")
        im_ids.append(im_id)
        images[im_id] = image
        counts.append(len(gt_list))
        pairs.extend(zip(gt_list, info_list))
    where = [(im_id, k) for im_id, n in zip(im_ids, counts) for k in range(n)]  # (N,) image, gt index

    def check_cameras() -> None:
        for im_id in im_ids:
            _check_camera(cams[im_id], f"{cam_path.name}: image {im_id}")

    def check_annotations() -> None:
        for (im_id, k), (gt, info) in zip(where, pairs):
            _check_annotation(gt, info, f"{gt_path.name}: image {im_id}, object {k}",
                              f"{info_path.name}: image {im_id}, object {k}")

    def fail(*checks) -> NoReturn:
        """A bulk check failed: find and report the first bad entry."""
        for check in checks:
            check()
        raise BopFormatError(f"{folder}: malformed scene files")

    try:
        K = _as_array([cams[i]["cam_K"] for i in im_ids], np.float64, 9)
        scales = [cams[i].get("depth_scale") for i in im_ids]
        scale_arr = _as_array([1.0 if v is None else v for v in scales], np.float64, None)
        gt_cols = [[gt[key] for gt, _ in pairs] for key in ("cam_R_m2c", "cam_t_m2c", "obj_id")]
        info_cols = [[info[key] for _, info in pairs] for key in ("bbox_obj", "bbox_visib", "visib_fract")]
        px_col = [info.get("px_count_visib", -1) for _, info in pairs]
    except (KeyError, TypeError, AttributeError):
        fail(check_cameras, check_annotations)
    if K is None or scale_arr is None or not np.isfinite(K).all() or not np.isfinite(scale_arr).all() \
            or (K[:, [0, 4]] <= 0).any() or not np.allclose(K[:, 6:], [0, 0, 1]):
        fail(check_cameras)
    R = _as_array(gt_cols[0], np.float64, 9)
    t = _as_array(gt_cols[1], np.float64, 3)
    obj = _all_ints(gt_cols[2], 1)
    bbox_obj = _as_array(info_cols[0], np.float64, 4)
    bbox_visib = _as_array(info_cols[1], np.float64, 4)
    visib = _as_array(info_cols[2], np.float64, None)
    px = _all_ints(px_col, -1)
    if any(a is None for a in (R, t, obj, bbox_obj, bbox_visib, visib, px)):
        fail(check_annotations)
    R = R.reshape(-1, 3, 3)
    orthogonal = np.abs(R @ R.transpose(0, 2, 1) - np.eye(3)).max(axis=(1, 2)) <= _ROTATION_TOL
    if not (np.isfinite(R).all() and np.isfinite(t).all() and np.isfinite(bbox_obj).all()
            and np.isfinite(bbox_visib).all() and orthogonal.all() and (np.linalg.det(R) >= 0).all()
            and ((visib >= 0) & (visib <= 1)).all()):
        fail(check_annotations)
    keep = visib >= visib_threshold
    if obj_ids is not None:
        keep &= np.isin(obj, sorted(obj_ids))
    image_of_row = np.repeat(np.arange(len(im_ids)), counts)
    start = np.concatenate([[0], np.cumsum(np.bincount(image_of_row[keep], minlength=len(im_ids)))])
    return _Scene(
        scene_id=int(folder.name), folder=folder, im_ids=im_ids, images=images,
        K=K.reshape(-1, 3, 3), depth_scale=[None if v is None else float(v) for v in scales], start=start,
        obj_id=obj[keep], gt_index=np.array([k for _, k in where], dtype=np.int64).reshape(-1)[keep],
        R=R[keep], t=t[keep] * MM_TO_M, bbox_obj=bbox_obj[keep].astype(np.int64),
        bbox_visib=bbox_visib[keep].astype(np.int64), visib_fract=visib[keep], px_count_visib=px[keep],
        has_masks=(folder / "mask_visib").is_dir(),
    )


def list_splits(root: str | Path) -> list[str]:
    """Split folders under a BOP dataset root (folders holding ``NNNNNN/scene_gt.json``)."""
    root = Path(root)
    return sorted(p.name for p in root.iterdir() if p.is_dir() and any(p.glob("[0-9]*/scene_gt.json")))


class BopDataset(Sequence[BopSample]):
    """The images of one split of a BOP dataset, with filtered annotations in metres.

    Args:
        root: dataset root (holds the split folders, ``models/``, target lists).
        split: split folder name, e.g. ``"train_real"``, ``"train_synt"``, ``"test"``.
        visib_threshold: objects with ``visib_fract`` below it are dropped (0 keeps all).
        obj_ids: keep only these objects (None = all).
        scene_ids: read only these scenes (None = all).
        targets: restrict to listed images: ``"bop19"`` (``root/test_targets_bop19.json``),
            or a path to a BOP target JSON or a YCB-Video ``keyframe.txt``; None = all images.

    Raises:
        BopFormatError: a file is missing or malformed (the message names file and field),
            or the target list names images the split does not have.
    """

    def __init__(self, root: str | Path, split: str = "test", visib_threshold: float = DEFAULT_VISIB_THRESHOLD,
                 obj_ids: Sequence[int] | None = None, scene_ids: Sequence[int] | None = None,
                 targets: str | Path | None = None) -> None:
        self.root = Path(root)
        self.split = split
        self.visib_threshold = float(visib_threshold)
        split_dir = self.root / split
        if not split_dir.is_dir():
            available = list_splits(self.root) if self.root.is_dir() else []
            raise BopFormatError(f"{split_dir}: split folder is missing; available splits under {self.root}: "
                                 f"{', '.join(available) or 'none'}")
        wanted = None
        if targets is not None:
            target_path = self.root / BOP19_TARGETS if str(targets) == "bop19" else Path(targets)
            wanted = load_target_images(target_path)
        folders = sorted(p for p in split_dir.iterdir() if p.is_dir() and re.fullmatch(r"\d+", p.name))
        if scene_ids is not None:
            folders = [p for p in folders if int(p.name) in set(scene_ids)]
        if not folders:
            raise BopFormatError(f"{split_dir}: no scene folders (NNNNNN/) found")
        keep = set(obj_ids) if obj_ids is not None else None
        self._scenes: list[_Scene] = []
        for folder in folders:
            images = None if wanted is None else {i for s, i in wanted if s == int(folder.name)}
            if images is not None and not images:
                continue
            self._scenes.append(_read_scene(folder, self.visib_threshold, keep, images))
        self._index = [(k, row) for k, scene in enumerate(self._scenes) for row in range(len(scene.im_ids))]
        if wanted is not None:
            have = {(scene.scene_id, im) for scene in self._scenes for im in scene.im_ids}
            read = {int(p.name) for p in folders}
            absent = sorted(p for p in wanted if p not in have and (scene_ids is None or p[0] in read))
            if absent:
                raise BopFormatError(f"{target_path}: {len(absent)} target images are not in {split_dir} "
                                     f"(first: scene {absent[0][0]}, image {absent[0][1]})")
        self._models_info: dict[int, ModelInfo] | None = None

    def __len__(self) -> int:
        return len(self._index)

    def __getitem__(self, index: int) -> BopSample:  # type: ignore[override]
        if not -len(self) <= index < len(self):
            raise IndexError(f"sample {index} out of range for {len(self)} samples")
        k, row = self._index[index]
        s = self._scenes[k]
        im_id = s.im_ids[row]
        objects = tuple(
            BopObject(
                obj_id=int(s.obj_id[r]), gt_index=int(s.gt_index[r]), R=s.R[r].copy(), t=s.t[r].copy(),
                bbox_obj=s.bbox_obj[r].copy(), bbox_visib=s.bbox_visib[r].copy(),
                visib_fract=float(s.visib_fract[r]),
                px_count_visib=int(s.px_count_visib[r]) if s.px_count_visib[r] >= 0 else None,
                mask_visib_path=self._mask_path(s, im_id, int(s.gt_index[r])),
            )
            for r in range(s.start[row], s.start[row + 1])
        )
        return BopSample(self.split, s.scene_id, im_id, s.images[im_id], s.K[row].copy(),
                         s.depth_scale[row], objects)

    def __iter__(self) -> Iterator[BopSample]:
        return (self[i] for i in range(len(self)))

    @staticmethod
    def _mask_path(scene: _Scene, im_id: int, gt_index: int) -> Path | None:
        if not scene.has_masks:
            return None
        path = scene.folder / "mask_visib" / f"{im_id:06d}_{gt_index:06d}.png"
        return path if path.is_file() else None

    @property
    def scene_ids(self) -> list[int]:
        return [s.scene_id for s in self._scenes]

    @property
    def obj_ids(self) -> list[int]:
        """Object ids with at least one kept instance."""
        return sorted({int(i) for s in self._scenes for i in s.obj_id})

    @property
    def num_objects(self) -> int:
        """Kept object instances over all images."""
        return sum(len(s.obj_id) for s in self._scenes)

    @property
    def models_info(self) -> dict[int, ModelInfo]:
        """``root/models/models_info.json`` in metres (read on first use)."""
        if self._models_info is None:
            self._models_info = load_models_info(self.root / "models" / "models_info.json")
        return self._models_info
