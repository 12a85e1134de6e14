"""MJCF as people write it (scenes/examples/flat_a.xml, flat_b.xml: arbitrary names, static bodies, <default>
classes, <include>, rgba without materials, capsules, an ellipsoid, typeless lights), checked against MuJoCo
itself: its visual scene (world poses, colours, materials), its analytic ray casts (ground-truth occupancy), its
OpenGL pictures (depth, segmentation, RGB) and its C collision detection (physics)."""

from __future__ import annotations

import functools
import shutil
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from tvenet_jax.constants import CLASS_ID, OBSTACLE_HIGH_M, OBSTACLE_LOW_M
from tvenet_jax.maps.ground_truth import FREE, OCCUPIED
from tvenet_jax.render import render_view
from tvenet_jax.render.raycast import yaw_camera_rot
from tvenet_jax.sim import geoms as G
from tvenet_jax.sim.scene_loader import SceneError, floor_region, load_scene

REPO = Path(__file__).resolve().parents[1]
EX = REPO / "scenes" / "examples"
FLATS = ("flat_a", "flat_b")
RGB_BAR = 6.0  # mean abs RGB error (of 255) vs MuJoCo's OpenGL renderer (issue 16)


@pytest.fixture(scope="module")
def flats():
    return {name: load_scene(EX / f"{name}.xml") for name in FLATS}


def _mjv_geoms(model: mujoco.MjModel) -> dict:
    """MuJoCo's own visual scene of a model at qpos 0: {geom id: mjvGeom}."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    scn = mujoco.MjvScene(model, maxgeom=2000)
    mujoco.mjv_updateScene(model, data, mujoco.MjvOption(), None, mujoco.MjvCamera(), mujoco.mjtCatBit.mjCAT_ALL, scn)
    return {int(g.objid): g for g in scn.geoms[: scn.ngeom] if g.objtype == mujoco.mjtObj.mjOBJ_GEOM}


def _mjv_half(g) -> np.ndarray:
    """World AABB half extents of a visual geom from MuJoCo's pose and size."""
    mat, size = np.asarray(g.mat, np.float64).reshape(3, 3), np.asarray(g.size, np.float64)
    if g.type in (mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_ELLIPSOID):
        return np.sqrt(np.sum((mat * size[None]) ** 2, axis=1))
    if g.type == mujoco.mjtGeom.mjGEOM_CAPSULE:  # mjv size (r, r, half length)
        return np.abs(mat[:, 2]) * size[2] + size[0]
    return np.abs(mat) @ size


@pytest.mark.parametrize("name", FLATS)
def test_table_matches_mujocos_visual_scene(flats, name):
    """Static bodies composed into world poses, <default> classes, rgba without material, included materials:
    every table row has MuJoCo's world box, colour and material terms of its geom."""
    scene = flats[name]
    ref = _mjv_geoms(scene.mj_model)
    g = scene.geoms
    rows: dict[int, list[int]] = {}
    for slot in np.flatnonzero(np.asarray(g.valid)):
        rows.setdefault(int(scene.slot_geom[slot]), []).append(int(slot))
    assert set(rows) == {i for i in ref if scene.geom_class[i] >= 0}  # every drawn scene geom, nothing else
    half = G.aabb_half_extents(np.asarray(g.type), np.asarray(g.rot), np.asarray(g.size))
    for gid, slots in rows.items():
        v = ref[gid]
        for k in slots:
            np.testing.assert_allclose(g.rgb[k], v.rgba[:3], atol=1e-6)
            assert (g.specular[k], g.shininess[k], g.emission[k]) == pytest.approx((v.specular, v.shininess,
                                                                                   v.emission), abs=1e-6)
        if v.type == mujoco.mjtGeom.mjGEOM_PLANE:
            continue  # MuJoCo re-centres infinite planes on the camera
        lo = np.min([g.pos[k] - half[k] for k in slots], axis=0)
        hi = np.max([g.pos[k] + half[k] for k in slots], axis=0)
        mjv_half = _mjv_half(v)
        np.testing.assert_allclose(lo, np.asarray(v.pos) - mjv_half, atol=2e-5, err_msg=f"{name} geom {gid}")
        np.testing.assert_allclose(hi, np.asarray(v.pos) + mjv_half, atol=2e-5, err_msg=f"{name} geom {gid}")
    kinds = {int(scene.mj_model.geom_type[i]) for i in rows}
    assert mujoco.mjtGeom.mjGEOM_CAPSULE in kinds  # the capsules are among the checked geoms
    if name == "flat_b":
        assert mujoco.mjtGeom.mjGEOM_ELLIPSOID in kinds


def test_structure_from_geometry_not_names(flats):
    a = {it.name: inf for it, inf in flats["flat_a"].structure}
    assert a["ground"].role == "floor" and a["ground"].cls == CLASS_ID["floor"]
    assert {n for n, inf in a.items() if inf.role == "wall"} == {"outer0", "outer1", "outer2", "outer3", "n", "c1", "l"}
    assert all(inf.cls == CLASS_ID["wall"] and not inf.named for n, inf in a.items() if inf.role == "wall")
    assert a["head"].role == "obstacle" and a["wardrobe"].role == "obstacle"  # tall but not thin / not high enough
    assert a["shade"].role == "overhead" and a["top"].cls == CLASS_ID["clutter"]  # the fallback class
    b = {it.name: inf for it, inf in flats["flat_b"].structure}
    assert {n for n, inf in b.items() if inf.role == "floor"} == {"a", "b"}
    assert b["top"].role == "ceiling" and b["top"].cls == CLASS_ID["ceiling"]
    assert b["rug"].role == "low" and b["rug"].cls == CLASS_ID["rug"] and b["rug"].named  # the name refines
    # the maps and the segmentation read the same classes as MuJoCo's renderer is told (geom_class)
    scene = flats["flat_b"]
    w1 = mujoco.mj_name2id(scene.mj_model, mujoco.mjtObj.mjOBJ_GEOM, "w1")
    assert scene.geom_class[w1] == CLASS_ID["wall"]
    assert scene.geom_class[scene.mj_model.ngeom - 1] == -1  # the robot is not a scene class


def _ray_occupancy(model: mujoco.MjModel, origin, shape, res) -> np.ndarray:
    """Occupancy by MuJoCo's analytic ray-geom intersection (mju_rayGeom): a cell is occupied when the vertical
    chord of some static geom above its centre overlaps the band (low, high)."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    occ = np.zeros(shape, bool)
    up, down = np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -1.0])
    for gid in range(model.ngeom):
        if model.geom_type[gid] == mujoco.mjtGeom.mjGEOM_PLANE or model.geom_rgba[gid, 3] == 0:
            continue
        pos, mat, size = data.geom_xpos[gid], data.geom_xmat[gid], model.geom_size[gid]
        rb = float(model.geom_rbound[gid])
        z0, z1 = pos[2] - rb - 1.0, pos[2] + rb + 1.0
        j0, i0 = np.floor((pos[:2] - rb - origin) / res).astype(int) - 1
        j1, i1 = np.ceil((pos[:2] + rb - origin) / res).astype(int) + 1
        for i in range(max(i0, 0), min(i1, shape[0])):
            for j in range(max(j0, 0), min(j1, shape[1])):
                x, y = origin[0] + (j + 0.5) * res, origin[1] + (i + 0.5) * res
                d_in = mujoco.mju_rayGeom(pos, mat, size, np.array([x, y, z0]), up, int(model.geom_type[gid]))
                if d_in < 0:
                    continue
                d_out = mujoco.mju_rayGeom(pos, mat, size, np.array([x, y, z1]), down, int(model.geom_type[gid]))
                lo, hi = z0 + d_in, z1 - d_out
                occ[i, j] |= (lo < OBSTACLE_HIGH_M) & (hi > OBSTACLE_LOW_M)
    return occ


@pytest.mark.parametrize("name", FLATS)
def test_ground_truth_occupancy_matches_mujoco_ray_casts(flats, name):
    scene = flats[name]
    floor, occ, mapg = floor_region(scene.geoms)
    model = mujoco.MjModel.from_xml_path(str(EX / f"{name}.xml"))
    ref = _ray_occupancy(model, np.array(mapg.origin), occ.shape, mapg.res)
    assert ref.sum() > 1000
    assert np.mean(occ == ref) > 0.9995, (np.sum(occ & ~ref), np.sum(~occ & ref))
    # the navigable floor: the plane inside the walls (flat_a: 9 x 7 m plus the walls), or the floor boxes (flat_b)
    c = (np.arange(mapg.size) + 0.5) * mapg.res
    x, y = mapg.origin[0] + c[None, :], mapg.origin[1] + c[:, None]
    if name == "flat_a":
        expect = (np.abs(x) < 4.6) & (np.abs(y) < 3.6)
    else:
        expect = ((np.abs(x) < 3) & (np.abs(y) < 2)) | ((np.abs(x - 1) < 2) & (np.abs(y - 3.5) < 1.5))
    assert np.mean(floor == expect) > 0.999, (np.sum(floor & ~expect), np.sum(~floor & expect))


def test_plane_floor_labels_inside_walls_only(flats):
    """The allocentric ground truth of the plane-floored flat: free inside the walls, unknown outside."""
    from tvenet_jax.maps.frames import MapGeometry
    from tvenet_jax.maps.ground_truth import allocentric_gt

    scene = flats["flat_a"]
    mapg = MapGeometry.centered(240, 0.05, scene.center)
    labels = np.asarray(jax.jit(allocentric_gt, static_argnames=("mapg",))(scene.geoms, mapg=mapg))
    free_m2 = np.sum(labels == FREE) * 0.0025
    assert 50.0 < free_m2 < 63.0  # 9 x 7 m inside the walls, minus the furniture in the band
    i, j = int((3.0 - mapg.origin[1]) / 0.05), int((0.0 - mapg.origin[0]) / 0.05)
    assert labels[i, j] == FREE
    outside = int((4.0 - mapg.origin[1]) / 0.05)  # y = 4 m: beyond the north wall
    assert labels[outside, j] == 0 and labels[int((3.55 - mapg.origin[1]) / 0.05), j] == OCCUPIED


def _views(scene, n, seed):
    from tvenet_jax.sim.spawn import spawn_points

    rng = np.random.default_rng(seed)
    xy, count = spawn_points(scene, 0.1, 4 * n, seed)
    return [(float(x), float(y), float(rng.uniform(-np.pi, np.pi))) for x, y in xy[: min(n, int(count))]]


@functools.partial(jax.jit, static_argnames=("size", "far", "method"))
def _view(geoms, lights, cam, yaw, hfov, size, far=30.0, method="fast"):
    """One level view; the scenes are arguments, so every flat (same capacity) shares the compiled program."""
    return render_view(geoms, lights, cam, yaw_camera_rot(yaw), hfov, size=size, far=far, method=method)


def _gl_parity(scene, poses, size, far=30.0):
    """Per view: (mean abs RGB error, fraction of hit pixels with depth within 2 cm, seg agreement, background ok)."""
    gl_mod = pytest.importorskip("tvenet_jax.render.gl")
    from tvenet_jax.sim.jetbot import JetbotConfig

    cfg = JetbotConfig()
    gl = gl_mod.GLRenderer(scene.mj_model, size, scene.geom_class)
    out = []
    for x, y, yaw in poses:
        ref = gl.render((x, y, yaw), far=far)
        cam = jnp.array([x + cfg.cam_forward * np.cos(yaw), y + cfg.cam_forward * np.sin(yaw), cfg.cam_height])
        r = _view(scene.geoms, scene.lights, cam, jnp.float32(yaw), jnp.float32(np.deg2rad(cfg.hfov_deg)), size=size,
                  far=far)
        rgb, depth, seg = (np.asarray(v) for v in (r.rgb, r.depth, r.seg))
        hit = ref["seg"] > 0
        out.append((
            float(np.abs(rgb.astype(int) - ref["rgb"].astype(int)).mean()),
            float(np.mean(np.abs(depth - ref["depth"])[hit] < 0.02)),
            float(np.mean(seg == ref["seg"])),
            bool(np.all((depth[~hit] == far) | (seg[~hit] > 0)) and np.all(ref["depth"][~hit] == far)),
        ))
    gl.close()
    return np.array(out)


@pytest.mark.parametrize("name", FLATS)
def test_flats_match_mujoco_opengl(flats, name):
    """Random poses inside each flat at 128 px: depth and segmentation agree on the pixels that hit geometry, RGB
    within RGB_BAR of MuJoCo's picture (default spotlights, headlight, specular terms, textures)."""
    scene = flats[name]
    res = _gl_parity(scene, _views(scene, 5, seed=1), 128)
    rgb, depth_ok, seg_ok, background = res.T
    assert rgb.mean() <= RGB_BAR, rgb
    assert depth_ok.min() >= 0.99 and seg_ok.min() >= 0.995, (depth_ok, seg_ok)
    assert background.all()


def test_fast_path_matches_reference_on_flats(flats):
    """The default column ray caster against the reference on capsules, a turned ellipsoid and re-labelled boxes."""
    for name in FLATS:
        scene = flats[name]
        for x, y, yaw in _views(scene, 4, seed=5):
            args = (scene.geoms, scene.lights, jnp.array([x, y, 0.21]), jnp.float32(yaw), jnp.float32(np.pi / 2))
            a = _view(*args, size=48, method="reference")
            b = _view(*args, size=48)
            assert np.mean(np.abs(np.asarray(a.depth) - np.asarray(b.depth)) < 1e-3) >= 0.999
            assert np.mean(np.asarray(a.seg) == np.asarray(b.seg)) >= 0.999
            assert np.mean(np.abs(np.asarray(a.rgb, int) - np.asarray(b.rgb, int)).max(-1) <= 2) >= 0.99


def test_include_resolves_next_to_the_file(tmp_path, monkeypatch):
    for f in ("flat_b.xml", "flat_b_assets.xml"):
        shutil.copy(EX / f, tmp_path / f)
    monkeypatch.chdir(REPO)  # not the scene's folder
    scene = load_scene(tmp_path / "flat_b.xml")
    w1 = int(np.flatnonzero(scene.slot_geom == mujoco.mj_name2id(scene.mj_model, mujoco.mjtObj.mjOBJ_GEOM, "w1"))[0])
    np.testing.assert_allclose(scene.geoms.rgb[w1], [0.9, 0.88, 0.84])  # the included "plaster" material
    assert scene.geoms.specular[w1] == pytest.approx(0.1)


def test_capacity_is_reported_and_derived(tmp_path):
    with pytest.raises(SceneError, match=r"12 cylinder slots \(room for 7\).*smallest capacity that holds it is "
                                         r"80.*--max-geoms to 80"):
        load_scene(EX / "flat_a.xml", capacity=32)
    assert load_scene(EX / "flat_a.xml", capacity=None).geoms.capacity == 80
    assert load_scene(EX / "flat_a.xml", capacity=80).num_geoms == 36  # 32 geoms, two capsules take 3 slots each
    with pytest.raises(SceneError, match="holds it is 80"):
        load_scene(EX / "flat_a.xml", capacity=64)


MESH = """<mujoco><asset><mesh name="tri" vertex="0 0 0 1 0 0 0 1 0 0 0 1"/>
<hfield name="hf" nrow="2" ncol="2" size="1 1 0.1 0.1"/></asset><worldbody>
<geom name="ground" type="plane" size="0 0 1"/>{extra}</worldbody></mujoco>"""


@pytest.mark.parametrize("extra,expect", [
    ('<geom name="bump" type="hfield" hfield="hf"/>', r"'bump' has type 'hfield' \(use a plane.*scenes support box"),
    ('<body name="shelf" euler="0 30 0"><geom type="box" size="1 0.2 0.5" pos="0 0 1"/></body>',
     r"unnamed, in body 'shelf'\) \(box\) is tilted 30.0 deg.*only turn about the vertical axis"),
    ('<body name="door"><joint type="hinge"/><geom type="box" size="0.5 0.02 1" pos="0 0 1"/></body>',
     r"body 'door' has joint .*a scene is static"),
])
def test_unsupported_features_name_the_geom(tmp_path, extra, expect):
    path = tmp_path / "s.xml"
    path.write_text(MESH.format(extra=extra))
    with pytest.raises(SceneError, match=expect):
        load_scene(path)


def test_validate_prints_what_it_inferred():
    res = subprocess.run([sys.executable, "-m", "scenes.validate", str(EX / "flat_a.xml")], cwd=REPO,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    out = res.stdout
    for line in ("floor area     66.24 m2", "floor       1: ground (the horizontal plane at z = 0)",
                 "wall        7: outer0 (upright box 0.10 m thick, 9.20 m long", "overhead    1: shade",
                 "classes       0 of 32 from names", "2 spot, 0 directional, headlight on",
                 "fits a geom table of 80", "cast shadows"):
        assert line in out, (line, out)


def _robot_contact(model: mujoco.MjModel, pose, robot_geom: int) -> float:
    """Smallest contact distance (negative: penetration) of the robot's collision sphere at `pose`, by C MuJoCo."""
    data = mujoco.MjData(model)
    data.qpos[:3] = pose
    mujoco.mj_forward(model, data)
    dists = [c.dist for c in data.contact[: data.ncon] if robot_geom in (c.geom1, c.geom2)]
    return min(dists) if dists else np.inf


def test_physics_slots_collide_like_the_authored_capsule_and_ellipsoid(flats):
    """The physics template (slots filled from the table: a capsule as its cylinder and two spheres, the ellipsoid
    as an ellipsoid slot) gives the robot the contacts MuJoCo computes for the geoms as written."""
    from tvenet_jax.sim.jetbot import COLLISION_GEOM, JetbotConfig
    from tvenet_jax.sim.physics import PhysicsConfig, build_template, slot_params

    scene = flats["flat_b"]
    cfg = PhysicsConfig(box_slots=24, cylinder_slots=4, sphere_slots=8, ellipsoid_slots=4)
    tmpl, slot_ids = build_template(cfg, JetbotConfig())
    slots = slot_params(scene.geoms, cfg, scene.path)
    tmpl.geom_pos[slot_ids], tmpl.geom_quat[slot_ids], tmpl.geom_size[slot_ids] = slots.pos, slots.quat, slots.size
    tmpl.geom_rbound[slot_ids], tmpl.geom_aabb[slot_ids] = slots.rbound, slots.aabb
    # C MuJoCo, unlike MJX, caches what the compiler saw: the BVH of the parked slots and "same frame as the body"
    tmpl.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_MIDPHASE
    tmpl.geom_sameframe[slot_ids] = 0
    robot_t = mujoco.mj_name2id(tmpl, mujoco.mjtObj.mjOBJ_GEOM, COLLISION_GEOM)
    robot_f = mujoco.mj_name2id(scene.mj_model, mujoco.mjtObj.mjOBJ_GEOM, COLLISION_GEOM)
    data = mujoco.MjData(scene.mj_model)
    mujoco.mj_kinematics(scene.mj_model, data)
    checked = 0
    for name, reach in (("ball", (0.45, 0.33)), ("rail", (0.13, 0.13))):
        gid = mujoco.mj_name2id(scene.mj_model, mujoco.mjtObj.mjOBJ_GEOM, name)
        centre = data.geom_xpos[gid]
        for k in range(8):
            a = 2 * np.pi * k / 8
            for scale in (0.9, 1.0, 1.1):
                pose = (centre[0] + scale * reach[0] * np.cos(a), centre[1] + scale * reach[1] * np.sin(a), 0.3)
                want = _robot_contact(scene.mj_model, pose, robot_f)
                got = _robot_contact(tmpl, pose, robot_t)
                if np.isfinite(want):
                    checked += 1
                    assert got == pytest.approx(want, abs=2e-3), (name, pose)
                else:
                    assert not np.isfinite(got), (name, pose)
    assert checked >= 16


def test_scene_folder_for_training_and_evaluation(tmp_path):
    """scenes.dir / --scenes DIR: every scene of the folder; the ones too big for the table are reported together
    with the capacity that holds them all, nothing is skipped."""
    from train.evaluate import _parse
    from tvenet_jax.core.config import SceneSetConfig
    from tvenet_jax.training.scene_set import ensure_scenes

    for f in ("flat_a.xml", "flat_b.xml", "flat_b_assets.xml", "studio.xml"):
        shutil.copy(EX / f, tmp_path / f)
    from tvenet_jax.training import config as C

    cfg = C.apply_overrides(C.TrainConfig(), [f"scenes.dir={tmp_path}"]).validate().scenes  # train.run --set
    assert cfg == SceneSetConfig(dir=str(tmp_path))
    paths = ensure_scenes(cfg, "train", 3, tmp_path / "cache", max_geoms=96)
    assert [p.name for p in paths] == ["flat_a.xml", "flat_b.xml", "studio.xml"]  # not the included asset file
    with pytest.raises(SceneError, match=r"1 of 3 scenes do not fit .*env.max_geoms=48 \(flat_a.xml needs 80\); "
                                         r"2 fit\. Pass --set env.max_geoms=80"):
        ensure_scenes(cfg, "train", 3, tmp_path / "cache", max_geoms=48)
    (tmp_path / "val").mkdir()
    shutil.copy(EX / "two_rooms.xml", tmp_path / "val" / "two_rooms.xml")
    assert [p.name for p in ensure_scenes(cfg, "val", 1, tmp_path, 96)] == ["two_rooms.xml"]
    with pytest.raises(SceneError, match="not a folder"):
        ensure_scenes(SceneSetConfig(dir=str(tmp_path / "nope")), "train", 1, tmp_path, 96)
    args = _parse(["--agent", "random", "--scenes", str(tmp_path), "--out", str(tmp_path / "o")])
    assert args.scene_dir == tmp_path and args.scenes is None
    assert _parse(["--agent", "random", "--scenes", "3", "--out", str(tmp_path / "o")]).scenes == 3


def test_map_size_is_derived_from_the_scene(flats):
    from train.evaluate import derived_map_size

    a, b = flats["flat_a"], flats["flat_b"]
    assert a.bounds == pytest.approx((-4.6, -3.6, 4.6, 3.6), abs=1e-6)  # the walls' outer faces
    assert a.map_cells() == 208  # (9.2 m + 2 x 0.5 m margin) / 0.05 m = 204 cells, rounded up to 16
    assert derived_map_size([a, b], 0.05, 192) == 208 and derived_map_size([b], 0.05, 64) == 160  # floor boxes: 6 x 7 m


@pytest.mark.slow
def test_evaluate_frontier_covers_a_hand_written_flat(tmp_path, capsys):
    from train.evaluate import main

    out = tmp_path / "eval"
    assert main(["--agent", "frontier", "--scene", str(EX / "flat_a.xml"), "--episodes", "1", "--steps", "100",
                 "--every", "50", "--image-size", "32", "--out", str(out)]) == 0
    import json

    report = json.loads((out / "metrics.json").read_text())
    assert report["settings"]["map_size"] == 208 and report["settings"]["max_geoms"] == 80
    assert report["per_episode"][0]["coverage_m2"] > 5.0


LIGHTS = """<mujoco><visual><headlight ambient="0.2 0.2 0.2" diffuse="0.3 0.3 0.3" specular="0.1 0.1 0.1"/></visual>
<worldbody>
<light pos="0 0 2.5"/>
<light type="directional" dir="0 1 -1" diffuse="0.2 0.2 0.2" ambient="0.05 0 0"/>
<light type="point" pos="1 0 2"/>
<light pos="1 1 2" cutoff="30" exponent="3" attenuation="1 0.2 0.01"/>
<light pos="2 1 2"/><light name="sixth" pos="3 1 2"/>
<geom type="plane" size="0 0 1"/>
</worldbody></mujoco>"""


def test_lights_follow_mujocos_defaults_and_limits(tmp_path):
    """A typeless <light> is a spotlight with MuJoCo's defaults; point lights (not drawn by MuJoCo's GL renderer)
    and lights past the renderer's slots are left out, and validate says so."""
    from scenes.validate import validate_scene
    from tvenet_jax.sim.scene_loader import MAX_LIGHTS, extract_lights, unsupported_lights

    path = tmp_path / "lights.xml"
    path.write_text(LIGHTS)
    model = mujoco.MjModel.from_xml_path(str(path))
    lights = extract_lights(model)
    assert lights.valid.tolist() == [True] * MAX_LIGHTS
    assert lights.directional.tolist() == [False, True, False, False]
    spot, _, custom, _ = range(4)
    assert lights.cutoff_cos[spot] == pytest.approx(np.cos(np.deg2rad(45.0)))
    assert lights.exponent[spot] == 10 and lights.attenuation[spot].tolist() == [1, 0, 0]
    np.testing.assert_allclose(lights.diffuse[spot], model.light_diffuse[0])  # 0.7: MuJoCo's default
    np.testing.assert_allclose(lights.specular[spot], model.light_specular[0])
    assert lights.cutoff_cos[custom] == pytest.approx(np.cos(np.deg2rad(30.0))) and lights.exponent[custom] == 3
    np.testing.assert_allclose(lights.attenuation[custom], [1, 0.2, 0.01])
    np.testing.assert_allclose(lights.pos[custom], [1, 1, 2])
    np.testing.assert_allclose(lights.dir[1], np.array([0, 1, -1]) / np.sqrt(2), atol=1e-6)
    np.testing.assert_allclose(lights.light_ambient[1], [0.05, 0, 0])
    np.testing.assert_allclose(lights.ambient, [0.2, 0.2, 0.2])  # the headlight's (no global ambient with lights)
    np.testing.assert_allclose(lights.head_specular, [0.1, 0.1, 0.1])
    notes = unsupported_lights(model)
    assert len(notes) == 2 and "point light" in notes[0] and "'sixth'" in notes[1] and "light slots" in notes[1]
    with pytest.raises(SceneError, match="no enclosed free floor"):  # a bare plane: nothing encloses it
        validate_scene(path)
