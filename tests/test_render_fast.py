"""The fast column ray caster (render/fast.py) against the reference ray caster (render/raycast.py)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tvenet_jax.render import render_view
from tvenet_jax.render.fast import render_fast, supports_fast_path
from tvenet_jax.render.raycast import render, yaw_camera_rot
from tvenet_jax.sim.geoms import BOX
from tvenet_jax.sim.scene_loader import load_scene

SIZE = 48
CAP = 160


def _views(scene, n, seed):
    """n random views (cam float[n, 3], yaw float[n], hfov float[n]) from reachable points of the scene."""
    from tvenet_jax.sim.spawn import spawn_points

    rng = np.random.default_rng(seed)
    xy, count = spawn_points(scene, 0.1, 4 * n, seed)
    xy = xy[rng.integers(0, max(int(count), 1), n)]
    cam = np.concatenate([xy, 0.21 + rng.uniform(-0.02, 0.02, (n, 1))], axis=1).astype(np.float32)
    yaw = rng.uniform(-np.pi, np.pi, n).astype(np.float32)
    hfov = np.deg2rad(90.0 + rng.uniform(-5.0, 5.0, n)).astype(np.float32)
    return cam, yaw, hfov


def _both(scene, views, seed, chunk=16, size=SIZE, outputs="rgb_depth_seg"):
    """(reference, fast) RenderOut batches over the views, with random colour and light scales."""
    rng = np.random.default_rng(seed)
    g = jax.tree_util.tree_map(jnp.asarray, scene.geoms)
    lights = jax.tree_util.tree_map(jnp.asarray, scene.lights)
    lights = lights.replace(diffuse=lights.diffuse * np.float32(rng.uniform(0.7, 1.3)))
    scale = jnp.asarray(1.0 + 0.15 * rng.uniform(-1, 1, (g.capacity, 3)), jnp.float32)

    def one(fn, c, y, h, **kw):
        return fn(g, lights, c, yaw_camera_rot(y), h, size=size, far=10.0, chunk=chunk, rgb_scale=scale, **kw)

    ref = jax.jit(jax.vmap(lambda c, y, h: one(render, c, y, h)))(*views)
    fast = jax.jit(jax.vmap(lambda c, y, h: one(render_fast, c, y, h, outputs=outputs)))(*views)
    return ref, fast


def _agree(ref, fast, rgb=True, seg=True):
    depth_ok = np.abs(np.asarray(ref.depth) - np.asarray(fast.depth)) <= 1e-3
    assert depth_ok.mean() >= 0.999, depth_ok.mean()
    if seg:
        seg_ok = np.asarray(ref.seg) == np.asarray(fast.seg)
        assert seg_ok.mean() >= 0.999, seg_ok.mean()
    if rgb:
        diff = np.abs(np.asarray(ref.rgb, np.int32) - np.asarray(fast.rgb, np.int32)).max(-1)
        assert (diff <= 2).mean() >= 0.99, (diff <= 2).mean()


@pytest.fixture(scope="module")
def apartments(generated_apartments):
    return generated_apartments(3, CAP)


def test_fast_matches_reference_on_generated_apartments(apartments):
    for i, scene in enumerate(apartments):
        assert supports_fast_path(scene.geoms)
        views = _views(scene, 6, seed=i)
        ref, fast = _both(scene, views, seed=i)
        _agree(ref, fast)


def test_chunking_is_exact(apartments):
    """Small chunks (several nearest-first passes, early exit) give the single-pass picture."""
    scene = apartments[1]
    views = _views(scene, 4, seed=7)
    _, one_pass = _both(scene, views, seed=7, chunk=CAP)
    _, chunked = _both(scene, views, seed=7, chunk=4)
    np.testing.assert_array_equal(np.asarray(one_pass.seg), np.asarray(chunked.seg))
    np.testing.assert_allclose(np.asarray(one_pass.depth), np.asarray(chunked.depth), atol=1e-6)
    np.testing.assert_array_equal(np.asarray(one_pass.rgb), np.asarray(chunked.rgb))


def test_output_modes(apartments):
    scene = apartments[0]
    views = _views(scene, 3, seed=3)
    _, full = _both(scene, views, seed=3)
    _, ds = _both(scene, views, seed=3, outputs="depth_seg")
    _, rd = _both(scene, views, seed=3, outputs="rgb_depth")
    np.testing.assert_array_equal(np.asarray(ds.depth), np.asarray(full.depth))
    np.testing.assert_array_equal(np.asarray(ds.seg), np.asarray(full.seg))
    assert not np.asarray(ds.rgb).any()
    np.testing.assert_array_equal(np.asarray(rd.rgb), np.asarray(full.rgb))
    assert not np.asarray(rd.seg).any()


def test_hand_written_room_with_sphere_and_cylinders(parity_room):
    scene = load_scene(parity_room, capacity=64)
    xy = np.array([[0.0, 0.0], [-1.5, 1.0], [0.5, -1.5], [-0.3, -0.6]], np.float32)
    yaw = np.array([0.3, -0.8, 2.0, -2.2], np.float32)  # the last looks at the plant (cylinder + sphere)
    cam = np.concatenate([xy, np.full((4, 1), 0.21, np.float32)], axis=1)
    ref, fast = _both(scene, (cam, yaw, np.full(4, np.pi / 2, np.float32)), seed=0, size=64)
    _agree(ref, fast)


def test_odd_size_and_env_default(small_env, parity_room):
    """An odd image size (a row with a horizontal ray) and the env's default method; reference by method name."""
    scene = load_scene(parity_room, capacity=64)
    g, lights = scene.geoms, scene.lights
    cam, rot = jnp.array([0.2, 0.1, 0.21]), yaw_camera_rot(jnp.float32(0.5))
    kw = dict(size=33, far=10.0, chunk=8)
    ref = render_view(g, lights, cam, rot, jnp.float32(1.5), method="reference", **kw)
    fast = render_view(g, lights, cam, rot, jnp.float32(1.5), **kw)
    _agree(jax.tree_util.tree_map(lambda x: x[None], ref), jax.tree_util.tree_map(lambda x: x[None], fast))
    assert small_env.cfg.render_method == "fast" and small_env.cfg.render_outputs == "rgb_depth_seg"
    with pytest.raises(ValueError):
        render_view(g, lights, cam, rot, jnp.float32(1.5), method="opengl", **kw)


def test_supports_fast_path_flags_tilted_geoms(parity_room):
    scene = load_scene(parity_room, capacity=64)
    assert supports_fast_path(scene.geoms)
    rot = np.asarray(scene.geoms.rot).copy()
    i = int(np.flatnonzero(np.asarray(scene.geoms.valid))[0])
    c, s = np.cos(0.3), np.sin(0.3)
    rot[i] = rot[i] @ np.array([[1, 0, 0], [0, c, -s], [0, s, c]], np.float32)  # tilt about local x
    assert not supports_fast_path(scene.geoms.replace(rot=rot))


def test_cutting_unused_light_slots_keeps_the_pictures(apartments):
    """`sim.batch.fit_light_slots`: the set's light slots cut to its most lit scene's count (the loader keeps
    MAX_LIGHTS), pixel for pixel the same batched render."""
    from tvenet_jax.sim.batch import fit_light_slots, make_params, stack_params
    from tvenet_jax.sim.env import EnvConfig, JetbotEnv, default_randomization

    cfg = EnvConfig(image_size=SIZE, max_geoms=CAP)
    full = [make_params(s, cfg, randomization=default_randomization(), seed=i) for i, s in enumerate(apartments)]
    cut = fit_light_slots(full)
    counts = [int(p.lights.valid.sum()) for p in full]
    assert all(p.lights.valid.shape == (max(counts),) for p in cut) and max(counts) < full[0].lights.valid.shape[0]
    env = JetbotEnv(cfg)
    keys = jax.random.split(jax.random.PRNGKey(3), 2 * len(full))

    def frames(params):
        p = jax.tree_util.tree_map(jnp.asarray, stack_params([params[i % len(params)] for i in range(len(keys))]))
        return jax.jit(jax.vmap(env.reset))(p, keys).obs

    a, b = frames(full), frames(cut)
    for name in ("rgb", "depth", "seg"):
        np.testing.assert_array_equal(np.asarray(getattr(a, name)), np.asarray(getattr(b, name)), err_msg=name)


def test_the_cpus_two_pass_nearest_slot_is_argmins():
    """The CPU's chunk reduction (min, then the lowest slot at that depth) gives argmin's depth and slot, ties
    (the lower slot wins, as the reference's in-order scan) and pixels that hit nothing included."""
    from tvenet_jax.render.fast import _first_min_argmin, _first_min_two_passes

    rng = np.random.default_rng(0)
    t = rng.choice(np.array([0.5, 1.0, 1.5, 2.0, np.inf], np.float32), size=(64, 64, 16))  # many ties
    t[0] = np.inf  # a row that hits nothing
    slots = jnp.asarray(np.sort(rng.choice(150, 16, replace=False)), jnp.int32)
    want = jax.jit(_first_min_argmin)(jnp.asarray(t), slots)
    got = jax.jit(_first_min_two_passes)(jnp.asarray(t), slots)
    for a, b in zip(got, want, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert (np.asarray(want[1])[0] == int(slots[0])).all()


def _render_kernels(scene, views, size, geoms=None):
    """{kernel: RenderOut batch} of the fast path with the XLA chunk scan and the (interpreted) Pallas kernel."""
    g = jax.tree_util.tree_map(jnp.asarray, scene.geoms if geoms is None else geoms)
    lights = jax.tree_util.tree_map(jnp.asarray, scene.lights)
    out = {}
    for kernel in ("xla", "pallas"):
        fn = jax.vmap(lambda c, y, h, k=kernel: render_fast(g, lights, c, yaw_camera_rot(y), h, size=size, chunk=8,
                                                            kernel=k))
        out[kernel] = jax.jit(fn)(*views)
    return out


def test_the_pallas_nearest_hit_kernel_gives_the_xla_pictures(apartments):
    """`render.nearest_kernel` (Pallas, interpreted on the CPU) against the XLA chunk scan, pixel for pixel, on
    generated apartments; 40^2 is not a multiple of the kernel's tile (padded rows and columns)."""
    for i, scene in enumerate(apartments[:2]):
        views = _views(scene, 3, seed=20 + i)
        out = _render_kernels(scene, views, size=40 if i else SIZE)
        for name in ("rgb", "depth", "seg"):
            np.testing.assert_array_equal(np.asarray(getattr(out["pallas"], name)),
                                          np.asarray(getattr(out["xla"], name)), err_msg=name)
        assert (np.asarray(out["xla"].seg) > 0).mean() > 0.5  # the views see the apartment


def test_the_pallas_kernel_breaks_depth_ties_to_the_lower_slot(apartments):
    """A wall duplicated into a later slot ties at every pixel it covers: both paths keep the lower slot (the
    reference's in-order scan), wherever the nearest-first order puts the copy."""
    scene = apartments[0]
    g = scene.geoms
    valid = np.asarray(g.valid)
    src = int(np.flatnonzero(valid & (np.asarray(g.type) == BOX))[0])  # the first valid box
    dst = int(np.flatnonzero(~valid & (np.arange(valid.size) > src) & (np.asarray(g.type) == BOX))[0])  # a free one
    fields = {k: np.asarray(getattr(g, k)).copy() for k in ("type", "pos", "rot", "size", "valid", "seg", "rgb")}
    for v in fields.values():
        v[dst] = v[src]
    fields["seg"][dst] = fields["seg"].max() + 1  # tell the copy apart in the picture
    dup = g.replace(**fields)
    cam = np.asarray(g.pos)[src, :2]
    views = (np.array([[cam[0] + 1.0, cam[1], 0.21], [cam[0], cam[1] + 1.0, 0.21]], np.float32),
             np.array([np.pi, -np.pi / 2], np.float32), np.full(2, np.pi / 2, np.float32))
    out = _render_kernels(scene, views, size=SIZE, geoms=dup)
    seg = {k: np.asarray(o.seg) for k, o in out.items()}
    np.testing.assert_array_equal(seg["pallas"], seg["xla"])
    assert not (seg["pallas"] == fields["seg"][dst]).any()


def test_the_pallas_shading_kernel_gives_the_xla_colours(apartments):
    """`render.shading_kernel` (interpreted on the CPU: the Gouraud vertices, the texel and the lighting in one
    kernel) against `shade_gl`'s XLA stages, with colour and light randomisation: the same arithmetic in the same
    order, so the same bytes here (a GPU's exp / log may round differently: the bar is the parity tests' 1/255)."""
    scene = apartments[2]
    views = _views(scene, 3, seed=31)
    rng = np.random.default_rng(31)
    g = jax.tree_util.tree_map(jnp.asarray, scene.geoms)
    lights = jax.tree_util.tree_map(jnp.asarray, scene.lights)
    lights = lights.replace(diffuse=lights.diffuse * np.float32(rng.uniform(0.7, 1.3)))
    scale = jnp.asarray(1.0 + 0.15 * rng.uniform(-1, 1, (g.capacity, 3)), jnp.float32)
    out = {}
    for k in ("xla", "pallas"):
        fn = jax.vmap(lambda c, y, h, k=k: render_fast(g, lights, c, yaw_camera_rot(y), h, size=SIZE, chunk=8,
                                                       rgb_scale=scale, shade_kernel=k))
        out[k] = np.asarray(jax.jit(fn)(*views).rgb, np.int32)
    diff = np.abs(out["pallas"] - out["xla"])
    assert diff.max() <= 1 and (diff == 0).mean() >= 0.999, (diff.max(), (diff == 0).mean())
    assert out["xla"].std() > 10  # lit, textured pictures


def test_the_pallas_shading_kernel_on_every_shape_and_texture_layout():
    """`shading_kernel.shade_pixels` (interpreted) against `shade_gl`'s XLA stages on synthetic hits that cover what
    generated apartments lack: planes with camera-following grids, spheres, ellipsoids, cylinder caps, every UV
    layout, several box tessellations, random materials, textures and rotations."""
    from tvenet_jax.render.shading import shade_gl
    from tvenet_jax.sim.geoms import CYLINDER, ELLIPSOID, PLANE, SPHERE

    scene = load_scene("tests/data/parity_room.xml", capacity=64)
    g = jax.tree_util.tree_map(np.asarray, scene.geoms)
    rng = np.random.default_rng(7)
    cap = g.type.shape[0]
    types = np.array([BOX, PLANE, CYLINDER, SPHERE, ELLIPSOID, BOX, CYLINDER, PLANE])[np.arange(cap) % 8]
    rot = np.linalg.qr(rng.normal(size=(cap, 3, 3)))[0].astype(np.float32)
    size = rng.uniform(0.2, 1.5, (cap, 3)).astype(np.float32)
    tess = np.zeros((cap, 6), np.float32)
    tess[types == BOX, 0] = rng.integers(1, 5, (types == BOX).sum())
    planes = types == PLANE
    tess[planes] = np.concatenate([rng.uniform(-0.5, 0.5, (planes.sum(), 2)), rng.uniform(0.2, 1.0, (planes.sum(), 2)),
                                   rng.choice([0.0, 2.0], (planes.sum(), 2))], 1)
    uv = np.stack([rng.uniform(0.5, 3.0, cap), rng.uniform(0.5, 3.0, cap), np.arange(cap) % 8], 1).astype(np.float32)
    g = g.replace(type=types.astype(np.int32), rot=rot, size=size, tess=tess, uv=uv,
                  pos=rng.uniform(-3, 3, (cap, 3)).astype(np.float32),
                  rgb=rng.uniform(0.1, 1.0, (cap, 3)).astype(np.float32),
                  tex=rng.uniform(0.0, 1.0, g.tex.shape).astype(np.float32),
                  specular=rng.uniform(0, 1, cap).astype(np.float32),
                  shininess=rng.uniform(0, 1, cap).astype(np.float32),
                  emission=rng.uniform(0, 0.3, cap).astype(np.float32))
    r = 4096
    safe = rng.integers(0, cap, r)
    local = rng.uniform(-1, 1, (r, 3))
    local[: r // 4, 2] = np.sign(local[: r // 4, 2])  # on a cylinder's caps (and box faces)
    half = np.where((types[safe] == CYLINDER)[:, None], size[safe][:, [0, 0, 1]], size[safe])
    p = g.pos[safe] + np.einsum("rij,rj->ri", rot[safe], local * half)
    n = rng.normal(size=(r, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    hit = rng.uniform(size=r) < 0.9
    lights = jax.tree_util.tree_map(jnp.asarray, scene.lights)
    args = (jax.tree_util.tree_map(jnp.asarray, g), lights, jnp.asarray(safe, jnp.int32), jnp.asarray(hit),
            tuple(jnp.asarray(p[:, k], jnp.float32) for k in range(3)),
            tuple(jnp.asarray(n[:, k], jnp.float32) for k in range(3)), jnp.array([0.3, -0.2, 0.25]),
            jnp.array([0.6, 0.8, 0.0]))
    scale = jnp.asarray(rng.uniform(0.8, 1.2, (cap, 3)), jnp.float32)
    out = {k: np.asarray(jax.jit(lambda *a, k=k: shade_gl(*a, rgb_scale=scale, kernel=k))(*args), np.int32)
           for k in ("xla", "pallas")}
    diff = np.abs(out["pallas"] - out["xla"])
    assert diff.max() <= 1 and (diff == 0).mean() >= 0.999, (diff.max(), (diff == 0).mean())
    assert out["xla"][hit].std() > 20 and (out["xla"][~hit] == 0).all()


def test_the_pallas_kernels_lower_for_a_cuda_gpu(apartments, monkeypatch):
    """Both kernels pass Pallas's Triton lowering (power-of-two blocks, supported primitives) and the Triton
    module's verifier (operand types, which the GPU checks when it parses the module), checked from the CPU by
    lowering the batched render for the "cuda" platform: what CI can check of the GPU path without a GPU."""
    from jax._src.pallas.triton import lowering as triton_lowering

    lower, verified = triton_lowering.lower_jaxpr_to_triton_module, []

    def lower_and_verify(*args, **kwargs):
        result = lower(*args, **kwargs)
        result.module.operation.verify()  # raises with the failing op
        verified.append(True)
        return result

    monkeypatch.setattr(triton_lowering, "lower_jaxpr_to_triton_module", lower_and_verify)
    scene = apartments[0]
    g = jax.tree_util.tree_map(jnp.asarray, scene.geoms)
    lights = jax.tree_util.tree_map(jnp.asarray, scene.lights)
    views = tuple(jnp.asarray(v) for v in _views(scene, 2, seed=5))
    fn = jax.jit(jax.vmap(lambda c, y, h: render_fast(g, lights, c, yaw_camera_rot(y), h, size=SIZE, chunk=8,
                                                      kernel="pallas", shade_kernel="pallas")))
    hlo = fn.trace(*views).lower(lowering_platforms=("cuda",)).as_text()
    for name in ("nearest_extrusions", "shade_pixels"):
        assert name in hlo, name
    assert len(verified) == 2


def test_auto_picks_the_kernels_for_one_gpu_only(monkeypatch):
    """"auto": the kernels on one GPU; XLA with several devices (the SPMD partitioner cannot split a Pallas call
    over the sharded envs) and on the CPU backend. Lowered for a CUDA GPU from here, the program has the kernels
    exactly when `auto_uses_kernels` says so; "pallas" always asks for them."""
    from tvenet_jax.render import fast

    assert fast.auto_uses_kernels("gpu", 1)
    assert not fast.auto_uses_kernels("gpu", 2) and not fast.auto_uses_kernels("cpu", 1)
    scene = load_scene("tests/data/parity_room.xml", capacity=64)
    g, lights = scene.geoms, scene.lights
    seen = []
    for k, allowed in (("auto", True), ("auto", False), ("pallas", False)):
        monkeypatch.setattr(fast, "auto_uses_kernels", lambda backend, count, a=allowed: a)
        fast.render_fast.clear_cache()
        fn = jax.jit(lambda c, k=k: render_fast(g, lights, c, yaw_camera_rot(jnp.float32(0.3)), jnp.float32(1.5),
                                                size=32, kernel=k, shade_kernel=k))
        hlo = fn.trace(jnp.array([0.0, 0.0, 0.21])).lower(lowering_platforms=("cuda",)).as_text()
        seen.append(("nearest_extrusions" in hlo, "shade_pixels" in hlo))
    fast.render_fast.clear_cache()
    assert seen == [(True, True), (False, False), (True, True)], seen


def test_render_ab_names_a_typo_before_running_anything():
    from tvenet_jax.bench import render_ab

    with pytest.raises(SystemExit, match="render_kernl=xla.*not field=value"):
        render_ab.main(["--variant", "render_kernl=xla"])


@pytest.mark.slow
def test_render_ab_times_variants_and_compares_their_pictures(capsys):
    """`bench.render_ab`: two kernel variants, each in its own process, report frames/s and identical pictures."""
    from tvenet_jax.bench import render_ab

    render_ab.main(["--envs", "2", "--image-size", "16", "--steps", "1", "--repeats", "1", "--scenes", "1",
                    "--variant", "render_kernel=xla", "--variant", "render_kernel=pallas,shade_kernel=pallas"])
    out = capsys.readouterr().out
    assert out.count("frames/s") == 2, out
    for k in ("rgb", "depth", "seg"):
        assert f"{k} max |diff| 0, values differing 0.00e+00" in out, out
