"""Render BOP-format pose-estimation data from YCBGrasp scenes (``ycb-grasp render-dataset``).

Layout written (BOP; lengths in millimetres, pixels (column, row) with row 0 at the top)::

    out/dataset_info.json                      {"splits": {split: settings, object set, camera, code}}
    out/models/obj_0000NN.ply, .png, models_info.json   (ycb_grasp.bop.models.write_bop_models)
    out/<split>/<scene_id:06d>/scene_camera.json   per image: cam_K, cam_R_w2c, cam_t_w2c (mm), depth_scale
                              /scene_gt.json       per image: [{cam_R_m2c, cam_t_m2c (mm), obj_id}]
                              /scene_gt_info.json  per image: [{bbox_obj, bbox_visib, px_count_*, visib_fract}]
                              /rgb/<im_id:06d>.png|.jpg
                              /mask/<im_id:06d>_<k:06d>.png, /mask_visib/...   (--masks; 0/255)
                              /depth/<im_id:06d>.png   (--depth; uint16, depth_mm = value * depth_scale)

``split`` defaults to ``train_synt``. Model frame = :mod:`ycb_grasp.sim.objects`' bbox-centred
frame (the frame of the written PLYs); world = table frame. ``scene_gt_info.json`` follows the
BOP toolkit (see :mod:`ycb_grasp.bop.gt_info`): masks come from MuJoCo's segmentation render
(visible: the scene; full: the object alone, ``env.segmentation(only=...)`` via
:func:`ycb_grasp.bop.views.silhouettes`).

Scenes and views
----------------
A scene folder is one settled layout: ``env.reset`` picks the object set and count from
``objects``/``num_objects``, drops them and lets them settle, and randomises the parts named in
``randomize`` (the env's domain randomisation: lighting, table look, camera 1 cm / 1 deg, the place-zone mark).
Image 0 of a scene is taken from the scene camera; images 1..M-1 (``images_per_scene`` = M)
from the camera orbited about its look-at point (:func:`ycb_grasp.bop.views.orbit_view`),
which is cheaper than settling a new layout. The default M = 1 gives every image its own
layout. ``images`` = N gives ceil(N / M) scenes; the last one holds the remainder.

``camera="wrist"`` renders the wrist (eye-in-hand) camera instead (:mod:`ycb_grasp.sim.wrist_camera`;
its K, ``camera_size``, is in ``scene_camera.json``): every image of a scene, image 0 included, puts
the hand at a seeded pre-grasp pose above a random object of the scene
(:func:`ycb_grasp.bop.views.wrist_view`: the TCP 0.22-0.36 m above the table, within 3 cm of the
object's centre, any yaw, the jaw 0.12-0.18 m open) without simulating, so the objects stay settled;
where that puts the camera within 5 cm of a taller neighbour, the hand rises until it is 10 cm away
(:func:`ycb_grasp.bop.views.place_hand_clear`).
The fingers are part of the image and occlude like any object (they lower ``visib_fract``). These are
the views of the scripted policy's second look, for training an estimator on them.

Seeds, shards, determinism
--------------------------
Scene ``s`` is reset with a seed derived from ``(seed, s)`` and its view ``k`` draws from
``(seed, s, k)`` (:class:`numpy.random.SeedSequence`), so a scene's content depends on
nothing else. ``shard = (I, N)`` renders the scenes with ``s % N == I``: separate processes
write disjoint scene folders into one ``out`` and together produce exactly the files of the
unsharded run; no merge step. The shards share ``models/`` and ``dataset_info.json``, which
are written once under an exclusive lock on ``out`` (``fcntl.flock``); a shard whose settings
differ from the recorded ones is refused, except more ``images`` (the split grows: the
recorded scenes stay, a partial last scene is rendered again with all its views). A shard run
with other code (``code`` in ``dataset_info.json``: versions and a hash of the sources) is
accepted when it reproduces the split: its first complete scene is re-rendered in a temporary
folder and must match the files on disk byte for byte. A scene folder is complete once its
``scene_gt_info.json`` exists (written last, atomically); a rerun skips complete scenes, so an
interrupted run resumes. JSON keys are sorted (image ids numerically) and image encoders are
deterministic, so the same settings and code give byte-identical files.
"""

from __future__ import annotations

import fcntl
import functools
import hashlib
import json
import math
import os
import re
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import mujoco
import numpy as np
from tqdm.auto import tqdm

from ycb_grasp import __version__
from ycb_grasp.bop import models as bop_models
from ycb_grasp.bop import views as scene_views
from ycb_grasp.sim import camera, scene
from ycb_grasp.bop.gt_info import gt_info_entry, off_image_silhouette, project_vertices
from ycb_grasp.env import YCBGraspEnv
from ycb_grasp.sim.objects import resolve_names, spec
from ycb_grasp.tasks.pick import MAX_OBJECTS
from ycb_grasp.tasks.scenarios import make_scenario
from ycb_grasp.sim.randomization import randomization_parts
from ycb_grasp.bop.views import orbit_view, silhouettes, wrist_view
from ycb_grasp.tools.backends import check_backend, map_workers
from ycb_grasp.choices import CAMERAS, RENDER_PRESETS

DEFAULT_SPLIT = "train_synt"
DEPTH_SCALE = 0.1  # mm per depth PNG unit (as YCB-V); 16 bits cover 0..6.55 m
JPEG_QUALITY = 95
PNG_COMPRESSION = 3  # zlib level of the RGB PNGs (masks use the same)
IMAGE_FORMATS = ("png", "jpg")
RENDER_QUALITIES = RENDER_PRESETS
#: Modules whose source decides what is rendered (hashed into dataset_info.json).
#: The sources that decide a rendered dataset's content (hashed into its ``code_version``): the env, its
#: simulation, tasks and controllers, the BOP helpers and this module, as paths inside the package.
_PACKAGE_ROOT = Path(__file__).resolve().parents[1]
_CODE_FILES = ("env.py", "observations.py", "sim", "control", "tasks", "bop", "tools/render_dataset.py")


@dataclass(frozen=True)
class RenderConfig:
    """What a dataset contains (every field is recorded in ``dataset_info.json``).

    Attributes:
        images: number of images N (>= 1).
        seed: base seed (any integer >= 0).
        split: split folder name.
        objects: object names the scenes draw from (names, short names or obj_ids are
            accepted and normalised to names; None = all 21).
        num_objects: objects per scene, inclusive (lo, hi) within 1..10 (None = env default,
            1..min(5, len(objects))).
        randomize: parts randomised per scene, subset of ``lighting``, ``table``, ``camera``, ``place_zone``.
        camera_size: (W, H) in pixels; K is the YCB-V K scaled to it.
        image_format: ``png`` or ``jpg`` (quality 95) for ``rgb/``.
        masks: write ``mask/`` and ``mask_visib/``.
        depth: write ``depth/``.
        images_per_scene: views M per settled layout (see the module docstring).
        render_quality: ``fast`` (no shadows, no MSAA) or ``realistic``.
        scenario: a scenario of :mod:`ycb_grasp.tasks.scenarios` whose scenes to render (``clutter``:
            piles of 6-10 objects; ``shift``: moved camera, out-of-range lights and corrupted images,
            docs/scenarios.md); ``num_objects`` overrides its count.
        camera: ``scene`` (the fixed camera, orbited for views after the first) or ``wrist`` (the
            wrist camera at pre-grasp poses, see the module docstring).
    """

    images: int
    seed: int = 0
    split: str = DEFAULT_SPLIT
    objects: tuple[str, ...] | None = None
    num_objects: tuple[int, int] | None = None
    randomize: frozenset[str] = field(default_factory=frozenset)
    camera_size: tuple[int, int] = camera.YCBV_WH
    image_format: str = "png"
    masks: bool = False
    depth: bool = False
    images_per_scene: int = 1
    render_quality: str = "fast"
    scenario: str = "pick"
    camera: str = "scene"

    def __post_init__(self) -> None:
        def check(ok: bool, message: str) -> None:
            if not ok:
                raise ValueError(message)

        check(_is_int(self.images) and self.images >= 1, f"images must be an integer >= 1, got {self.images!r}")
        check(_is_int(self.seed) and self.seed >= 0, f"seed must be an integer >= 0, got {self.seed!r}")
        check(_is_int(self.images_per_scene) and self.images_per_scene >= 1,
              f"images_per_scene must be an integer >= 1, got {self.images_per_scene!r}")
        check(isinstance(self.split, str) and re.fullmatch(r"[A-Za-z0-9_\-]+", self.split) is not None,
              f"split must be a folder name of letters, digits, '_' or '-', got {self.split!r}")
        check(self.image_format in IMAGE_FORMATS, f"image_format must be one of {IMAGE_FORMATS}, got {self.image_format!r}")
        check(self.render_quality in RENDER_QUALITIES,
              f"render_quality must be one of {RENDER_QUALITIES}, got {self.render_quality!r}")
        check(self.camera in CAMERAS, f"camera must be one of {CAMERAS} (scene: the fixed camera; wrist: the "
                                      f"wrist camera at pre-grasp poses), got {self.camera!r}")
        names = tuple(resolve_names(list(self.objects) if self.objects is not None else None))
        check(len(set(names)) == len(names), f"objects names an object twice: {list(names)}")
        object.__setattr__(self, "objects", tuple(sorted(names, key=lambda n: spec(n).obj_id)))
        if self.num_objects is not None:
            lo, hi = self.num_objects
            check(_is_int(lo) and _is_int(hi) and 1 <= lo <= hi <= min(MAX_OBJECTS, len(names)),
                  f"num_objects must be (lo, hi) with 1 <= lo <= hi <= {min(MAX_OBJECTS, len(names))} "
                  f"(at most {MAX_OBJECTS} and the number of objects), got {self.num_objects!r}")
            object.__setattr__(self, "num_objects", (int(lo), int(hi)))
        object.__setattr__(self, "randomize", randomization_parts(self.randomize))
        make_scenario(self.scenario)  # unknown names raise, listing the installed ones
        object.__setattr__(self, "camera_size", camera.validate_wh(self.camera_size))

    @property
    def scene_sizes(self) -> list[int]:
        """Images of each scene folder, in scene id order."""
        n, m = self.images, self.images_per_scene
        return [min(m, n - s * m) for s in range(math.ceil(n / m))]

    @property
    def obj_ids(self) -> list[int]:
        return [spec(n).obj_id for n in self.objects]

    def settings(self) -> dict:
        """The fields as JSON values."""
        return {"images": self.images, "seed": self.seed, "split": self.split,
                "objects": [{"obj_id": spec(n).obj_id, "name": n} for n in self.objects],
                "num_objects": list(self.num_objects) if self.num_objects is not None else None,
                "randomize": sorted(self.randomize), "camera_size": list(self.camera_size),
                "image_format": self.image_format, "masks": self.masks, "depth": self.depth,
                "images_per_scene": self.images_per_scene, "render_quality": self.render_quality,
                **({} if self.scenario == "pick" else {"scenario": self.scenario}),
                **({} if self.camera == "scene" else {"camera": self.camera})}


def _is_int(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def parse_shard(text: str) -> tuple[int, int]:
    """``"I/N"`` -> (I, N) with 0 <= I < N.

    Raises:
        ValueError: for anything else, saying the expected form.
    """
    match = re.fullmatch(r"\s*(\d+)\s*/\s*(\d+)\s*", str(text))
    if not match or not int(match.group(1)) < int(match.group(2)):
        raise ValueError(f"shard must be 'I/N' with 0 <= I < N (e.g. 0/4 ... 3/4), got {text!r}")
    return int(match.group(1)), int(match.group(2))


def scene_seed(seed: int, scene_id: int) -> int:
    """The ``env.reset`` seed of scene ``scene_id`` (64-bit, from ``SeedSequence(seed, (scene_id,))``)."""
    return int(np.random.SeedSequence(seed, spawn_key=(scene_id,)).generate_state(1, np.uint64)[0])


def view_rng(seed: int, scene_id: int, im_id: int) -> np.random.Generator:
    """Random generator of view ``im_id`` of scene ``scene_id``."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(scene_id, im_id)))


@functools.cache
def code_version() -> dict:
    """Versions and a hash of the sources and scene files that decide the rendered content."""
    digest = hashlib.sha256()
    sources = sorted(f for name in _CODE_FILES for f in ((_PACKAGE_ROOT / name).rglob("*.py")
                                                         if (_PACKAGE_ROOT / name).is_dir() else [_PACKAGE_ROOT / name]))
    for path in sources:
        digest.update(path.relative_to(_PACKAGE_ROOT).as_posix().encode() + b"\0" + path.read_bytes())
    for path in sorted(scene.ASSETS.glob("*.xml")):
        digest.update(path.name.encode() + b"\0" + path.read_bytes())
    return {"ycb_grasp": __version__, "mujoco": mujoco.__version__, "numpy": np.__version__,
            "opencv": cv2.__version__, "sources_sha256": digest.hexdigest()}


@dataclass
class RenderReport:
    """What one :func:`render_dataset` call did."""

    split_dir: Path
    shard: tuple[int, int]
    images_rendered: int
    images_skipped: int
    scenes_rendered: int
    seconds: float  # rendering loop, wall clock
    setup_seconds: float  # env build, models/ and dataset_info.json

    @property
    def images_per_s(self) -> float:
        return self.images_rendered / self.seconds if self.seconds > 0 else 0.0

    def summary(self) -> str:
        i, n = self.shard
        skipped = f", {self.images_skipped} already there" if self.images_skipped else ""
        return (f"shard {i}/{n}: rendered {self.images_rendered} images in {self.scenes_rendered} scene(s) "
                f"to {self.split_dir}{skipped} in {self.seconds:.1f} s: {self.images_per_s:.2f} images/s "
                f"(setup {self.setup_seconds:.1f} s)")


# ---------------------------------------------------------------------------------------------- files
def _sorted_json(value):
    """Dict keys sorted recursively; keys that are all digits sort as numbers."""
    if isinstance(value, dict):
        keys = sorted(value, key=lambda k: (0, int(k), "") if str(k).isdigit() else (1, 0, str(k)))
        return {str(k): _sorted_json(value[k]) for k in keys}
    if isinstance(value, (list, tuple)):
        return [_sorted_json(v) for v in value]
    return value


_NUMBER_LIST = re.compile(r"\[\s*(-?[0-9][-+0-9.eE]*(?:,\s*-?[0-9][-+0-9.eE]*)*)\s*\]")


def _dumps(value) -> str:
    """JSON with sorted keys, indented, lists of numbers on one line."""
    text = json.dumps(_sorted_json(value), indent=2)
    return _NUMBER_LIST.sub(lambda m: "[" + ", ".join(p.strip() for p in m.group(1).split(",")) + "]", text) + "\n"


def _write_json(path: Path, value) -> None:
    """Write :func:`_dumps` of ``value`` atomically (temporary file, then rename)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(_dumps(value))
    os.replace(tmp, path)


def _write_image(path: Path, image: np.ndarray) -> None:
    """Write an RGB (H, W, 3) uint8 or single-channel image with deterministic encoder settings."""
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    params = [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY] if path.suffix == ".jpg" else \
        [cv2.IMWRITE_PNG_COMPRESSION, PNG_COMPRESSION]
    if not cv2.imwrite(str(path), image, params):
        raise OSError(f"{path}: could not write the image")


class _DirectoryLock:
    """Exclusive ``flock`` on a directory (no lock file), held inside a ``with`` block."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __enter__(self) -> "_DirectoryLock":
        self._fd = os.open(self.path, os.O_RDONLY)
        fcntl.flock(self._fd, fcntl.LOCK_EX)
        return self

    def __exit__(self, *exc) -> None:
        fcntl.flock(self._fd, fcntl.LOCK_UN)
        os.close(self._fd)


def _models_complete(folder: Path, obj_ids: list[int]) -> bool:
    info = folder / "models_info.json"
    if not info.is_file():
        return False
    listed = json.loads(info.read_text())
    return all(str(i) in listed and (folder / f"obj_{i:06d}.ply").is_file() for i in obj_ids)


def _prepare_root(out: Path, entry: dict, obj_ids: list[int], models_root, progressbar: bool) -> dict | None:
    """Create ``out``, check/record the split's settings in dataset_info.json, write models/ once.

    Returns:
        The ``code`` recorded for the split when it differs from ``entry``'s (every other
        setting is equal), else None (same code, or a new split).
    """
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file; give a folder for the dataset")
    out.mkdir(parents=True, exist_ok=True)
    entry = json.loads(json.dumps(_sorted_json(entry)))  # as it reads back from the file
    info_path = out / "dataset_info.json"
    with _DirectoryLock(out):
        if info_path.is_file():
            info = json.loads(info_path.read_text())
        elif any(out.iterdir()):
            raise ValueError(f"--out {out} is not empty and holds no dataset_info.json (not written by "
                             "render-dataset); use an empty or new folder")
        else:
            info = {"splits": {}}
        recorded = info["splits"].get(entry["split"])
        grows = recorded is not None and _grows(recorded, entry)
        free = {"code", *GROWING_KEYS} if grows else {"code"}
        diff = [] if recorded is None else \
            sorted(k for k in set(recorded) | set(entry) if k not in free and recorded.get(k) != entry.get(k))
        if diff:
            raise ValueError(f"{info_path} records split {entry['split']!r} with other settings (different: "
                             f"{', '.join(diff)}); render with the same settings to resume or add shards, grow it "
                             "with more --images, or use another --out or --split")
        if not _models_complete(out / "models", obj_ids):
            bop_models.write_bop_models(out, obj_ids, root=models_root, progressbar=progressbar)
        if grows:  # a grown split keeps the code of its first scenes: other code is checked against them
            _reopen_partial_scene(out / entry["split"], recorded)
            info["splits"][entry["split"]] = {**entry, "code": recorded["code"]}
            _write_json(info_path, info)
        elif recorded is None:
            info["splits"][entry["split"]] = entry
            _write_json(info_path, info)
    return None if recorded is None or recorded["code"] == entry["code"] else recorded["code"]


#: The settings a split may grow in: more images of the same scenes' kind, the recorded scenes kept.
GROWING_KEYS = ("images", "scenes")


def _grows(recorded: dict, entry: dict) -> bool:
    """Whether ``entry`` asks for more images of ``recorded``'s split, every other setting equal.

    A scene's content depends only on ``(seed, scene)`` and its view ``k`` on ``(seed, scene, k)``, so
    the larger split's first scenes are the recorded ones; only a partial last scene gains views.
    """
    return entry["images"] > recorded["images"] and entry["images_per_scene"] == recorded["images_per_scene"]


def _reopen_partial_scene(split_dir: Path, recorded: dict) -> None:
    """Mark the recorded split's last scene incomplete when it holds fewer than ``images_per_scene``
    views, so that the grown split renders it again with all of them (its first views come out the same)."""
    if recorded["images"] % recorded["images_per_scene"]:
        (split_dir / f"{recorded['scenes'] - 1:06d}" / "scene_gt_info.json").unlink(missing_ok=True)


def _check_reproduces(renderer: "SceneRenderer", split_dir: Path, recorded_code: dict) -> None:
    """Require the current code to render the split's first complete scene byte-identically.

    Raises:
        ValueError: a file differs, naming the scene, the files and both code versions.
    """
    done = sorted(p.parent for p in split_dir.glob("*/scene_gt_info.json"))
    if not done:
        return
    folder = done[0]
    scene_id = int(folder.name)
    with tempfile.TemporaryDirectory(prefix=".reproduce-", dir=split_dir.parent) as tmp:
        fresh = Path(tmp) / folder.name
        for _ in renderer.render_scene(fresh, scene_id, renderer.config.scene_sizes[scene_id]):
            pass
        old, new = _files(folder), _files(fresh)
    differ = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
    if differ:
        raise ValueError(f"{split_dir} was started by other code ({recorded_code}) and this code renders its scene "
                         f"{scene_id} differently ({', '.join(differ[:4])}{' ...' if len(differ) > 4 else ''}); "
                         "finish it with the code that started it, or render into another --out or --split")


def _files(folder: Path) -> dict[str, bytes]:
    """Relative path -> bytes of the files under ``folder``."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


# ---------------------------------------------------------------------------------------------- rendering
class SceneRenderer:
    """Builds one env for a :class:`RenderConfig` and renders scene folders with it."""

    def __init__(self, config: RenderConfig, models_root: str | os.PathLike | None = None) -> None:
        self.config = config
        self.wrist = config.camera == "wrist"
        self.env = YCBGraspEnv(objects=list(config.objects), num_objects=config.num_objects,
                               camera_size=config.camera_size, render_settings=config.render_quality,
                               domain_randomization=config.randomize, models_root=models_root,
                               scenario=config.scenario, **({"wrist_camera": True} if self.wrist else {}))

    def close(self) -> None:
        self.env.close()

    def render_folder(self, folder: str, scene_id: int, n_images: int) -> int:
        """Render one scene into ``folder``; the number of images (the scene's files are written
        atomically, the last one last)."""
        return sum(1 for _ in self.render_scene(Path(folder), scene_id, n_images))

    def dataset_entry(self) -> dict:
        """The split's record for ``dataset_info.json``."""
        c = self.config
        meshes = {m.obj_id: m.sha256 for m in self.env.object_models}
        settings = c.settings()
        for obj in settings["objects"]:
            obj["mesh_sha256"] = meshes[obj["obj_id"]]
        views = {"azimuth_deg": scene_views.VIEW_AZIMUTH_DEG, "elevation_deg": scene_views.VIEW_ELEVATION_DEG,
                 "distance_fraction": scene_views.VIEW_DISTANCE}
        if self.wrist:
            cam_info = {"K": self.env.K_wrist.reshape(-1).tolist(), "wrist_views": {
                "tcp_height_m": list(scene_views.WRIST_HEIGHT), "offset_m": scene_views.WRIST_OFFSET,
                "opening_m": list(scene_views.WRIST_OPENING), "clearance_m": scene_views.WRIST_CLEARANCE}}
        else:
            cam_info = {"K": self.env.K.reshape(-1).tolist(),
                        "T_world_cam_nominal": self.env.nominal_T_world_cam.reshape(-1).tolist(),
                        "extra_views": views}
        return {**settings, "scenes": len(c.scene_sizes), "depth_scale": DEPTH_SCALE, "camera": cam_info,
                "code": code_version()}

    def render_scene(self, folder: Path, scene_id: int, n_images: int) -> Iterator[int]:
        """Render and write scene ``scene_id`` (``n_images`` views) into ``folder``; yields after each image."""
        c, env = self.config, self.env
        env.reset(seed=scene_seed(c.seed, scene_id))
        base = env.T_world_cam.copy()
        subdirs = ["rgb"] + (["mask", "mask_visib"] if c.masks else []) + (["depth"] if c.depth else [])
        for sub in subdirs:
            (folder / sub).mkdir(parents=True, exist_ok=True)
        cams, gts, infos = {}, {}, {}
        for im_id in range(n_images):
            if self.wrist:
                scene_views.place_hand_clear(env, *wrist_view(env, view_rng(c.seed, scene_id, im_id)))
            elif im_id > 0:
                env.set_camera_pose(orbit_view(base, view_rng(c.seed, scene_id, im_id), env.table_height))
            cams[im_id], gts[im_id], infos[im_id] = self._render_image(folder, im_id)
            yield im_id
        _write_json(folder / "scene_camera.json", cams)
        _write_json(folder / "scene_gt.json", gts)
        _write_json(folder / "scene_gt_info.json", infos)  # last: marks the scene complete

    def _render_image(self, folder: Path, im_id: int) -> tuple[dict, list[dict], list[dict]]:
        c, env = self.config, self.env
        which = "wrist" if self.wrist else "fixed"
        T_cam_world = camera.invert(env.T_world_wrist) if self.wrist else env.T_cam_world
        K = env.K_wrist if self.wrist else env.K
        _write_image(folder / "rgb" / f"{im_id:06d}.{c.image_format}",
                     env.render_wrist() if self.wrist else env.render_camera())
        seg = env.segmentation(camera=which)  # (H, W) obj_id, 0 = none
        models = [env.object_models[i] for i in env.active]
        poses = [T_cam_world @ env.object_pose_world(i) for i in env.active]  # (4, 4) model -> camera, metres
        uvs = [project_vertices(m.vertices @ T[:3, :3].T + T[:3, 3], K) for m, T in zip(models, poses)]
        boxes = np.array([np.concatenate([uv.min(axis=0), uv.max(axis=0)]) for uv in uvs]).reshape(-1, 4)
        fulls = silhouettes(env, list(env.active), boxes, which)
        gt_list, info_list = [], []
        for k, (model, T, uv, full) in enumerate(zip(models, poses, uvs, fulls)):
            visible = seg == model.obj_id
            gt_list.append({"cam_R_m2c": T[:3, :3].reshape(-1).tolist(), "cam_t_m2c": (T[:3, 3] * 1000.0).tolist(),
                            "obj_id": int(model.obj_id)})
            info_list.append(gt_info_entry(full, visible, off_image_silhouette(uv, model.faces, c.camera_size)))
            if c.masks:
                _write_image(folder / "mask" / f"{im_id:06d}_{k:06d}.png", full.astype(np.uint8) * 255)
                _write_image(folder / "mask_visib" / f"{im_id:06d}_{k:06d}.png", visible.astype(np.uint8) * 255)
        if c.depth:
            units = np.round(env.render_depth(which) * (1000.0 / DEPTH_SCALE))  # (H, W) depth_scale units
            units[units > np.iinfo(np.uint16).max] = 0  # farther than 6.55 m: no depth, as BOP
            _write_image(folder / "depth" / f"{im_id:06d}.png", units.astype(np.uint16))
        cam_entry = {"cam_K": K.reshape(-1).tolist(), "cam_R_w2c": T_cam_world[:3, :3].reshape(-1).tolist(),
                     "cam_t_w2c": (T_cam_world[:3, 3] * 1000.0).tolist(), "depth_scale": DEPTH_SCALE}
        return cam_entry, gt_list, info_list


def scene_worker(config: RenderConfig, models_root: str | None, threads: int | None = None) -> SceneRenderer:
    """A backend worker (:func:`ycb_grasp.tools.backends.map_workers`): one renderer, built once."""
    return SceneRenderer(config, models_root)


def render_dataset(out: str | os.PathLike, config: RenderConfig, shard: tuple[int, int] = (0, 1),
                   models_root: str | os.PathLike | None = None, progressbar: bool = True,
                   backend: str = "local", workers: int = 1, ray_address: str | None = None) -> RenderReport:
    """Render shard ``shard`` = (I, N) of the dataset ``config`` into ``out`` (see the module docstring).

    Args:
        out: dataset root (created; must be empty or a previous render-dataset output).
        config: dataset contents.
        shard: (I, N): render the scenes with ``scene_id % N == I``; (0, 1) = all.
        models_root: folder of the YCB models (default: ``$YCB_GRASP_MODELS`` or the cache).
        progressbar: show a tqdm bar over this shard's images.
        backend: ``"local"`` (this process) or ``"ray"``: the scenes as Ray tasks on ``workers``
            actors (:func:`ycb_grasp.tools.backends.map_workers`; ``ray_address`` = a cluster, whose nodes must all
            see ``out``). The files are the same either way.

    Raises:
        ValueError: bad shard, ``out`` not usable, settings that differ from those recorded in
            ``out/dataset_info.json`` for this split, or other code that renders the split's
            scenes differently.
    """
    index, count = parse_shard(f"{shard[0]}/{shard[1]}")
    if backend == "local" and (workers != 1 or ray_address):
        raise ValueError("the local backend renders in this process: run shards (--shard I/N) as separate "
                         "processes, or use --backend ray for --workers / --ray-address")
    check_backend(backend, workers, ray_address)
    out = Path(out)
    start = time.perf_counter()
    renderer = SceneRenderer(config, models_root)
    try:
        other_code = _prepare_root(out, renderer.dataset_entry(), config.obj_ids, models_root, progressbar)
        split_dir = out / config.split
        if other_code is not None:
            _check_reproduces(renderer, split_dir, other_code)
        todo, skipped = [], 0
        for scene_id, n_images in enumerate(config.scene_sizes):
            if scene_id % count != index:
                continue
            if (split_dir / f"{scene_id:06d}" / "scene_gt_info.json").is_file():
                skipped += n_images
            else:
                todo.append((scene_id, n_images))
        setup = time.perf_counter() - start
        loop_start = time.perf_counter()
        with tqdm(total=sum(n for _, n in todo), desc=f"render {config.split} {index}/{count}", unit="img",
                  disable=not progressbar) as bar:
            if backend == "ray":
                renderer.close()  # the actors render; this process only prepared the root
                root = None if models_root is None else str(models_root)
                scenes = [(str(split_dir / f"{scene_id:06d}"), scene_id, n) for scene_id, n in todo]
                for n_images in map_workers(scene_worker, (config, root), "render_folder", scenes, backend="ray",
                                            workers=workers, address=ray_address):
                    bar.update(n_images)
            else:
                for scene_id, n_images in todo:
                    for _ in renderer.render_scene(split_dir / f"{scene_id:06d}", scene_id, n_images):
                        bar.update(1)
        seconds = time.perf_counter() - loop_start
    finally:
        renderer.close()
    return RenderReport(split_dir, (index, count), sum(n for _, n in todo), skipped, len(todo), seconds, setup)

