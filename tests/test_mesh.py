"""Mesh geoms (scenes/examples/mesh_furniture.xml: OBJ, binary STL and inline meshes, written by
scenes/make_mesh_example.py) checked against MuJoCo itself: its compiled meshes and visual scene (triangles), its
OpenGL pictures (depth, segmentation, RGB), its mesh ray casts (ground-truth occupancy) and its C collision of the
meshes' convex hulls (physics)."""

from __future__ import annotations

import functools
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from tvenet_jax.constants import CLASS_ID, OBSTACLE_HIGH_M, OBSTACLE_LOW_M
from tvenet_jax.render import render_view
from tvenet_jax.render.raycast import camera_rays, render, yaw_camera_rot
from tvenet_jax.sim import geoms as G
from tvenet_jax.sim.scene_loader import SceneError, floor_region, load_scene

REPO = Path(__file__).resolve().parents[1]
EX = REPO / "scenes" / "examples"
SCENE = EX / "mesh_furniture.xml"
RGB_BAR = 6.0  # mean abs RGB error (of 255) vs MuJoCo's OpenGL renderer, as for the primitive flats
MESH_RGB_BAR = 3.0  # on the mesh pixels away from silhouettes (both renderers sample edges differently)
POSES = ((0.8, -0.8, 2.6), (0.5, 0.3, 3.0), (-2.0, -0.5, 0.6), (1.0, 0.8, 0.7), (-0.3, -1.6, 1.9))
MESH_CLASSES = ("table", "chair", "plant", "clutter")


@pytest.fixture(scope="module")
def scene():
    return load_scene(SCENE)


def _world_triangles(model: mujoco.MjModel, pos, mat, gid: int) -> np.ndarray:
    mid = int(model.geom_dataid[gid])
    va, fa, nf = model.mesh_vertadr[mid], model.mesh_faceadr[mid], model.mesh_facenum[mid]
    faces = model.mesh_face[fa : fa + nf] + va
    return np.asarray(pos)[None, None] + model.mesh_vert[faces] @ np.asarray(mat).reshape(3, 3).T


def test_example_is_what_the_script_writes(tmp_path):
    from scenes.make_mesh_example import write_example

    path = write_example(tmp_path)
    assert path.read_text() == SCENE.read_text()
    for f in ("table.obj", "chair.stl", "plant.obj"):
        assert (tmp_path / "mesh_assets" / f).read_bytes() == (EX / "mesh_assets" / f).read_bytes(), f


def test_triangles_are_mujocos_meshes_where_its_viewer_draws_them(scene):
    """Every mesh geom's faces, posed by MuJoCo's own visual scene (mjvGeom pos/mat), are rows of the triangle
    table with the geom's colour and class; the primitives keep their slots; structure comes from the geometry."""
    model = scene.mj_model
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    scn = mujoco.MjvScene(model, maxgeom=1000)
    mujoco.mjv_updateScene(model, data, mujoco.MjvOption(), None, mujoco.MjvCamera(), mujoco.mjtCatBit.mjCAT_ALL, scn)
    mesh = scene.geoms.mesh
    valid = np.asarray(mesh.valid)
    rows = np.asarray(mesh.vert)[valid]
    keyed = {tuple(np.round(np.sort(t, axis=0).ravel(), 4)): k for k, t in enumerate(rows)}
    seen, total = set(), 0
    for g in scn.geoms[: scn.ngeom]:
        if g.objtype != mujoco.mjtObj.mjOBJ_GEOM or g.type != mujoco.mjtGeom.mjGEOM_MESH:
            continue
        tris = _world_triangles(model, g.pos, g.mat, int(g.objid))
        total += len(tris)
        for t in tris:
            k = keyed[tuple(np.round(np.sort(t, axis=0).ravel(), 4))]
            seen.add(k)
            np.testing.assert_allclose(np.asarray(mesh.rgb)[valid][k], g.rgba[:3], atol=1e-6)
            assert np.asarray(mesh.seg)[valid][k] == scene.geom_class[g.objid]
    assert total == len(rows) == len(seen) == scene.num_triangles > 1000
    assert scene.geoms.triangle_capacity == 1152 and scene.num_geoms == 6  # plane, walls, box: no mesh slot
    roles = {it.name: (inf.role, inf.cls) for it, inf in scene.structure}
    assert roles["table_dining"] == ("obstacle", CLASS_ID["table"]) and roles["chair_2"][1] == CLASS_ID["chair"]
    assert roles[""] == ("obstacle", CLASS_ID["clutter"])  # the unnamed inline stool
    assert {n for n, (r, _) in roles.items() if r == "wall"} == {"south", "north", "w_a", "w_b"}


def test_scenes_without_meshes_are_unchanged():
    """No triangle table (not an empty one): the pytree, stacking and rendering of primitive scenes are as before."""
    a = load_scene(EX / "flat_a.xml")
    assert a.geoms.mesh is None and a.num_triangles == 0 and a.mesh_colliders == ()
    b = load_scene(EX / "flat_a.xml", triangles=256)
    assert b.geoms.triangle_capacity == 256 and not np.asarray(b.geoms.mesh.valid).any()
    with pytest.raises(ValueError, match="different triangle capacity"):
        G.stack_geoms([a.geoms, b.geoms])
    leaves = jax.tree_util.tree_leaves(G.stack_geoms([a.geoms, a.geoms]))
    assert len(leaves) == len(G.SceneGeoms.__dataclass_fields__) - 1  # every field but `mesh` (None: no leaves)


@functools.partial(jax.jit, static_argnames=("size", "far", "method"))
def _view(geoms, lights, cam, yaw, hfov, size, far=30.0, method="reference"):
    return render_view(geoms, lights, cam, yaw_camera_rot(yaw), hfov, size=size, far=far, method=method)


def _camera(x, y, yaw):
    from tvenet_jax.sim.jetbot import JetbotConfig

    cfg = JetbotConfig()
    cam = jnp.array([x + cfg.cam_forward * np.cos(yaw), y + cfg.cam_forward * np.sin(yaw), cfg.cam_height])
    return cam, jnp.float32(yaw), jnp.float32(np.deg2rad(cfg.hfov_deg))


def test_mesh_scene_matches_mujoco_opengl(scene):
    """Five views at 96 px: depth within 2 cm and segmentation agree with MuJoCo's GL picture on the pixels that hit
    geometry, as for the primitive flats; RGB within RGB_BAR per view, and within MESH_RGB_BAR on the mesh pixels
    away from silhouettes and creases (3x3 neighbourhood of one class, depth range < 5 cm; the two renderers sample
    edges differently)."""
    import cv2

    gl_mod = pytest.importorskip("tvenet_jax.render.gl")
    size, far = 96, 30.0
    gl = gl_mod.GLRenderer(scene.mj_model, size, scene.geom_class)
    mesh_ids = [CLASS_ID[c] for c in MESH_CLASSES]
    inner_err, k = [], np.ones((3, 3), np.uint8)
    try:
        for x, y, yaw in POSES:
            ref = gl.render((x, y, yaw), far=far)
            r = _view(scene.geoms, scene.lights, *_camera(x, y, yaw), size=size, far=far)
            rgb, depth, seg = (np.asarray(v) for v in (r.rgb, r.depth, r.seg))
            hit = ref["seg"] > 0
            assert np.mean(np.abs(depth - ref["depth"])[hit] < 0.02) >= 0.99
            assert np.mean(seg == ref["seg"]) >= 0.995
            assert np.all((depth[~hit] == far) | (seg[~hit] > 0)) and np.all(ref["depth"][~hit] == far)
            err = np.abs(rgb.astype(int) - ref["rgb"].astype(int))
            assert err.mean() <= RGB_BAR, (x, y, yaw, err.mean())
            d, c = ref["depth"].astype(np.float32), ref["seg"].astype(np.float32)
            flat = (cv2.dilate(d, k) - cv2.erode(d, k) < 0.05) & (cv2.dilate(c, k) == cv2.erode(c, k))
            inner_err.append(err[flat & np.isin(ref["seg"], mesh_ids)])
    finally:
        gl.close()
    inner = np.concatenate(inner_err)
    assert len(inner) > 500  # the views do look at the furniture
    assert inner.mean() <= MESH_RGB_BAR, inner.mean()


def test_fast_path_draws_meshes_like_the_reference(scene):
    views = []
    for x, y, yaw in POSES[:3]:
        a = _view(scene.geoms, scene.lights, *_camera(x, y, yaw), size=48)
        b = _view(scene.geoms, scene.lights, *_camera(x, y, yaw), size=48, method="fast")
        assert np.mean(np.abs(np.asarray(a.depth) - np.asarray(b.depth)) < 1e-3) >= 0.999
        assert np.mean(np.asarray(a.seg) == np.asarray(b.seg)) >= 0.999
        assert np.mean(np.abs(np.asarray(a.rgb, int) - np.asarray(b.rgb, int)).max(-1) <= 2) >= 0.99
        views.append(b)
    # a calibrated camera's ray table (here the pinhole's own rays, scaled: any length) takes the same pass
    cam, yaw, hfov = _camera(*POSES[1])
    table = jnp.asarray(np.asarray(camera_rays(48, hfov)).reshape(48, 48, 3) * 2.0)
    c = jax.jit(lambda t: render_view(scene.geoms, scene.lights, cam, yaw_camera_rot(yaw), hfov, size=48, far=30.0,
                                      rays=t))(table)
    assert np.mean(np.abs(np.asarray(views[1].depth) - np.asarray(c.depth)) < 1e-4) >= 0.999
    assert np.mean(np.asarray(views[1].seg) == np.asarray(c.seg)) >= 0.999
    assert np.isin(np.asarray(c.seg), [CLASS_ID[k] for k in MESH_CLASSES]).sum() > 50  # the view holds meshes
    with pytest.raises(ValueError, match="render_view"):  # the bare ray caster would silently drop the triangles
        render(scene.geoms, scene.lights, *_camera(*POSES[0])[:1], yaw_camera_rot(0.0), jnp.float32(1.5), size=16)


def test_colour_randomisation_scales_each_mesh_geom(scene):
    """rgb_scale rows after the G primitive slots scale the mesh geoms (one row each, `SceneMeshes.owner`); the
    env draws them per episode. Ones leave the picture as it was; a [G, 3] table leaves the meshes as authored."""
    from tvenet_jax.sim.batch import make_params
    from tvenet_jax.sim.env import EnvConfig, JetbotEnv
    from tvenet_jax.sim.physics import PhysicsConfig

    g, mesh = scene.geoms.capacity, scene.geoms.mesh
    owners = np.asarray(mesh.owner)[np.asarray(mesh.valid)]
    assert owners.max() + 1 == 5 and mesh.max_owners >= 5  # the example's 5 mesh geoms
    cam, yaw, hfov = _camera(*POSES[1])
    view = jax.jit(lambda sc: render_view(scene.geoms, scene.lights, cam, yaw_camera_rot(yaw), hfov, size=48,
                                          far=30.0, rgb_scale=sc))
    plain = view(None)
    ones = np.ones((g + mesh.max_owners, 3), np.float32)
    np.testing.assert_array_equal(view(jnp.asarray(ones)).rgb, plain.rgb)
    np.testing.assert_array_equal(view(jnp.asarray(ones[:g])).rgb, plain.rgb)
    dark = ones.copy()
    dark[g:] = 0.5  # every mesh geom at half its colour
    got = np.asarray(view(jnp.asarray(dark)).rgb, int)
    on_mesh = np.isin(np.asarray(plain.seg), [CLASS_ID[k] for k in MESH_CLASSES])
    assert on_mesh.sum() > 50
    np.testing.assert_array_equal(got[~on_mesh], np.asarray(plain.rgb, int)[~on_mesh])
    assert (got[on_mesh].sum(-1) < np.asarray(plain.rgb, int)[on_mesh].sum(-1)).mean() > 0.9
    env = JetbotEnv(EnvConfig(max_geoms=g, max_triangles=mesh.capacity, image_size=16,
                              physics=PhysicsConfig.for_capacity(g)))
    params = make_params(scene, env.cfg)
    assert env.sample_appearance(params, jax.random.key(0)).rgb_scale.shape == (g + mesh.max_owners, 3)


def _mesh_ray_occupancy(model: mujoco.MjModel, origin, shape, res) -> np.ndarray:
    """Occupancy of the mesh geoms by MuJoCo's ray-mesh intersection (mj_rayMesh, the triangles themselves): a
    cell is occupied when the vertical chord of a mesh over its centre overlaps the band."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    occ = np.zeros(shape, bool)
    up, down = np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -1.0])
    for gid in np.flatnonzero(model.geom_type == mujoco.mjtGeom.mjGEOM_MESH):
        pos, rb = data.geom_xpos[gid], float(model.geom_rbound[gid])
        z0, z1 = pos[2] - rb - 1.0, pos[2] + rb + 1.0
        j0, i0 = np.floor((pos[:2] - rb - origin) / res).astype(int) - 1
        j1, i1 = np.ceil((pos[:2] + rb - origin) / res).astype(int) + 1
        for i in range(max(i0, 0), min(i1, shape[0])):
            for j in range(max(j0, 0), min(j1, shape[1])):
                x, y = origin[0] + (j + 0.5) * res, origin[1] + (i + 0.5) * res
                d_in = mujoco.mj_rayMesh(model, data, int(gid), np.array([x, y, z0]), up)
                if d_in < 0:
                    continue
                d_out = mujoco.mj_rayMesh(model, data, int(gid), np.array([x, y, z1]), down)
                occ[i, j] |= (z0 + d_in < OBSTACLE_HIGH_M) & (z1 - d_out > OBSTACLE_LOW_M)
    return occ


def test_ground_truth_occupancy_matches_mujoco_mesh_ray_casts(scene):
    """The meshes' band occupancy (legs, the table top over the free floor under it, seats, the plant) is what
    MuJoCo's ray casts into the same triangles give, and the navigable floor is the room minus the furniture."""
    floor, occ, mapg = floor_region(scene.geoms)
    no_mesh, occ_prims, _ = floor_region(scene.geoms.replace(mesh=None))
    model = mujoco.MjModel.from_xml_path(str(SCENE))
    ref = _mesh_ray_occupancy(model, np.array(mapg.origin), occ.shape, mapg.res)
    mesh_occ = occ & ~occ_prims
    assert ref.sum() > 400
    extra, missed = np.sum(mesh_occ & ~ref), np.sum(~mesh_occ & ref & ~occ_prims)
    assert extra + missed <= 0.005 * ref.sum(), (extra, missed)

    def cell(x, y):
        return int((y - mapg.origin[1]) / mapg.res), int((x - mapg.origin[0]) / mapg.res)

    body = np.array([-0.8, 0.6])  # the dining body's frame (yaw 20 deg), where the table's mesh was authored
    yaw = np.deg2rad(20.0)
    r2 = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    for local in ((0.5, 0.25), (-0.5, -0.25), (0.0, 0.0), (0.3, -0.1)):  # two legs, under the top (in the band)
        assert occ[cell(*(body + r2 @ np.array(local)))], local
    assert not occ[cell(*(body + r2 @ np.array((0.0, -1.4))))]  # open floor beyond the chair
    assert floor.sum() == no_mesh.sum()  # meshes inside the walls do not change the navigable floor


def test_walls_given_as_one_mesh_enclose_the_floor(tmp_path):
    """Tall closed meshes (four 2.5 m wall boxes merged into one inline mesh, no crossing inside the band): their
    cells are occupied by the winding rule, they enclose the plane floor, and the room validates."""
    from scenes.make_mesh_example import box, merge
    from scenes.validate import validate_scene

    v, f = merge([box((-2.1, -2.1, 0), (2.1, -2.0, 2.5)), box((-2.1, 2.0, 0), (2.1, 2.1, 2.5)),
                  box((-2.1, -2.0, 0), (-2.0, 2.0, 2.5)), box((2.0, -2.0, 0), (2.1, 2.0, 2.5))])
    fmt = " ".join(f"{x:g}" for x in v.ravel())
    path = tmp_path / "mesh_walls.xml"
    path.write_text(f"""<mujoco><asset><mesh name="shell" vertex="{fmt}" face="{' '.join(map(str, f.ravel()))}"/>
</asset><worldbody><light pos="0 0 2"/><geom type="plane" size="0 0 1"/>
<geom name="shell" type="mesh" mesh="shell"/><geom name="table_t" type="box" pos="0.5 0.5 0.4" size="0.3 0.3 0.4"/>
</worldbody></mujoco>""")
    scene = load_scene(path)
    floor, occ, mapg = floor_region(scene.geoms)
    free = floor & ~occ
    assert abs(free.sum() * mapg.res**2 - (16.0 - 0.36)) < 0.5  # 4 x 4 m inside the walls, minus the table
    c = (np.arange(mapg.size) + 0.5) * mapg.res
    x, y = mapg.origin[0] + c[None, :], mapg.origin[1] + c[:, None]
    wall = (np.maximum(np.abs(x), np.abs(y)) > 2.0) & (np.maximum(np.abs(x), np.abs(y)) < 2.1)
    assert occ[wall].all() and not floor[np.maximum(np.abs(x), np.abs(y)) > 2.2].any()
    assert "free floor" in validate_scene(path).format()


def _robot_contact(model: mujoco.MjModel, pose, robot_geom: int) -> float:
    data = mujoco.MjData(model)
    data.qpos[:3] = pose
    mujoco.mj_forward(model, data)
    plane = mujoco.mjtGeom.mjGEOM_PLANE  # the floor (the template has none; the robot rests on it)
    dists = [c.dist for c in data.contact[: data.ncon] if robot_geom in (c.geom1, c.geom2)
             and plane not in (model.geom_type[c.geom1], model.geom_type[c.geom2])]
    return min(dists) if dists else np.inf


def test_physics_mesh_boxes_collide_like_mujocos_hulls(scene):
    """The physics template's slots, filled with the meshes' collision shapes, against C MuJoCo's collision of
    the meshes' convex hulls: the robot's contact distance (clamped to the contact margin, beyond which neither
    reports one) on rings around every piece. The shapes approximate the hulls: never less conservative, within
    2 cm for the table and chairs (legs set in from the top: the hull tapers), 3 cm for the hexagonal stool (a
    cylinder round its corners) and 4 cm for the plant (its hull widens from the pot towards the foliage)."""
    from tvenet_jax.sim.jetbot import COLLISION_GEOM, JetbotConfig
    from tvenet_jax.sim.physics import PhysicsConfig, build_template, slot_params

    cfg = PhysicsConfig(box_slots=16, cylinder_slots=4, sphere_slots=1)
    tmpl, slot_ids = build_template(cfg, JetbotConfig())
    slots = slot_params(scene.geoms, cfg, scene.path, scene.mesh_colliders)
    tmpl.geom_pos[slot_ids], tmpl.geom_quat[slot_ids], tmpl.geom_size[slot_ids] = slots.pos, slots.quat, slots.size
    tmpl.geom_rbound[slot_ids], tmpl.geom_aabb[slot_ids] = slots.rbound, slots.aabb
    tmpl.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_MIDPHASE
    tmpl.geom_sameframe[slot_ids] = 0
    robot_t = mujoco.mj_name2id(tmpl, mujoco.mjtObj.mjOBJ_GEOM, COLLISION_GEOM)
    robot_f = mujoco.mj_name2id(scene.mj_model, mujoco.mjtObj.mjOBJ_GEOM, COLLISION_GEOM)
    margin = float(scene.mj_model.geom_margin[robot_f])
    names = ("plant_corner", "", "table_dining", "chair_1", "chair_2")  # geom order
    kinds = (G.CYLINDER, G.CYLINDER, G.BOX, G.BOX, G.BOX)
    tolerance = {"plant_corner": 0.04, "": 0.03, "table_dining": 0.02, "chair_1": 0.02, "chair_2": 0.02}
    assert len(scene.mesh_colliders) == len(names)
    checked = 0
    assert tuple(c[0] for c in scene.mesh_colliders) == kinds  # the plant pot and the hexagonal stool: cylinders
    for name, (_, pos, rot, size) in zip(names, scene.mesh_colliders, strict=True):
        half = size if size[2] > 0 else np.array([size[0], size[0], size[1]])
        worst = 0.0
        for k in range(8):
            a = 2 * np.pi * k / 8
            for reach in (0.05, 0.08, 0.1):
                d = rot[:2, :2] @ (np.array([np.cos(a), np.sin(a)]) * (half[:2] + reach))
                pose = (pos[0] + d[0], pos[1] + d[1], 0.3)
                want = min(_robot_contact(scene.mj_model, pose, robot_f), margin)
                got = min(_robot_contact(tmpl, pose, robot_t), margin)
                assert got <= want + 1e-3, (name, pose)  # the box is at least the hull
                worst = max(worst, want - got)
                checked += want < margin
        assert worst <= tolerance[name], (name, worst)
    assert checked >= 40


BAD = """<mujoco><asset>{asset}</asset><worldbody><geom type="plane" size="0 0 1"/>{body}</worldbody></mujoco>"""


@pytest.mark.parametrize("asset,body,expect", [
    ('<mesh name="m" file="broken.obj"/>', '<geom name="thing" type="mesh" mesh="m"/>',
     r"(?s)MuJoCo cannot compile.*mesh 'm' is read from .*broken\.obj: fix or re-export"),
    ('<texture name="t" type="2d" builtin="checker" width="8" height="8"/><material name="tx" texture="t"/>'
     '<mesh name="m" vertex="0 0 0 1 0 0 0 1 0 0 0 1"/>', '<geom name="vase" type="mesh" mesh="m" material="tx"/>',
     r"mesh geom 'vase' \(mesh 'm'\) uses the textured material 'tx'.*rgba"),
    ('<mesh name="m" vertex="0 0 0 1 0 0 0 1 0 0 0 1"/>',
     '<body name="cart"><freejoint/><geom type="mesh" mesh="m"/></body>', r"body 'cart' has joint.*static"),
])
def test_bad_mesh_input_names_the_file_or_geom(tmp_path, asset, body, expect):
    (tmp_path / "broken.obj").write_text("v 0 0 0\nv 1 0 0\nf 1 2 7\nthis is not an obj\n")
    path = tmp_path / "s.xml"
    path.write_text(BAD.format(asset=asset, body=body))
    with pytest.raises(SceneError, match=expect):
        load_scene(path)


def test_triangle_capacity_is_reported(scene):
    with pytest.raises(SceneError, match=r"5 mesh geoms have 1084 triangles \(1120 table rows: each geom starts at a "
                                         r"multiple of 32\) but the triangle table holds 512; the smallest triangle "
                                         r"capacity that holds it is 1152.*env.max_triangles"):
        load_scene(SCENE, triangles=512)
    assert load_scene(SCENE, triangles=2048).geoms.triangle_capacity == 2048
    from scenes.validate import validate_scene

    report = validate_scene(SCENE).format()
    assert "by type        box 5, mesh 5, plane 1" in report
    assert "5 mesh geoms, 1084 triangles: a triangle table of 1152 or more (env.max_triangles" in report


def test_training_folder_reports_the_triangle_table(tmp_path, monkeypatch):
    """train.run --set scenes.dir=DIR with mesh scenes: the triangle table they need is named, nothing is skipped."""
    import shutil

    from tvenet_jax.training import config as C
    from tvenet_jax.training.scene_set import ensure_scenes

    shutil.copytree(EX / "mesh_assets", tmp_path / "mesh_assets")
    for f in ("mesh_furniture.xml", "flat_a.xml"):
        shutil.copy(EX / f, tmp_path / f)
    cfg = C.apply_overrides(C.TrainConfig(), [f"scenes.dir={tmp_path}"]).validate()
    assert cfg.env.max_triangles == 0
    with pytest.raises(SceneError, match=r"1 of 2 scenes have mesh geoms that do not fit the triangle table of "
                                         r"env.max_triangles=0 \(mesh_furniture.xml needs 1152\); 1 fit\. Pass "
                                         r"--set env.max_triangles=1152"):
        ensure_scenes(cfg.scenes, "train", 2, tmp_path / "cache", 96, cfg.env.max_triangles)
    paths = ensure_scenes(cfg.scenes, "train", 2, tmp_path / "cache", 96, 1152)
    assert [p.name for p in paths] == ["flat_a.xml", "mesh_furniture.xml"]
    scenes = [load_scene(p, capacity=96, triangles=1152) for p in paths]
    stacked = G.stack_geoms([s.geoms for s in scenes])  # one batch: the primitive flat gets an empty table
    assert stacked.mesh.vert.shape == (2, 1152, 3, 3) and not np.asarray(stacked.mesh.valid[0]).any()
    # train.run sizes the table from the folder (the resolved config says so); a value set by hand is kept.
    from train.run import load_config

    assert load_config("debug", [f"scenes.dir={tmp_path}"]).env.max_triangles == 1152
    assert load_config("debug", [f"scenes.dir={tmp_path}", "env.max_triangles=2000"]).env.max_triangles == 2000
    assert load_config("debug", [f"scenes.dir={tmp_path}", "env.max_triangles=0"]).env.max_triangles == 0
    # ... and the map from the largest apartment (flat_a, 9.1 x 7.1 m, does not fit debug's 128 cells of 5 cm)
    from tvenet_jax.training.scene_set import map_cells_needed, map_multiple

    cfg = load_config("debug", [f"scenes.dir={tmp_path}"])
    import tvenet_jax.sim.scene_loader as SL

    loaded = []
    monkeypatch.setattr(SL, "load_scene", lambda p, **kw: loaded.append(p.name) or load_scene(p, **kw))
    need = map_cells_needed(tmp_path, cfg.maps.res, map_multiple(cfg.nets.global_policy.map_size))
    assert sorted(loaded) == ["flat_a.xml", "mesh_furniture.xml"]  # a flat folder serves train and val: loaded once
    monkeypatch.undo()
    assert cfg.maps.map_size == need > 128 and need % cfg.nets.global_policy.map_size == 0
    assert load_config("debug", [f"scenes.dir={tmp_path}", "maps.map_size=128"]).maps.map_size == 128


@pytest.mark.slow
def test_evaluate_frontier_covers_the_mesh_scene(tmp_path):
    from train.evaluate import main

    out = tmp_path / "eval"
    assert main(["--agent", "frontier", "--scene", str(SCENE), "--episodes", "1", "--steps", "20", "--every", "10",
                 "--image-size", "32", "--no-png", "--out", str(out)]) == 0
    import json

    report = json.loads((out / "metrics.json").read_text())
    assert report["settings"]["max_triangles"] == 1152 and report["settings"]["max_geoms"] == 16
    assert report["per_episode"][0]["coverage_m2"] > 1.0
