"""yolopose.data.bop: a hand-written two-scene BOP dataset read back (units, filters, errors)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from yolopose.data.bop import BopDataset, BopFormatError, list_splits, load_models_info, load_target_images

# The two YCB-V cameras (uw: scenes 0-59, cmu: 60-91), one per scene here.
K_UW = [1066.778, 0.0, 312.9869, 0.0, 1067.487, 241.3109, 0.0, 0.0, 1.0]
K_CMU = [1077.836, 0.0, 323.7872, 0.0, 1078.189, 279.6921, 0.0, 0.0, 1.0]
H, W = 24, 32


def _annotation(rng, obj_id: int, visib: float) -> tuple[dict, dict]:
    R = Rotation.random(random_state=rng).as_matrix()
    t_mm = rng.uniform([-100, -100, 500], [100, 100, 1200])
    gt = {"cam_R_m2c": R.reshape(-1).tolist(), "cam_t_m2c": t_mm.tolist(), "obj_id": obj_id}
    info = {"bbox_obj": [1, 2, 10, 12], "bbox_visib": [2, 3, 8, 9], "px_count_all": 100,
            "px_count_valid": 100, "px_count_visib": int(100 * visib), "visib_fract": visib}
    return gt, info


def write_dataset(root: Path, split: str = "test") -> dict:
    """Scenes 48 (uw camera, png, masks) and 60 (cmu camera, jpg), 2 images each."""
    rng = np.random.default_rng(0)
    truth = {}
    for scene_id, K, ext, visibs in ((48, K_UW, ".png", [[0.9, 0.05], [0.5]]),
                                     (60, K_CMU, ".jpg", [[1.0, 0.3, 0.1], [0.0]])):
        folder = root / split / f"{scene_id:06d}"
        (folder / "rgb").mkdir(parents=True)
        cams, gts, infos = {}, {}, {}
        for im_id, vis in zip((1, 7), visibs):
            cv2.imwrite(str(folder / "rgb" / f"{im_id:06d}{ext}"), rng.integers(0, 256, (H, W, 3), dtype=np.uint8))
            cams[str(im_id)] = {"cam_K": K, "depth_scale": 0.1}
            pairs = [_annotation(rng, obj_id, v) for obj_id, v in zip((21, 13, 2), vis)]
            gts[str(im_id)] = [g for g, _ in pairs]
            infos[str(im_id)] = [i for _, i in pairs]
            truth[(scene_id, im_id)] = gts[str(im_id)]
            if ext == ".png":
                (folder / "mask_visib").mkdir(exist_ok=True)
                for k in range(len(pairs)):
                    mask = np.zeros((H, W), np.uint8)
                    mask[k: k + 5, 3:9] = 255
                    cv2.imwrite(str(folder / "mask_visib" / f"{im_id:06d}_{k:06d}.png"), mask)
        for name, data in (("scene_camera", cams), ("scene_gt", gts), ("scene_gt_info", infos)):
            (folder / f"{name}.json").write_text(json.dumps(data))
    return truth


@pytest.fixture
def dataset(tmp_path):
    truth = write_dataset(tmp_path)
    return tmp_path, truth


def test_reads_poses_in_metres_with_per_image_cameras(dataset):
    root, truth = dataset
    ds = BopDataset(root, "test", visib_threshold=0.0)
    assert len(ds) == 4 and ds.scene_ids == [48, 60]
    assert ds.num_objects == sum(len(v) for v in truth.values())
    for sample in ds:
        gts = truth[(sample.scene_id, sample.im_id)]
        assert sample.K.shape == (3, 3)
        np.testing.assert_allclose(sample.K.reshape(-1), K_UW if sample.scene_id == 48 else K_CMU)
        assert sample.depth_scale == 0.1
        for obj, gt in zip(sample.objects, gts):
            assert obj.obj_id == gt["obj_id"]
            np.testing.assert_allclose(obj.R, np.reshape(gt["cam_R_m2c"], (3, 3)))
            np.testing.assert_allclose(obj.t, np.array(gt["cam_t_m2c"]) / 1000.0)  # mm -> m
            assert 0.4 < obj.t[2] < 1.3
        image = sample.load_image()
        assert image.shape == (H, W, 3) and image.dtype == np.uint8
        assert sample.image_path.suffix == (".png" if sample.scene_id == 48 else ".jpg")



def test_jpegs_decode_at_a_reduced_scale_only_when_asked_and_large_enough(tmp_path):
    from yolopose.data.bop import BopSample

    yy, xx = np.mgrid[0:96, 0:128]
    smooth = np.stack([xx * 2, yy * 2, (xx + yy)], axis=-1).clip(0, 255).astype(np.uint8)  # gradients: no aliasing
    sample = lambda path: BopSample("test", 1, 1, path, np.eye(3), None, ())
    jpg, png = tmp_path / "a.jpg", tmp_path / "a.png"
    cv2.imwrite(str(jpg), smooth[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
    cv2.imwrite(str(png), smooth[..., ::-1])
    full = sample(jpg).load_image()
    assert full.shape == (96, 128, 3) and sample(jpg).image_hw == (96, 128)
    assert sample(jpg).load_image(at_least=(48, 64)).shape == (48, 64, 3)  # 1/2
    assert sample(jpg).load_image(at_least=(24, 30)).shape == (24, 32, 3)  # 1/4
    assert sample(jpg).load_image(at_least=(12, 16)).shape == (12, 16, 3)  # 1/8
    assert sample(jpg).load_image(at_least=(49, 64)).shape == (96, 128, 3)  # 1/2 would be too small
    assert sample(png).load_image(at_least=(12, 16)).shape == (96, 128, 3)  # only JPEGs have scaled decodes
    half = sample(jpg).load_image(at_least=(48, 64)).astype(float)
    area = cv2.resize(full, (64, 48), interpolation=cv2.INTER_AREA).astype(float)
    assert np.abs(half - area).mean() < 1.0  # grey levels

def test_visibility_filter_default_is_paper_protocol(dataset):
    root, _ = dataset
    ds = BopDataset(root, "test")  # default threshold 0.1
    kept = {(s.scene_id, s.im_id): [o.visib_fract for o in s.objects] for s in ds}
    assert kept == {(48, 1): [0.9], (48, 7): [0.5], (60, 1): [1.0, 0.3, 0.1], (60, 7): []}
    first = ds[0].objects[0]
    np.testing.assert_array_equal(first.bbox_obj, [1, 2, 10, 12])
    np.testing.assert_array_equal(first.bbox_visib, [2, 3, 8, 9])
    assert first.px_count_visib == 90 and first.gt_index == 0
    strict = BopDataset(root, "test", visib_threshold=0.5)
    assert [len(s.objects) for s in strict] == [1, 1, 1, 0]


def test_filters_and_masks(dataset):
    root, _ = dataset
    ds = BopDataset(root, "test", visib_threshold=0.0, obj_ids=[13], scene_ids=[48])
    assert ds.scene_ids == [48] and ds.obj_ids == [13]
    sample = ds[0]
    assert [o.gt_index for o in sample.objects] == [1]
    mask = sample.load_mask_visib(0)
    assert mask.dtype == bool and mask.sum() == 30 and mask[1:6, 3:9].all()
    no_masks = BopDataset(root, "test", scene_ids=[60])[0]
    assert no_masks.objects[0].mask_visib_path is None
    with pytest.raises(BopFormatError, match="no mask_visib"):
        no_masks.load_mask_visib(0)


def test_targets_json_and_keyframes(dataset, tmp_path):
    root, _ = dataset
    (root / "test_targets_bop19.json").write_text(json.dumps(
        [{"scene_id": 48, "im_id": 7, "obj_id": 13, "inst_count": 1},
         {"scene_id": 60, "im_id": 1, "obj_id": 21, "inst_count": 1}]))
    ds = BopDataset(root, "test", targets="bop19")
    assert [(s.scene_id, s.im_id) for s in ds] == [(48, 7), (60, 1)]
    keyframes = tmp_path / "keyframe.txt"
    keyframes.write_text("0060/000007\n\n0048/000001\n")
    assert load_target_images(keyframes) == {(60, 7), (48, 1)}
    assert [(s.scene_id, s.im_id) for s in BopDataset(root, "test", targets=keyframes)] == [(48, 1), (60, 7)]
    keyframes.write_text("0060/000099\n")
    with pytest.raises(BopFormatError, match="1 target images are not in"):
        BopDataset(root, "test", targets=keyframes)
    keyframes.write_text("scene 60 image 7\n")
    with pytest.raises(BopFormatError, match="line 1"):
        load_target_images(keyframes)


def test_splits_and_models_info(tmp_path):
    write_dataset(tmp_path, "train_real")
    write_dataset(tmp_path, "train_synt")
    assert list_splits(tmp_path) == ["train_real", "train_synt"]
    with pytest.raises(BopFormatError, match="available splits .*train_real, train_synt"):
        BopDataset(tmp_path, "test")
    assert len(BopDataset(tmp_path, "train_synt")) == 4
    models = tmp_path / "models"
    models.mkdir()
    T = np.eye(4)
    T[:3, :3] = np.diag([-1.0, -1.0, 1.0])
    T[:3, 3] = [2.0, 0.0, 0.0]
    (models / "models_info.json").write_text(json.dumps({
        "13": {"diameter": 161.9, "min_x": -80.0, "min_y": -80.0, "min_z": -27.5, "size_x": 160.0,
               "size_y": 160.0, "size_z": 55.0, "symmetries_continuous": [{"axis": [0, 0, 2], "offset": [0, 0, 10]}]},
        "21": {"diameter": 103.0, "min_x": -26.0, "min_y": -39.0, "min_z": -25.5, "size_x": 52.0,
               "size_y": 78.0, "size_z": 51.0, "symmetries_discrete": [T.reshape(-1).tolist()]},
        "2": {"diameter": 200.0, "min_x": -1, "min_y": -1, "min_z": -1, "size_x": 2, "size_y": 2, "size_z": 2},
    }))
    info = BopDataset(tmp_path, "train_real").models_info
    assert info[13].diameter == pytest.approx(0.1619)
    np.testing.assert_allclose(info[13].size, [0.16, 0.16, 0.055])
    np.testing.assert_allclose(info[13].symmetries_continuous[0][0], [0, 0, 1])
    np.testing.assert_allclose(info[13].symmetries_continuous[0][1], [0, 0, 0.01])
    np.testing.assert_allclose(info[21].symmetries_discrete[0][:3, 3], [0.002, 0, 0])
    assert info[13].symmetric and info[21].symmetric and not info[2].symmetric


def _edit(path: Path, edit) -> None:
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))


@pytest.mark.parametrize("filename, edit, message", [
    ("scene_gt.json", lambda d: d["7"][0].pop("cam_t_m2c"),
     r"scene_gt.json: image 7, object 0: missing 'cam_t_m2c'"),
    ("scene_gt.json", lambda d: d["1"][1].update(cam_R_m2c=[1, 0, 0, 0, 1, 0]),
     r"scene_gt.json: image 1, object 1: 'cam_R_m2c' must be a list of 9 finite numbers"),
    ("scene_gt.json", lambda d: d["1"][0].update(cam_R_m2c=[2, 0, 0, 0, 1, 0, 0, 0, 1]),
     r"scene_gt.json: image 1, object 0: 'cam_R_m2c' is not a rotation matrix"),
    ("scene_gt.json", lambda d: d["1"][0].update(obj_id="mug"),
     r"scene_gt.json: image 1, object 0: 'obj_id' must be an integer >= 1"),
    ("scene_gt.json", lambda d: d["7"][0].update(cam_t_m2c=[1, 2, "x"]),
     r"scene_gt.json: image 7, object 0: 'cam_t_m2c' must be a list of 3 finite numbers"),
    ("scene_gt_info.json", lambda d: d["1"][1].update(bbox_obj=[1, 2, float("nan"), 4]),
     r"scene_gt_info.json: image 1, object 1: 'bbox_obj' must be a list of 4 finite numbers"),
    ("scene_gt_info.json", lambda d: d["1"][1].pop("visib_fract"),
     r"scene_gt_info.json: image 1, object 1: missing 'visib_fract'"),
    ("scene_gt_info.json", lambda d: d["7"].append(d["7"][0]),
     r"scene_gt_info.json: image 7 has 2 entries but scene_gt.json has 1"),
    ("scene_gt_info.json", lambda d: d["1"][0].update(visib_fract=1.5),
     r"'visib_fract' must be in \[0, 1\]"),
    ("scene_camera.json", lambda d: d.pop("7"),
     r"scene_camera.json: image 7 \(listed in scene_gt.json\) has no entry"),
    ("scene_camera.json", lambda d: d["1"].update(cam_K=[1, 0, 0, 0, 1, 0, 0, 0, 0]),
     r"scene_camera.json: image 1: 'cam_K' is not an intrinsics matrix"),
    ("scene_camera.json", lambda d: d["1"].pop("cam_K"),
     r"scene_camera.json: image 1: missing 'cam_K'"),
])
def test_malformed_files_name_file_and_field(dataset, filename, edit, message):
    root, _ = dataset
    _edit(root / "test" / "000048" / filename, edit)
    with pytest.raises(BopFormatError, match=message):
        BopDataset(root, "test")


def test_missing_and_broken_files(dataset):
    root, _ = dataset
    scene = root / "test" / "000060"
    (scene / "rgb" / "000007.jpg").unlink()
    with pytest.raises(BopFormatError, match=r"no 000007.png or .jpg for image 7"):
        BopDataset(root, "test")
    (scene / "scene_gt_info.json").write_text("{not json")
    with pytest.raises(BopFormatError, match=r"000060/scene_gt_info.json: invalid JSON"):
        BopDataset(root, "test")
    (scene / "scene_gt_info.json").unlink()
    with pytest.raises(BopFormatError, match=r"000060/scene_gt_info.json: file is missing"):
        BopDataset(root, "test")
    with pytest.raises(BopFormatError, match="models_info.json: file is missing"):
        load_models_info(root / "models" / "models_info.json")
