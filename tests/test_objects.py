"""ycb_grasp.sim.objects: catalogue, where models are found, both layouts, model frame and units."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from ycb_grasp.sim import objects
from ycb_grasp.bop.models import write_bop_models
from ycb_grasp.sim.objects import CATALOG, ModelsNotFoundError, load_model, models_root, spec

PAPER_SYMMETRIC = {"024_bowl", "036_wood_block", "051_large_clamp", "052_extra_large_clamp", "061_foam_brick"}


def test_catalogue_is_ycb_video_with_bop_ids():
    assert [s.obj_id for s in CATALOG] == list(range(1, 22))
    assert CATALOG[0].name == "002_master_chef_can" and CATALOG[-1].name == "061_foam_brick"
    assert {s.name for s in CATALOG if s.symmetric} == PAPER_SYMMETRIC
    assert objects.SYMMETRIC_IDS == (13, 16, 19, 20, 21)
    assert all(0.01 < s.mass < 1.2 and 0.0 < s.friction for s in CATALOG)


def test_spec_by_id_name_and_short_name():
    assert spec(14) is spec("025_mug") is spec("mug")
    assert spec("foam_brick").obj_id == 21
    assert objects.resolve_names(["mug", 1]) == ["025_mug", "002_master_chef_can"]
    assert objects.resolve_names(None) == list(objects.NAMES)


@pytest.mark.parametrize("key", ["teapot", "25_mug"])
def test_unknown_object_error_lists_valid_names(key):
    with pytest.raises(ValueError, match=r"unknown YCB-Video object .*025_mug.*obj_id 1\.\.21"):
        spec(key)


@pytest.mark.parametrize("key", [0, 22])
def test_out_of_range_obj_id_names_the_range(key):
    with pytest.raises(ValueError, match=rf"obj_id {key} is out of range: YCB-V obj_ids are 1\.\.21"):
        spec(key)


def test_empty_object_list_is_an_error():
    with pytest.raises(ValueError, match="object list is empty"):
        objects.resolve_names([])


def test_models_root_order_argument_env_cache(tmp_path, monkeypatch):
    arg, env, cache_home = tmp_path / "arg", tmp_path / "env", tmp_path / "xdg"
    for folder in (arg, env, cache_home / "ycb-grasp" / "models"):
        folder.mkdir(parents=True)
    monkeypatch.setenv("XDG_CACHE_HOME", str(cache_home))
    monkeypatch.setenv(objects.ENV_VAR, str(env))
    assert models_root(arg) == arg
    assert models_root() == env
    monkeypatch.delenv(objects.ENV_VAR)
    assert objects.default_cache_dir() == cache_home / "ycb-grasp" / "models"
    assert models_root() == cache_home / "ycb-grasp" / "models"


def test_missing_models_name_the_download_command(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "empty-cache"))
    monkeypatch.delenv(objects.ENV_VAR)
    with pytest.raises(ModelsNotFoundError, match=r"download cache.*ycb-grasp download-assets"):
        load_model("mug")
    with pytest.raises(ModelsNotFoundError, match=r"no model of 025_mug \(obj_id 14\).*ycb-grasp download-assets"):
        load_model("mug", root=tmp_path)
    monkeypatch.setenv(objects.ENV_VAR, str(tmp_path / "nowhere"))
    with pytest.raises(ModelsNotFoundError, match=r"nowhere \(\$YCB_GRASP_MODELS\).*ycb-grasp download-assets"):
        models_root()


def test_ycb_layout_is_bbox_centred_in_metres(ycb_root):
    manifest = {o["name"]: o for o in json.loads((ycb_root / "manifest.json").read_text())["objects"]}
    for name in ("025_mug", "061_foam_brick"):
        model = load_model(name, root=ycb_root)
        assert model.layout == "ycb" and model.texture_path.name == "texture_map.png"
        lo, hi = model.vertices.min(0), model.vertices.max(0)
        np.testing.assert_allclose((lo + hi) / 2, 0.0, atol=1e-9)
        np.testing.assert_allclose(model.extents, manifest[name]["extents_m"], atol=2e-5)
        np.testing.assert_allclose(model.source_offset,
                                   (np.array(manifest[name]["bbox_min"]) + manifest[name]["bbox_max"]) / 2, atol=2e-5)
        assert np.linalg.norm(model.extents) > model.diameter > model.extents.max()
        points = model.sample_points(200, seed=3)
        np.testing.assert_array_equal(points, model.sample_points(200, seed=3))
        assert np.all(np.abs(points) <= model.extents / 2 + 1e-9)


def test_bop_layout_written_by_bop_models_loads_in_metres(ycb_root, tmp_path):
    folder = write_bop_models(tmp_path, [14, 21], root=ycb_root, progressbar=False)
    assert sorted(p.name for p in folder.iterdir()) == [
        "models_info.json", "obj_000014.ply", "obj_000014.png", "obj_000021.ply", "obj_000021.png"]
    header = (folder / "obj_000014.ply").read_bytes()[:600].split(b"end_header")[0].decode()
    assert "comment TextureFile obj_000014.png" in header and "texture_u" in header and "texture_v" in header
    info = json.loads((folder / "models_info.json").read_text())
    for obj_id in (14, 21):
        ycb, bop = load_model(obj_id, root=ycb_root), load_model(obj_id, root=tmp_path)
        assert bop.layout == "bop" and bop.texture_path == folder / f"obj_{obj_id:06d}.png"
        np.testing.assert_allclose(bop.vertices, ycb.vertices, atol=1e-6)  # mm file -> metres
        np.testing.assert_allclose(bop.source_offset, 0.0, atol=1e-6)  # already bbox-centred
        np.testing.assert_allclose(bop.trimesh().visual.uv, ycb.trimesh().visual.uv, atol=1e-6)
        entry = info[str(obj_id)]
        assert entry["diameter"] == pytest.approx(ycb.diameter * 1000, rel=1e-6)
        np.testing.assert_allclose([entry[f"size_{a}"] for a in "xyz"], ycb.extents * 1000)
        np.testing.assert_allclose([entry[f"min_{a}"] for a in "xyz"], -ycb.extents * 500)
    assert "symmetries_discrete" not in info["14"] and "symmetries_continuous" not in info["14"]
    assert len(info["21"]["symmetries_discrete"]) >= 1


def test_bop_layout_without_models_subfolder(ycb_root, tmp_path):
    write_bop_models(tmp_path / "bop", [21], root=ycb_root, symmetries=False, progressbar=False)
    flat = tmp_path / "flat"
    shutil.copytree(tmp_path / "bop" / "models", flat)
    assert load_model(21, root=flat).mesh_path == flat / "obj_000021.ply"
