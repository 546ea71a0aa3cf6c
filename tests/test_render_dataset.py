"""ycb-grasp render-dataset: BOP writer -> reader round trip, shards, determinism, resume, CLI.

Tiny datasets (<= 6 images, 1-3 objects, 320x240 or smaller) rendered with MuJoCo's
software renderer; the whole file runs in well under a minute on 2 cores.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from ycb_grasp import cli
from ycb_grasp.bop.gt_info import gt_info_entry, off_image_silhouette, project_vertices
from ycb_grasp.sim.objects import load_model
from ycb_grasp.tools.render_dataset import RenderConfig, parse_shard, render_dataset, scene_seed
from yolopose.data.bop import BopDataset, load_models_info

OBJECTS = ("004_sugar_box", "007_tuna_fish_can", "011_banana")  # not symmetric: models/ is written fast


def tree(root: Path) -> dict[str, bytes]:
    """Relative path -> bytes of every file under ``root``."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def rich(tmp_path_factory, ycb_root) -> Path:
    """6 images (3 scenes x 2 views) with masks and depth, everything randomised."""
    out = tmp_path_factory.mktemp("rich")
    config = RenderConfig(images=6, seed=11, objects=OBJECTS, num_objects=(2, 3), camera_size=(320, 240),
                          masks=True, depth=True, images_per_scene=2, randomize="lighting,table,camera")
    report = render_dataset(out, config, progressbar=False)
    assert (report.images_rendered, report.scenes_rendered, report.images_skipped) == (6, 3, 0)
    assert report.images_per_s > 0
    return out


def small_config(**kw) -> RenderConfig:
    args = dict(images=3, seed=5, objects=OBJECTS[:2], num_objects=(1, 2), camera_size=(160, 120), masks=True)
    args.update(kw)
    return RenderConfig(**args)


def test_round_trip_poses_boxes_masks(rich):
    ds = BopDataset(rich, "train_synt", visib_threshold=0.0)
    assert len(ds) == 6 and ds.scene_ids == [0, 1, 2]
    W, H = 320, 240
    n_objects = 0
    for sample in ds:
        assert sample.load_image().shape == (H, W, 3)
        assert len(sample.objects) >= 2
        for k, obj in enumerate(sample.objects):
            n_objects += 1
            model = load_model(obj.obj_id)
            cam_pts = model.vertices @ obj.R.T + obj.t  # (V, 3) metres
            uv = cam_pts[:, :2] / cam_pts[:, 2:] * [sample.K[0, 0], sample.K[1, 1]] + sample.K[:2, 2]
            x, y, w, h = obj.bbox_obj
            if obj.px_count_visib == 0:  # the toolkit's convention for an object nothing of which is seen
                assert list(obj.bbox_obj) == list(obj.bbox_visib) == [-1, -1, -1, -1]
                continue
            # bbox_obj (truncated part included; w = max x - min x, as the toolkit) lies within the projection ...
            assert uv[:, 0].min() - 1 <= x and x + w <= uv[:, 0].max() + 1
            assert uv[:, 1].min() - 1 <= y and y + h <= uv[:, 1].max() + 1
            # ... and projected surface points land inside it (thin tips may miss pixel centres)
            pts = model.sample_points(400, seed=k) @ obj.R.T + obj.t
            pts_uv = pts[:, :2] / pts[:, 2:] * [sample.K[0, 0], sample.K[1, 1]] + sample.K[:2, 2]
            in_box = ((pts_uv[:, 0] >= x - 1) & (pts_uv[:, 0] <= x + w + 1) & (pts_uv[:, 1] >= y - 1)
                      & (pts_uv[:, 1] <= y + h + 1))
            assert in_box.mean() >= 0.99
            visib = sample.load_mask_visib(k)
            full_path = obj.mask_visib_path.parent.parent / "mask" / obj.mask_visib_path.name
            full = cv2.imread(str(full_path), cv2.IMREAD_GRAYSCALE) > 127
            assert visib.sum() == obj.px_count_visib
            assert not (visib & ~full).any(), "visible pixels outside the object's silhouette"
            ys, xs = np.nonzero(full)
            assert xs.min() >= x and xs.max() <= x + w and ys.min() >= y and ys.max() <= y + h
            assert 0.0 <= obj.visib_fract <= 1.0
            # the pose explains the rendered silhouette: projected surface points fall on it
            px = np.round(pts_uv).astype(int)
            inside = (px[:, 0] >= 0) & (px[:, 0] < W) & (px[:, 1] >= 0) & (px[:, 1] < H)
            grown = cv2.dilate(full.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
            assert grown[px[inside, 1], px[inside, 0]].mean() > 0.98
            if obj.px_count_visib > 20:  # rendered depth (mm) at visible pixels is the object's distance
                depth_path = sample.image_path.parent.parent / "depth" / sample.image_path.name
                depth = cv2.imread(str(depth_path), cv2.IMREAD_UNCHANGED).astype(float) * sample.depth_scale  # mm
                z = np.median(depth[visib])
                assert abs(z - obj.t[2] * 1000) < model.diameter * 500
    assert n_objects >= 12
    gt_info = json.loads((rich / "train_synt" / "000000" / "scene_gt_info.json").read_text())
    entry = gt_info["0"][0]
    assert set(entry) == {"bbox_obj", "bbox_visib", "px_count_all", "px_count_valid", "px_count_visib",
                          "visib_fract"}
    assert entry["px_count_all"] >= entry["px_count_valid"] >= entry["px_count_visib"]
    assert entry["visib_fract"] == pytest.approx(entry["px_count_visib"] / entry["px_count_all"])


def test_extrinsics_consistent_across_views(rich):
    """cam_R_w2c/cam_t_w2c and the object poses give one world pose per object in a scene."""
    for scene in ("000000", "000001", "000002"):
        folder = rich / "train_synt" / scene
        cams = json.loads((folder / "scene_camera.json").read_text())
        gts = json.loads((folder / "scene_gt.json").read_text())
        world = []
        for im in ("0", "1"):
            T_c_w = np.eye(4)
            T_c_w[:3, :3] = np.reshape(cams[im]["cam_R_w2c"], (3, 3))
            T_c_w[:3, 3] = cams[im]["cam_t_w2c"]
            poses = {}
            for gt in gts[im]:
                T = np.eye(4)
                T[:3, :3] = np.reshape(gt["cam_R_m2c"], (3, 3))
                T[:3, 3] = gt["cam_t_m2c"]
                poses[gt["obj_id"]] = np.linalg.inv(T_c_w) @ T  # model -> world, mm
            world.append(poses)
        assert cams["0"]["cam_t_w2c"] != cams["1"]["cam_t_w2c"], "the second view should move the camera"
        assert world[0].keys() == world[1].keys()
        for obj_id, T in world[0].items():
            np.testing.assert_allclose(world[1][obj_id], T, atol=1e-6)
            assert 0.0 < T[2, 3] < 200.0  # resting on the table (world z up, mm)


def test_models_and_dataset_info(rich):
    info = load_models_info(rich / "models" / "models_info.json")
    assert sorted(info) == [3, 6, 10]
    for obj_id, entry in info.items():
        assert entry.diameter == pytest.approx(load_model(obj_id).diameter, rel=1e-6)
        assert (rich / "models" / f"obj_{obj_id:06d}.ply").is_file()
    meta = json.loads((rich / "dataset_info.json").read_text())["splits"]["train_synt"]
    assert meta["seed"] == 11 and meta["images"] == 6 and meta["scenes"] == 3
    assert [o["obj_id"] for o in meta["objects"]] == [3, 6, 10]
    assert meta["randomize"] == ["camera", "lighting", "table"]
    assert meta["camera_size"] == [320, 240] and len(meta["camera"]["K"]) == 9
    assert {"ycb_grasp", "mujoco", "sources_sha256"} <= set(meta["code"])


def test_shards_equal_unsharded_run(tmp_path, ycb_root):
    config = small_config(images=5, images_per_scene=2)  # scenes of 2, 2, 1 images
    whole, sharded = tmp_path / "whole", tmp_path / "sharded"
    render_dataset(whole, config, progressbar=False)
    reports = [render_dataset(sharded, config, shard=(i, 2), progressbar=False) for i in (0, 1)]
    assert [r.images_rendered for r in reports] == [3, 2]  # scenes 0, 2 and scene 1
    files = tree(whole)
    assert any(name.endswith("rgb/000001.png") for name in files)
    assert tree(sharded) == files


def test_same_seed_same_bytes_other_seed_differs(tmp_path, ycb_root):
    config = small_config(image_format="jpg", randomize="lighting,table")
    for name in ("a", "b"):
        render_dataset(tmp_path / name, config, progressbar=False)
    render_dataset(tmp_path / "c", small_config(image_format="jpg", randomize="lighting,table", seed=6),
                   progressbar=False)
    a = tree(tmp_path / "a")
    assert a == tree(tmp_path / "b")
    c = tree(tmp_path / "c")
    assert a.keys() != c.keys() or any(a[k] != c[k] for k in a if k.endswith(".jpg"))
    assert scene_seed(5, 0) != scene_seed(5, 1) != scene_seed(6, 1)


def test_resume_renders_only_missing_scenes_and_refuses_other_settings(tmp_path, ycb_root):
    config = small_config()
    out = tmp_path / "d"
    render_dataset(out, config, progressbar=False)
    before = tree(out)
    (out / "train_synt" / "000001" / "scene_gt_info.json").unlink()  # as if interrupted in scene 1
    report = render_dataset(out, config, progressbar=False)
    assert (report.images_rendered, report.images_skipped) == (1, 2)
    assert tree(out) == before
    with pytest.raises(ValueError, match="different: seed"):
        render_dataset(out, small_config(seed=6), progressbar=False)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("x")
    with pytest.raises(ValueError, match="not empty"):
        render_dataset(tmp_path / "other", config, progressbar=False)


def test_a_split_grows_with_more_images(tmp_path, ycb_root):
    """More --images keeps the recorded scenes and renders the rest: the files of a fresh larger render."""
    grown, fresh = tmp_path / "grown", tmp_path / "fresh"
    render_dataset(grown, small_config(images=4, images_per_scene=2), progressbar=False)
    report = render_dataset(grown, small_config(images=6, images_per_scene=2), progressbar=False)
    assert (report.images_rendered, report.images_skipped, report.scenes_rendered) == (2, 4, 1)
    render_dataset(fresh, small_config(images=6, images_per_scene=2), progressbar=False)
    assert tree(grown) == tree(fresh)
    with pytest.raises(ValueError, match="different: images, scenes"):  # fewer images: not a growth
        render_dataset(grown, small_config(images=4, images_per_scene=2), progressbar=False)
    partial, fresh5 = tmp_path / "partial", tmp_path / "fresh5"
    render_dataset(partial, small_config(images=3, images_per_scene=2), progressbar=False)  # scenes of 2, 1
    report = render_dataset(partial, small_config(images=5, images_per_scene=2), progressbar=False)
    assert (report.images_rendered, report.images_skipped) == (3, 2)  # scene 1 again with 2 views, scene 2
    render_dataset(fresh5, small_config(images=5, images_per_scene=2), progressbar=False)
    assert tree(partial) == tree(fresh5)


def test_cli_two_concurrent_shard_processes(tmp_path, ycb_root):
    """Two `ycb-grasp render-dataset --shard` processes into one folder make one readable dataset."""
    out = tmp_path / "cli"
    args = ["--out", str(out), "--images", "4", "--seed", "3", "--objects", "004", "008", "--num-objects", "1", "2",
            "--camera-size", "160", "120", "--masks", "--no-progress"]
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    procs = [subprocess.Popen([sys.executable, "-m", "ycb_grasp.cli", "render-dataset", *args, "--shard", f"{i}/2"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env) for i in (0, 1)]
    outputs = [p.communicate(timeout=240) for p in procs]
    for p, (stdout, stderr) in zip(procs, outputs):
        assert p.returncode == 0, stderr
        assert "images/s" in stdout and "rendered 2 images" in stdout
    ds = BopDataset(out, "train_synt", visib_threshold=0.0)
    assert len(ds) == 4 and ds.scene_ids == [0, 1, 2, 3]
    assert sorted(json.loads((out / "models" / "models_info.json").read_text())) == ["3", "7"]
    assert list(json.loads((out / "dataset_info.json").read_text())["splits"]) == ["train_synt"]


def test_cli_errors_are_one_line(capsys, tmp_path):
    assert cli.main(["render-dataset", "--out", str(tmp_path / "x"), "--images", "2", "--shard", "2/2"]) == 2
    assert "shard must be 'I/N'" in capsys.readouterr().err
    assert cli.main(["render-dataset", "--out", str(tmp_path / "x"), "--images", "2", "--randomize", "fog"]) == 2
    assert "unknown domain randomisation part" in capsys.readouterr().err
    assert cli.main(["render-dataset", "--out", str(tmp_path / "x"), "--images", "0"]) == 2
    assert "images must be an integer >= 1" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_config_and_shard_validation():
    assert parse_shard("1/4") == (1, 4)
    for bad in ("4/4", "1", "-1/2", "a/b"):
        with pytest.raises(ValueError, match="shard must be"):
            parse_shard(bad)
    with pytest.raises(ValueError, match="num_objects"):
        RenderConfig(images=1, objects=OBJECTS[:2], num_objects=(1, 3))
    with pytest.raises(ValueError, match="image_format"):
        RenderConfig(images=1, image_format="bmp")
    assert RenderConfig(images=7, images_per_scene=3).scene_sizes == [3, 3, 1]


def test_off_image_part_of_a_truncated_silhouette():
    """A square half outside the left image border: the outside half is counted, the box extends."""
    K = np.array([[100.0, 0, 49.5], [0, 100.0, 49.5], [0, 0, 1]])
    corners = np.array([[-0.8, -0.1, 1.0], [0.0, -0.1, 1.0], [0.0, 0.1, 1.0], [-0.8, 0.1, 1.0]])  # metres
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    uv = project_vertices(corners, K)  # u from -30.5 to 49.5, v from 39.5 to 59.5 pixels
    ys, xs = off_image_silhouette(uv, faces, (100, 100))
    assert xs.max() == -1 and xs.min() in (-31, -30) and ys.min() in (39, 40) and ys.max() in (59, 60)
    assert 600 <= len(xs) <= 31 * 22  # 30 columns x 20 rows, give or take the edge pixels
    full = np.zeros((100, 100), bool)
    full[40:60, 0:50] = True  # in-image part as a renderer would give it
    visible = full.copy()
    visible[:, 25:] = False
    entry = gt_info_entry(full, visible, (ys, xs))
    assert entry["px_count_all"] == full.sum() + len(xs) and entry["px_count_valid"] == full.sum()
    assert entry["bbox_obj"][0] == xs.min() and entry["bbox_obj"][2] == 49 - xs.min()  # w = max x - min x
    assert entry["bbox_visib"] == [0, 40, 24, 19] and entry["px_count_visib"] == 500
    assert entry["visib_fract"] == pytest.approx(500 / entry["px_count_all"])
    empty = gt_info_entry(np.zeros((4, 4), bool), np.zeros((4, 4), bool), off_image_silhouette(
        project_vertices(corners + [0.8, 0, 0], K), faces, (200, 200)))
    assert empty["bbox_visib"] == [-1, -1, -1, -1] and empty["visib_fract"] == 0.0
    hidden = gt_info_entry(full, np.zeros_like(full), (ys, xs))  # fully occluded: the toolkit writes -1s
    assert hidden["bbox_obj"] == hidden["bbox_visib"] == [-1, -1, -1, -1] and hidden["px_count_all"] > 0
    with pytest.raises(ValueError, match="in front of the camera"):
        project_vertices(corners - [0, 0, 0.99], K)


def test_shared_silhouette_renders_equal_one_render_per_object(ycb_root):
    """Objects with disjoint projected extents share a render; the masks equal one render each."""
    from ycb_grasp.env import YCBGraspEnv
    from ycb_grasp.bop.views import silhouettes

    env = YCBGraspEnv(objects=list(OBJECTS), num_objects=3, camera_size=(160, 120))
    try:
        env.reset(seed=2)
        T_cam_world = env.T_cam_world
        boxes = []
        for i in env.active:
            T = T_cam_world @ env.object_pose_world(i)
            uv = project_vertices(env.object_models[i].vertices @ T[:3, :3].T + T[:3, 3], env.K)
            boxes.append([*uv.min(axis=0), *uv.max(axis=0)])
        groups_before = env.model.geom_group.copy()
        shared = silhouettes(env, list(env.active), np.array(boxes))
        alone = silhouettes(env, list(env.active), np.array([[0.0, 0.0, 1e4, 1e4]] * len(boxes)))  # all overlap
        np.testing.assert_array_equal(env.model.geom_group, groups_before)
        seg = env.segmentation()
        for i, a, b in zip(env.active, shared, alone):
            np.testing.assert_array_equal(a, b)
            visible = seg == env.object_models[i].obj_id
            assert visible.any() and not (visible & ~a).any()
    finally:
        env.close()


def test_resume_with_other_code_is_checked_by_rerendering(tmp_path, ycb_root, monkeypatch):
    """A code change is fine when it reproduces the split's files, and refused when it does not."""
    from ycb_grasp.tools import render_dataset as rd

    config = small_config(images=2)
    whole, out = tmp_path / "whole", tmp_path / "out"
    render_dataset(whole, config, progressbar=False)
    render_dataset(out, config, shard=(0, 2), progressbar=False)
    recorded = (out / "dataset_info.json").read_bytes()
    monkeypatch.setattr(rd, "code_version", lambda: {"sources_sha256": "edited"})
    report = render_dataset(out, config, shard=(1, 2), progressbar=False)  # same output: accepted
    assert report.images_rendered == 1
    assert tree(out) == tree(whole) and (out / "dataset_info.json").read_bytes() == recorded
    (out / "train_synt" / "000001" / "scene_gt_info.json").unlink()
    monkeypatch.setattr(rd, "PNG_COMPRESSION", 9)  # other code that writes other bytes
    with pytest.raises(ValueError, match=r"renders its scene 0 differently \(mask/000000_000000.png"):
        render_dataset(out, config, shard=(1, 2), progressbar=False)
    assert not list((out).glob(".reproduce-*"))


def test_scenario_scenes_render_piles_and_shifted_views(tmp_path, ycb_root):
    """``scenario="clutter"`` renders piles of 6+ objects; ``shift`` the same scene as ``pick`` seen otherwise."""
    objects = ["003_cracker_box", "005_tomato_soup_can", "006_mustard_bottle", "010_potted_meat_can", "011_banana",
               "024_bowl", "025_mug", "037_scissors", "061_foam_brick", "009_gelatin_box"]
    clutter = RenderConfig(images=2, seed=3, objects=objects, scenario="clutter", camera_size=(320, 240))
    render_dataset(tmp_path / "clutter", clutter, progressbar=False)
    gts = [json.loads(p.read_text()) for p in sorted((tmp_path / "clutter").glob("train_synt/*/scene_gt.json"))]
    assert len(gts) == 2 and all(6 <= len(g["0"]) <= 10 for g in gts)
    info = json.loads((tmp_path / "clutter" / "dataset_info.json").read_text())
    assert "clutter" in json.dumps(info)
    pick = RenderConfig(images=1, seed=3, objects=objects[:5], camera_size=(320, 240))
    shift = RenderConfig(images=1, seed=3, objects=objects[:5], camera_size=(320, 240), scenario="shift")
    for name, config in (("pick", pick), ("shift", shift)):
        render_dataset(tmp_path / name, config, progressbar=False)
    gt = {n: json.loads(next((tmp_path / n).glob("train_synt/*/scene_gt.json")).read_text())["0"] for n in ("pick", "shift")}
    assert [o["obj_id"] for o in gt["pick"]] == [o["obj_id"] for o in gt["shift"]]  # the same scene ...
    assert gt["pick"][0]["cam_t_m2c"] != gt["shift"][0]["cam_t_m2c"]  # ... from a moved camera
    with pytest.raises(ValueError, match="unknown scenario"):
        RenderConfig(images=1, scenario="nope")
