"""The JAX ray caster against MuJoCo's own OpenGL renderer."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tvenet_jax.render import render_view
from tvenet_jax.render.raycast import yaw_camera_rot
from tvenet_jax.sim.scene_loader import load_scene

POSES = [(0.0, 0.0, 0.3), (-1.5, 1.0, -0.8), (0.5, -1.5, 2.0), (1.8, -1.6, 2.4), (-2.0, -1.5, 0.9)]


def _jax_view(scene, pose, size, method="fast"):
    from tvenet_jax.sim.jetbot import JetbotConfig

    cfg = JetbotConfig()
    cam = jnp.array(
        [pose[0] + cfg.cam_forward * np.cos(pose[2]), pose[1] + cfg.cam_forward * np.sin(pose[2]), cfg.cam_height]
    )
    return render_view(
        scene.geoms,
        scene.lights,
        cam,
        yaw_camera_rot(jnp.float32(pose[2])),
        jnp.float32(np.deg2rad(cfg.hfov_deg)),
        size=size,
        far=30.0,
        method=method,
    )


def _parity(path, poses, size=64, method="fast"):
    gl_mod = pytest.importorskip("tvenet_jax.render.gl")
    scene = load_scene(path)
    gl = gl_mod.GLRenderer(scene.mj_model, size)
    errs, seg_ok = [], []
    for pose in poses:
        ref = gl.render(pose)
        out = _jax_view(scene, pose, size, method)
        errs.append(np.abs(np.asarray(out.depth) - ref["depth"]).ravel())
        seg_ok.append((np.asarray(out.seg) == ref["seg"]).ravel())
    gl.close()
    err = np.concatenate(errs)
    return float(np.median(err)), float(np.mean(err < 0.05)), float(np.mean(np.concatenate(seg_ok)))


@pytest.mark.parametrize("method", ["fast", "reference"])
def test_depth_and_segmentation_match_opengl(parity_room, method):
    median, within5, seg = _parity(parity_room, POSES, method=method)
    assert median < 0.01
    assert within5 >= 0.98
    assert seg >= 0.98


def test_generated_scenes_match_opengl(tmp_path):
    gen = pytest.importorskip("scenes.generate")
    from scenes.mjcf import write_scene

    rng = np.random.default_rng(0)
    for seed in range(2):
        spec = gen.sample_spec(seed, "val", gen.GenConfig(min_rooms=2, max_rooms=3))
        path = write_scene(spec, tmp_path)
        from tvenet_jax.sim.env import EnvConfig
        from tvenet_jax.sim.spawn import spawn_points

        xy, _ = spawn_points(load_scene(path), EnvConfig().robot.radius, 8, seed)
        poses = [(x, y, rng.uniform(-np.pi, np.pi)) for x, y in xy[:4]]
        median, within5, seg = _parity(path, poses)
        assert median < 0.01 and within5 >= 0.98 and seg >= 0.98, (seed, median, within5, seg)


def test_invalid_slots_are_invisible(parity_room):
    scene = load_scene(parity_room)
    pose = (0.0, 0.0, 0.0)  # looking at wall_0 (+x)
    base = _jax_view(scene, pose, 16)
    wall = int(np.flatnonzero(np.asarray(scene.geoms.seg) == 2)[0])
    hidden = scene.geoms.replace(valid=scene.geoms.valid.copy())
    hidden.valid[wall] = False
    out = _jax_view(scene.__class__(**{**scene.__dict__, "geoms": hidden}), pose, 16)
    assert np.asarray(out.depth)[8, 8] > np.asarray(base.depth)[8, 8] + 1.0  # sees through to the next wall
    assert 2.4 < float(np.asarray(base.depth)[8, 8]) < 2.5


def test_batched_render_over_different_scenes(parity_room):
    from tvenet_jax.sim.geoms import stack_geoms

    a = load_scene(parity_room, capacity=32)
    b_geoms = a.geoms.replace(pos=a.geoms.pos + np.array([0.3, 0.0, 0.0], np.float32))
    geoms = jax.tree_util.tree_map(jnp.asarray, stack_geoms([a.geoms, b_geoms]))
    lights = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), a.lights)
    cam = jnp.array([[0.0, 0.0, 0.26], [0.0, 0.0, 0.26]])
    rot = jax.vmap(yaw_camera_rot)(jnp.zeros(2))
    fn = jax.vmap(lambda g, l, c, r: render_view(g, l, c, r, jnp.float32(np.pi / 2), size=16, far=30.0))
    out = fn(geoms, lights, cam, rot)
    assert out.rgb.shape == (2, 16, 16, 3) and out.rgb.dtype == jnp.uint8
    d = np.asarray(out.depth)
    np.testing.assert_allclose(d[1, 8, 8] - d[0, 8, 8], 0.3, atol=1e-4)


def test_lighting_is_one_pass_over_the_points(parity_room):
    """`shading.vertex_light` sums its light slots without a loop primitive, so XLA can fuse them into one pass
    over the points (a `lax.scan` re-read and re-wrote the light sums once per light: 8.8 % of an H200's render
    at 1,024 envs). The sums still follow the slot order: a scene whose second slot is switched off lights like
    the same scene with one slot."""
    from tvenet_jax.render.shading import LIGHT_SLOT_FIELDS, vertex_light

    lights = jax.tree_util.tree_map(jnp.asarray, load_scene(parity_room).lights)
    p = jnp.asarray(np.random.default_rng(0).uniform(-2.0, 2.0, (3, 64)), jnp.float32)
    n = jnp.broadcast_to(jnp.array([0.0, 0.0, 1.0])[:, None], p.shape)
    eye, fwd, shin = jnp.array([0.0, 0.0, 0.3]), jnp.array([1.0, 0.0, 0.0]), jnp.full((64,), 0.5)
    jaxpr = jax.make_jaxpr(vertex_light)(lights, p, n, eye, fwd, shin)
    loops = [e.primitive.name for e in jaxpr.jaxpr.eqns if e.primitive.name in ("scan", "while")]
    assert not loops, loops
    two = lights.replace(**{f: getattr(lights, f)[:2] for f in LIGHT_SLOT_FIELDS})
    two = two.replace(valid=two.valid.at[1].set(False))
    one = lights.replace(**{f: getattr(lights, f)[:1] for f in LIGHT_SLOT_FIELDS})
    for a, b in zip(vertex_light(two, p, n, eye, fwd, shin), vertex_light(one, p, n, eye, fwd, shin), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_shading_folds_each_vertex_into_the_colour_as_the_batched_formula(parity_room):
    """`shade_gl` lights the three Gouraud vertices one at a time and adds each into the pixel's colour (no
    [3 channels, 3 vertices, R] light sums in memory); the colours are those of the plain formula over the batch of
    vertices, and the GPU's written-out rotation is the einsum."""
    from tvenet_jax.render import shading

    scene = load_scene(parity_room)
    geoms = jax.tree_util.tree_map(jnp.asarray, scene.geoms)
    lights = jax.tree_util.tree_map(jnp.asarray, scene.lights)
    rng = np.random.default_rng(1)
    r = 4096
    valid = np.flatnonzero(np.asarray(geoms.valid))
    safe = jnp.asarray(rng.choice(valid, r), jnp.int32)
    hit = jnp.asarray(rng.uniform(size=r) < 0.9)
    p = jnp.asarray(np.asarray(geoms.pos)[np.asarray(safe)].T + rng.normal(0.0, 0.3, (3, r)), jnp.float32)
    n = rng.normal(size=(3, r))
    n = jnp.asarray(n / np.linalg.norm(n, axis=0), jnp.float32)
    eye, fwd = jnp.array([0.1, -0.2, 0.3]), jnp.array([0.6, 0.8, 0.0])

    def batched(safe, hit, p, n):
        loc = shading._local(geoms, safe, p)
        verts, w, tess = shading._gouraud_vertices(geoms, safe, loc, eye)
        vp = jnp.where(tess, verts, p[None]).transpose(1, 0, 2)  # [3, 3 vertices, R]
        amb, spc = shading.vertex_light(lights, vp, jnp.broadcast_to(n[:, None], vp.shape), eye, fwd,
                                        geoms.shininess[safe][None])
        vc = jnp.clip(geoms.rgb[safe].T[:, None] * (geoms.emission[safe] + amb) + geoms.specular[safe] * spc, 0, 1)
        col = w[0] * vc[:, 0] + w[1] * vc[:, 1] + w[2] * vc[:, 2]
        color = jnp.where(hit[None], jnp.clip(col * shading.texture(geoms, safe, loc), 0.0, 1.0), 0.0)
        return jnp.round(color * 255.0).astype(jnp.uint8).T

    got = jax.jit(lambda *a: shading.shade_gl(geoms, lights, *a, eye, fwd))(safe, hit, tuple(p), tuple(n))
    want = jax.jit(batched)(safe, hit, p, n)
    diff = np.abs(np.asarray(got, np.int32) - np.asarray(want, np.int32))
    assert diff.max() <= 1 and (diff > 0).mean() < 1e-3, (diff.max(), (diff > 0).mean())
    assert np.asarray(got)[np.asarray(hit)].max() > 0  # lit, not black

    rot = jnp.asarray(np.asarray(geoms.rot)[np.asarray(safe)])
    v = jnp.asarray(rng.normal(size=(3, 3, r)), jnp.float32)
    np.testing.assert_allclose(np.asarray(shading._rotate_written_out(rot, v)),
                               np.asarray(jnp.einsum("rck,vkr->vcr", rot, v)), rtol=1e-5, atol=1e-6)
