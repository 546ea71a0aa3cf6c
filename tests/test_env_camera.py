"""Camera: K and T_world_cam project model points onto the rendered object pixels."""

import numpy as np
import pytest

from ycb_grasp.sim import camera as cam
from ycb_grasp.env import YCBGraspEnv

CONVEX = ["003_cracker_box", "004_sugar_box", "005_tomato_soup_can", "006_mustard_bottle",
          "010_potted_meat_can", "061_foam_brick"]


def test_intrinsics_default_and_scaled():
    K = cam.intrinsics((640, 480))
    assert np.allclose(K, [[1066.778, 0, 312.9869], [0, 1067.487, 241.3109], [0, 0, 1]])
    K2 = cam.intrinsics((320, 240))
    assert np.isclose(K2[0, 0], 1066.778 / 2) and np.isclose(K2[1, 2], (241.3109 + 0.5) / 2 - 0.5)


@pytest.mark.parametrize("size,randomize", [((640, 480), False), ((320, 240), False), ((320, 240), True)],
                         ids=["640x480", "320x240", "320x240-domain-randomized"])
def test_projection_lands_on_object_pixels(ycb_root, size, randomize):
    env = YCBGraspEnv(objects=CONVEX, num_objects=3, camera_size=size, domain_randomization=randomize)
    try:
        obs, info = env.reset(seed=3)
        K, T_world_cam = info["K"], info["T_world_cam"]
        assert np.allclose(K, cam.intrinsics(size))
        seg = env.segmentation()
        depth = env.render_depth()
        h, w = seg.shape
        assert (w, h) == size
        for slot in range(int(obs["obj_mask"].sum())):
            obj_id = int(obs["obj_ids"][slot])
            R = obs["obj_rot"][slot].reshape(3, 3).astype(float)
            t = obs["obj_pos"][slot].astype(float)
            # the observation's camera-frame pose agrees with world pose and T_world_cam
            i = env.index.object_names.index(env.models[obj_id].name)
            T_cam_obj = np.linalg.inv(T_world_cam) @ env.object_pose_world(i)
            assert np.allclose(T_cam_obj[:3, :3], R, atol=1e-5) and np.allclose(T_cam_obj[:3, 3], t, atol=1e-5)
            # the centre of a convex object projects onto its pixels (unless another object hides it)
            u, v = np.round(cam.project(K, t[None])[0]).astype(int)
            assert 0 <= u < w and 0 <= v < h
            assert seg[v, u] == obj_id or depth[v, u] < t[2] - 0.02
            # visible surface points (rendered depth matches) land on the object's pixels
            pts = env.models[obj_id].sample_points(400, seed=1) @ R.T + t
            uv = np.round(cam.project(K, pts)).astype(int)
            inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
            uv, z = uv[inside], pts[inside, 2]
            visible = np.abs(depth[uv[:, 1], uv[:, 0]] - z) < 0.003
            assert visible.sum() > 40
            hit = seg[uv[visible, 1], uv[visible, 0]] == obj_id
            assert hit.mean() > 0.95, (obj_id, hit.mean())
    finally:
        env.close()


def test_camera_looks_down_from_expected_distance(ycb_root):
    env = YCBGraspEnv(objects=["061_foam_brick"], num_objects=1, camera_size=(64, 48))
    try:
        _, info = env.reset(seed=0)
        T = info["T_world_cam"]
        assert np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-9)
        assert np.isclose(np.linalg.det(T[:3, :3]), 1.0)
        dist = np.linalg.norm(T[:3, 3])  # the camera looks at the table centre
        assert 0.7 <= dist <= 1.0
        z_axis = T[:3, 2]  # optical axis in the world: pointing down, slightly oblique
        assert z_axis[2] < -0.85
        # the table centre lies on the optical axis: it projects to the principal point
        p = (np.linalg.inv(T) @ [0, 0, 0, 1])[:3]
        assert np.allclose(cam.project(info["K"], p[None])[0], info["K"][:2, 2], atol=1e-6)
    finally:
        env.close()


def test_domain_randomization_changes_look_not_geometry(ycb_root):
    kw = dict(objects=CONVEX, num_objects=2, obs_mode="rgb", camera_size=(80, 60))
    plain, dr = YCBGraspEnv(**kw), YCBGraspEnv(**kw, domain_randomization=True)
    try:
        obs_p, info_p = plain.reset(seed=5)
        obs_d, info_d = dr.reset(seed=5)
        assert np.array_equal(info_p["K"], info_d["K"])
        jitter = np.linalg.norm(info_p["T_world_cam"][:3, 3] - info_d["T_world_cam"][:3, 3])
        assert 0 < jitter <= np.sqrt(3) * 0.01
        assert not np.array_equal(obs_p["image"], obs_d["image"])
        obs_p2, info_p2 = plain.reset(seed=6)  # without randomisation the camera never moves
        assert np.array_equal(info_p["T_world_cam"], info_p2["T_world_cam"])
    finally:
        plain.close()
        dr.close()


def test_bop_layout_models_render_like_the_official_layout(ycb_root, tmp_path, monkeypatch):
    from ycb_grasp.bop.models import write_bop_models

    monkeypatch.setenv("YCB_GRASP_CACHE", str(tmp_path / "cache"))
    names = ["004_sugar_box", "006_mustard_bottle"]
    write_bop_models(tmp_path / "bop", names, symmetries=False, progressbar=False)
    kw = dict(objects=names, num_objects=2, obs_mode="rgb", camera_size=(160, 120))
    bop, ycb = YCBGraspEnv(models_root=tmp_path / "bop", **kw), YCBGraspEnv(**kw)
    try:
        assert [m.layout for m in bop.object_models] == ["bop", "bop"]
        obs_b, _ = bop.reset(seed=0)
        obs_y, _ = ycb.reset(seed=0)
        assert np.allclose(bop.target_pose_cam(), ycb.target_pose_cam(), atol=1e-5)
        diff = np.abs(obs_b["image"].astype(int) - obs_y["image"].astype(int)).max(-1)
        assert (diff > 8).mean() < 0.001  # same geometry, same texture mapping
    finally:
        bop.close()
        ycb.close()


def test_randomization_subsets_vary_only_their_part(ycb_root):
    kw = dict(objects=CONVEX, num_objects=2, camera_size=(80, 60))
    envs = {name: YCBGraspEnv(**kw, domain_randomization=parts) for name, parts in
            (("none", False), ("all", True), ("lighting", "lighting"), ("table+camera", ["table", "camera"]))}
    try:
        states = {}
        for name, env in envs.items():
            env.reset(seed=11)
            m = env.model
            states[name] = dict(light=m.light_diffuse.copy(), table=int(m.geom_matid[env.index.table_geom]),
                                rgba=m.mat_rgba.copy(), T=env.T_world_cam.copy(),
                                qpos=env.data.qpos[env.index.obj_qpos[env.active][:, None] + np.arange(7)].copy())
        none, full = states["none"], states["all"]
        light, tc = states["lighting"], states["table+camera"]
        assert envs["all"].randomized_parts == {"lighting", "table", "camera"}
        assert not envs["none"].domain_randomization and envs["lighting"].domain_randomization
        # each subset takes its parts from the full randomisation and leaves the others nominal
        assert np.array_equal(light["light"], full["light"]) and not np.array_equal(light["light"], none["light"])
        assert np.array_equal(light["T"], none["T"]) and np.array_equal(light["rgba"], none["rgba"])
        assert np.array_equal(tc["light"], none["light"])
        assert np.array_equal(tc["T"], full["T"]) and not np.array_equal(tc["T"], none["T"])
        assert tc["table"] == full["table"] and np.array_equal(tc["rgba"], full["rgba"])
        # the random draws do not depend on the subset: the same layout for every non-empty one
        for s in (light, tc):
            assert np.array_equal(s["qpos"], full["qpos"])
    finally:
        for env in envs.values():
            env.close()
    with pytest.raises(ValueError, match="unknown domain randomisation part.*'shadows'"):
        YCBGraspEnv(**kw, domain_randomization="lighting,shadows")


def test_place_zone_part_shows_the_clear_mark_in_about_half_the_scenes(ycb_root):
    """``place_zone`` toggles the mark per episode (seeded), changes the image there, and leaves the
    other parts' draws as they were; True does not include it."""
    from ycb_grasp.sim.scene import GROUP_HIDDEN, GROUP_VISUAL

    kw = dict(objects=CONVEX, num_objects=1, obs_mode="rgb", camera_size=(160, 120))
    look, zone = YCBGraspEnv(**kw, domain_randomization=True), YCBGraspEnv(**kw, domain_randomization="lighting,table,camera,place_zone")
    try:
        assert look.randomized_parts == {"lighting", "table", "camera"}
        shown = []
        for seed in range(16):
            obs_l, info_l = look.reset(seed=seed)
            obs_z, info_z = zone.reset(seed=seed)
            assert np.array_equal(info_l["T_world_cam"], info_z["T_world_cam"])  # the look's draws come first
            assert np.array_equal(look.model.light_diffuse, zone.model.light_diffuse)
            assert look.model.geom_group[look.index.place_zone_geom] == GROUP_HIDDEN
            group = zone.model.geom_group[zone.index.place_zone_geom]
            assert group in (GROUP_VISUAL, GROUP_HIDDEN)
            shown.append(group == GROUP_VISUAL)
            if shown[-1]:  # the observation shows the mark: hiding it changes the image, bluer where it was
                zone.model.geom_group[zone.index.place_zone_geom] = GROUP_HIDDEN
                plain = zone.render_camera().astype(int)
                zone.model.geom_group[zone.index.place_zone_geom] = GROUP_VISUAL
                marked = obs_z["image"].astype(int)
                changed = np.abs(marked - plain).max(-1) > 20
                assert changed.mean() > 0.01
                assert (marked[changed][:, 2] - marked[changed][:, 0]).mean() > (plain[changed][:, 2] - plain[changed][:, 0]).mean()
        assert 4 <= sum(shown) <= 12
        again = YCBGraspEnv(**kw, domain_randomization="place_zone")
        try:
            again.reset(seed=3)
            first = again.model.geom_group[again.index.place_zone_geom]
            again.reset(seed=3)
            assert again.model.geom_group[again.index.place_zone_geom] == first  # seeded
        finally:
            again.close()
    finally:
        look.close()
        zone.close()


def test_set_camera_pose_moves_the_view_until_reset(ycb_root):
    env = YCBGraspEnv(objects=["061_foam_brick"], num_objects=1, camera_size=(160, 120))
    try:
        env.reset(seed=0)
        nominal = env.T_world_cam.copy()
        assert np.allclose(env.nominal_T_world_cam, nominal)
        state = env.data.qpos.copy()
        # orbit 10 degrees about the vertical through the table centre
        c, s = np.cos(np.deg2rad(10)), np.sin(np.deg2rad(10))
        Rz = np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
        moved = Rz @ nominal
        env.set_camera_pose(moved)
        assert np.allclose(env.T_world_cam, moved, atol=1e-9)
        assert np.allclose(env.T_cam_world @ moved, np.eye(4), atol=1e-9)
        assert np.array_equal(env.data.qpos, state)
        # the object's centre projects onto its pixels in the new view
        t = env.object_pose_cam(int(env.active[0]))[:3, 3]
        u, v = np.round(cam.project(env.K, t[None])[0]).astype(int)
        assert env.segmentation()[v, u] == env.target_obj_id
        env.reset(seed=0)
        assert np.allclose(env.T_world_cam, nominal)
        bad = moved.copy()
        bad[:3, :3] *= 2.0
        with pytest.raises(ValueError, match="rigid transform"):
            env.set_camera_pose(bad)
        with pytest.raises(ValueError, match=r"\(4, 4\)"):
            env.set_camera_pose(np.eye(3))
    finally:
        env.close()


def test_segmentation_only_renders_unoccluded_silhouettes(ycb_root):
    env = YCBGraspEnv(objects=CONVEX, num_objects=3, camera_size=(160, 120))
    try:
        env.reset(seed=4)
        groups = env.model.geom_group.copy()
        scene = env.segmentation()
        ids = [env.object_models[i].obj_id for i in env.active]
        for obj_id in ids:
            alone = env.segmentation(only=[obj_id])
            assert set(np.unique(alone)) == {0, obj_id}
            visible = scene == obj_id
            assert visible.any() and not (visible & (alone != obj_id)).any()  # visible part of the silhouette
        pair = env.segmentation(only=ids[:2])
        assert set(np.unique(pair)) <= {0, *ids[:2]}
        np.testing.assert_array_equal(env.model.geom_group, groups)
        assert np.array_equal(env.segmentation(), scene)
        absent = next(m.obj_id for m in env.object_models if m.obj_id not in ids)
        with pytest.raises(ValueError, match=f"obj_ids \\[{absent}\\] that are not spawned"):
            env.segmentation(only=[absent])
    finally:
        env.close()
