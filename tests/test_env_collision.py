"""Collision geometry: CoACD parts for concave objects, hulls for the rest, cached on disk."""

import json

import numpy as np
import pytest
import trimesh

from ycb_grasp.sim import collision
from ycb_grasp.sim.collision import CONCAVE, DecompositionSettings, collision_geometry
from ycb_grasp.sim.objects import load_model


@pytest.fixture()
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv(collision.CACHE_ENV_VAR, str(tmp_path))
    return tmp_path / "collision"


def _check_parts(geo, model):
    lo, hi = model.vertices.min(0), model.vertices.max(0)
    total = 0.0
    for path in geo.parts:
        part = trimesh.load(path, force="mesh")
        assert part.is_convex and part.volume > 0
        # parts are in the model frame (bbox-centred, metres): inside the model's box
        assert np.all(part.bounds[0] >= lo - 0.01) and np.all(part.bounds[1] <= hi + 0.01)
        total += part.volume
    assert np.isclose(total, geo.volume, rtol=1e-6)


def test_concave_object_is_decomposed_and_cached(ycb_root, cache, monkeypatch):
    model = load_model("011_banana")
    assert model.name in CONCAVE
    first = collision_geometry(model)
    assert first.method == "coacd" and not first.from_cache and len(first.parts) >= 2
    assert all(p.parent.parent == cache for p in first.parts)
    _check_parts(first, model)
    meta = json.loads((first.parts[0].parent / "meta.json").read_text())
    assert meta["mesh_sha256"] == model.sha256

    def fail(*args, **kwargs):
        raise AssertionError("CoACD ran again although the cache holds the decomposition")

    monkeypatch.setattr("coacd.run_coacd", fail)
    second = collision_geometry(model)
    assert second.from_cache and second.parts == first.parts
    # other settings are another cache entry (and would recompute)
    with pytest.raises(AssertionError, match="CoACD ran again"):
        collision_geometry(model, DecompositionSettings(threshold=0.3))
    assert not list(cache.glob(".*"))  # no temporary folders left behind


def test_convex_object_uses_its_hull(ycb_root, cache):
    model = load_model("004_sugar_box")
    geo = collision_geometry(model)
    assert geo.method == "hull" and len(geo.parts) == 1
    _check_parts(geo, model)
    hull = model.trimesh().convex_hull
    assert np.isclose(geo.volume, hull.volume, rtol=1e-6)
    assert collision_geometry(model).from_cache


def test_decomposition_is_deterministic(ycb_root, tmp_path):
    model = load_model("037_scissors")
    a = collision_geometry(model, root=tmp_path / "a")
    b = collision_geometry(model, root=tmp_path / "b")
    assert [p.read_bytes() for p in a.parts] == [p.read_bytes() for p in b.parts]


def test_env_mass_matches_catalogue(ycb_root):
    from ycb_grasp.env import YCBGraspEnv

    env = YCBGraspEnv(objects=["011_banana", "021_bleach_cleanser"], num_objects=1)
    try:
        for i, m in enumerate(env.object_models):
            assert np.isclose(env.model.body_mass[env.index.obj_body[i]], m.spec.mass, rtol=1e-6)
            assert np.all(env.model.body_inertia[env.index.obj_body[i]] > 0)
    finally:
        env.close()
