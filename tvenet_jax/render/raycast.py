"""Batched, jittable ray-cast renderer for scenes of boxes, cylinders, spheres, ellipsoids and a floor plane.

One function, `render`, turns a padded `SceneGeoms` table, the lights and a camera pose into RGB, planar depth and
semantic segmentation. It is pure JAX (no OpenGL, no Warp), so it vmaps over a batch of different apartments and
runs inside the training `jit` on CPU or GPU. Rays are intersected analytically with every geom in its local frame;
the geom axis is scanned in chunks so memory stays O(pixels x chunk). Shading is MuJoCo's OpenGL lighting
(`render.shading`: per-vertex on MuJoCo's tessellation, spotlights, headlight, specular, its texture coordinates).
"""

from __future__ import annotations

import functools

import flax.struct
import jax
import jax.numpy as jnp

from tvenet_jax.render.shading import Lights, shade_gl
from tvenet_jax.sim.geoms import (
    BOX,
    CYLINDER,
    ELLIPSOID,
    PLANE,
    SPHERE,
    SceneGeoms,
    ellipsoid_radii,
    type_ranges,
)

_INF = 1e9
_EPS = 1e-6


@flax.struct.dataclass
class RenderOut:
    """rgb uint8[S, S, 3]; depth float32[S, S] planar metres (far where nothing is hit); seg int32[S, S]."""

    rgb: jnp.ndarray
    depth: jnp.ndarray
    seg: jnp.ndarray


def camera_rays(size: int, hfov: jnp.ndarray) -> jnp.ndarray:
    """Unnormalised body-frame ray directions float32[S*S, 3] with unit forward component (so t = planar depth)."""
    f = (size / 2.0) / jnp.tan(hfov / 2.0)
    c = jnp.arange(size, dtype=jnp.float32) + 0.5 - size / 2.0
    v, u = jnp.meshgrid(c, c, indexing="ij")
    d = jnp.stack([jnp.ones_like(u), -u / f, -v / f], axis=-1)
    return d.reshape(-1, 3)


def table_rays(size: int, rays: jnp.ndarray) -> jnp.ndarray:
    """A per-pixel ray table float[S, S, 3] (body frame, forward > 0) as `camera_rays` returns rays: float32[S*S, 3]
    scaled to unit forward component (so t = planar depth)."""
    if rays.shape != (size, size, 3):
        raise ValueError(f"rays must be float[{size}, {size}, 3] (the image size), got {rays.shape}")
    rays = rays.astype(jnp.float32)
    return (rays / rays[..., :1]).reshape(-1, 3)


def _safe_dir(d):
    return jnp.where(jnp.abs(d) < _EPS, jnp.where(d < 0, -_EPS, _EPS), d)


def _hit_box(o, d, size):
    """Slab test. o, d float[R, 3] local; size float[3] half-extents. Returns (t float[R], normal float[R, 3])."""
    inv = 1.0 / _safe_dir(d)
    t1 = (-size - o) * inv
    t2 = (size - o) * inv
    tn = jnp.minimum(t1, t2)
    t_enter = jnp.max(tn, axis=-1)
    t_exit = jnp.min(jnp.maximum(t1, t2), axis=-1)
    t = jnp.where((t_exit >= t_enter) & (t_enter > _EPS), t_enter, _INF)
    axis = jnp.argmax(tn, axis=-1)
    n = jax.nn.one_hot(axis, 3) * -jnp.sign(jnp.take_along_axis(d, axis[:, None], axis=-1))
    return t, n


def _hit_cylinder(o, d, size):
    """Cylinder about local z: side (quadratic in xy) and caps; size (radius, half-height, -)."""
    r, h = size[0], size[1]
    a = d[:, 0] ** 2 + d[:, 1] ** 2
    b = 2.0 * (o[:, 0] * d[:, 0] + o[:, 1] * d[:, 1])
    c = o[:, 0] ** 2 + o[:, 1] ** 2 - r**2
    disc = b * b - 4 * a * c
    t_side = (-b - jnp.sqrt(jnp.maximum(disc, 0.0))) / jnp.maximum(2 * a, _EPS)
    z_side = o[:, 2] + t_side * d[:, 2]
    t_side = jnp.where((disc > 0) & (a > _EPS) & (t_side > _EPS) & (jnp.abs(z_side) <= h), t_side, _INF)
    dz = _safe_dir(d[:, 2])
    cap_z = jnp.where(o[:, 2] > 0, h, -h)
    t_cap = (cap_z - o[:, 2]) / dz
    pc = o[:, :2] + t_cap[:, None] * d[:, :2]
    cap_ok = (t_cap > _EPS) & (jnp.sum(pc**2, axis=-1) <= r**2) & (jnp.abs(o[:, 2]) > h)
    t_cap = jnp.where(cap_ok, t_cap, _INF)
    ps = o + t_side[:, None] * d
    side_n = jnp.concatenate([ps[:, :2] / jnp.maximum(r, _EPS), jnp.zeros_like(ps[:, :1])], axis=-1)
    cap_n = jnp.zeros_like(o).at[:, 2].set(jnp.sign(cap_z))
    return jnp.minimum(t_side, t_cap), jnp.where((t_cap < t_side)[:, None], cap_n, side_n)


def _hit_sphere(o, d, size):
    """Ellipsoid with radii size float[3] about the local axes (a sphere: equal radii, `ellipsoid_radii`)."""
    inv = 1.0 / jnp.maximum(size, _EPS)
    os, ds = o * inv, d * inv
    b = jnp.sum(os * ds, axis=-1)
    a = jnp.sum(ds * ds, axis=-1)
    c = jnp.sum(os * os, axis=-1) - 1.0
    disc = b * b - a * c
    t = (-b - jnp.sqrt(jnp.maximum(disc, 0.0))) / a
    t = jnp.where((disc > 0) & (t > _EPS), t, _INF)
    return t, (o + t[:, None] * d) * inv * inv


def _hit_plane(o, d, size):
    """Plane z = 0, visible from above only (as in MuJoCo)."""
    del size
    t = -o[:, 2] / _safe_dir(d[:, 2])
    t = jnp.where((d[:, 2] < -_EPS) & (o[:, 2] > 0) & (t > _EPS), t, _INF)
    return t, jnp.zeros_like(o).at[:, 2].set(1.0)


_HIT = {BOX: _hit_box, CYLINDER: _hit_cylinder, SPHERE: _hit_sphere, PLANE: _hit_plane}


def _intersect(o, d, gtype, size):
    """Intersection with a geom of traced type (all four tests, selected): used once per ray for the winner."""
    radii = ellipsoid_radii(gtype, size)
    hits = [_HIT[k](o, d, radii if k == SPHERE else size) for k in (BOX, CYLINDER, SPHERE, PLANE)]
    conds = [gtype == k for k in (BOX, CYLINDER, SPHERE, PLANE)]
    conds[2] = conds[2] | (gtype == ELLIPSOID)
    t = jnp.select(conds, [h[0] for h in hits], _INF)
    n = jnp.select(conds, [h[1] for h in hits], hits[-1][1])
    return t, n


def _local(geoms: SceneGeoms, idx, origin, dirs):
    rot = geoms.rot[idx]
    d = dirs @ rot
    o = jnp.broadcast_to((origin - geoms.pos[idx]) @ rot, d.shape)
    return o, d


def _nearest_hit(geoms: SceneGeoms, origin, dirs, chunk: int):
    """Smallest ray parameter and geom index per ray. Slots are grouped by type (`type_ranges`), so each group is
    scanned in chunks with its own specialised intersection test."""
    r = dirs.shape[0]
    best_t, best_i = jnp.full((r,), _INF), jnp.full((r,), -1, jnp.int32)
    for gtype, (a, b) in type_ranges(geoms.capacity).items():
        hit = _HIT[gtype]
        c = min(chunk, b - a)
        n_chunks = -(-(b - a) // c)
        idx_all = jnp.minimum(a + jnp.arange(n_chunks * c), b - 1).reshape(n_chunks, c)

        def one_geom(i, hit=hit, gtype=gtype):
            o, d = _local(geoms, i, origin, dirs)
            typ = geoms.type[i]
            if gtype == SPHERE:  # the sphere slots hold spheres and ellipsoids
                t, _ = hit(o, d, ellipsoid_radii(typ, geoms.size[i]))
                ok = (typ == SPHERE) | (typ == ELLIPSOID)
            else:
                t, _ = hit(o, d, geoms.size[i])
                ok = typ == gtype
            return jnp.where(geoms.valid[i] & ok, t, _INF)

        def body(carry, idxs, one_geom=one_geom):
            bt, bi = carry
            ts = jax.vmap(one_geom)(idxs)  # [chunk, R]
            k = jnp.argmin(ts, axis=0)
            t = jnp.min(ts, axis=0)
            better = t < bt
            return (jnp.where(better, t, bt), jnp.where(better, idxs[k], bi)), None

        (best_t, best_i), _ = jax.lax.scan(body, (best_t, best_i), idx_all)
    return best_t, best_i


def shade(geoms: SceneGeoms, lights: Lights, safe, hit, p_w, n_w, dirs, rgb_scale=None, eye=None, forward=None):
    """uint8[R, 3] colour of the hit points as MuJoCo's OpenGL renderer draws them (`render.shading.shade_gl`).

    safe int[R] winning geom slot (0 where none); hit bool[R]; p_w float[R, 3] world hit points; n_w float[R, 3]
    unit world normals; dirs float[R, 3] world ray directions; eye float[3] camera position and forward float[3]
    its view axis (default: from the rays); rgb_scale optional float[G, 3] colour multiplier.
    """
    if eye is None:
        eye = p_w[0] - dirs[0]  # only for callers without a camera: the headlight then follows the first ray
    if forward is None:
        forward = dirs[0] / jnp.linalg.norm(dirs[0])
    p = tuple(p_w[:, c] for c in range(3))
    n = tuple(n_w[:, c] for c in range(3))
    return shade_gl(geoms, lights, safe, hit, p, n, eye, forward, rgb_scale)


def exact_float32(fn):
    """Trace `fn` with float32 matrix products: on GPUs the default is TF32 (10-bit mantissa), which moves ray
    hits by centimetres at a few metres and makes the two renderers disagree."""

    @functools.wraps(fn)
    def wrapped(*args, **kwargs):
        with jax.default_matmul_precision("float32"):
            return fn(*args, **kwargs)

    return wrapped


@functools.partial(jax.jit, static_argnames=("size", "chunk"))
@exact_float32
def render(
    geoms: SceneGeoms,
    lights: Lights,
    cam_pos: jnp.ndarray,
    cam_rot: jnp.ndarray,
    hfov: jnp.ndarray,
    *,
    size: int,
    far: float = 10.0,
    chunk: int = 16,
    rgb_scale: jnp.ndarray | None = None,
    rays: jnp.ndarray | None = None,
) -> RenderOut:
    """Render one view.

    cam_pos float[3] world camera position; cam_rot float[3, 3] world rotation whose columns are the camera's
    forward, left and up axes; hfov radians (traced, so it can be jittered). rgb_scale optional float[G, 3] per-geom
    colour multiplier (domain randomisation). rays optional float[S, S, 3] body-frame ray of every pixel (forward
    > 0, any length; a calibrated camera's table from `core.camera.sim_ray_table`) replacing the hfov pinhole;
    depth stays planar. Returns RenderOut with size x size pixels.
    """
    if geoms.mesh is not None:
        raise ValueError("this table has mesh triangles (geoms.mesh), which this ray caster does not draw: render it "
                         "with tvenet_jax.render.render_view (adds the triangle pass)")
    dirs_body = camera_rays(size, hfov) if rays is None else table_rays(size, rays)
    dirs = dirs_body @ cam_rot.T
    t, idx = _nearest_hit(geoms, cam_pos, dirs, chunk)
    hit = idx >= 0
    safe = jnp.maximum(idx, 0)
    # Recompute the winning intersection once per ray for its normal.
    o_l = jnp.einsum("rj,rjk->rk", cam_pos[None] - geoms.pos[safe], geoms.rot[safe])
    d_l = jnp.einsum("rj,rjk->rk", dirs, geoms.rot[safe])
    _, n_l = jax.vmap(lambda o, d, gt, sz: _intersect(o[None], d[None], gt, sz))(
        o_l, d_l, geoms.type[safe], geoms.size[safe]
    )
    n_l = n_l[:, 0]
    n_w = jnp.einsum("rjk,rk->rj", geoms.rot[safe], n_l)
    n_w = n_w / jnp.maximum(jnp.linalg.norm(n_w, axis=-1, keepdims=True), _EPS)
    p_w = cam_pos[None] + t[:, None] * dirs
    rgb = shade(geoms, lights, safe, hit, p_w, n_w, dirs, rgb_scale, eye=cam_pos, forward=cam_rot[:, 0])

    depth = jnp.where(hit & (t < far), t, far)
    seg = jnp.where(hit, geoms.seg[safe], 0)
    return RenderOut(
        rgb=rgb.reshape(size, size, 3),
        depth=depth.reshape(size, size).astype(jnp.float32),
        seg=seg.reshape(size, size).astype(jnp.int32),
    )


def yaw_camera_rot(yaw: jnp.ndarray) -> jnp.ndarray:
    """Camera rotation (columns forward, left, up) of a level camera with heading `yaw`."""
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    z, o = jnp.zeros_like(c), jnp.ones_like(c)
    return jnp.stack([jnp.stack([c, -s, z]), jnp.stack([s, c, z]), jnp.stack([z, z, o])])
