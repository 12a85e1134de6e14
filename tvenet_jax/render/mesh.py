"""Mesh triangles in the ray casters: Möller–Trumbore hits, per-view culling, and MuJoCo's Gouraud shading.

`render_with_meshes(...)` renders the primitives with a ray caster (`method` "fast": `fast.render_fast`, or
"reference": `raycast.render`, on the table without its triangles), then casts the same pixel rays against the scene's
triangle table (`SceneGeoms.mesh`) and keeps the nearer hit per pixel: depth, segmentation (the triangle's class) and
colour. Used by `render.render_view` whenever a table has triangles; a table without them never comes here, so its
pictures are exactly those of the ray casters.

Culling: triangles are scanned in chunks of `TRI_CHUNK` (the loader starts every geom on a chunk boundary and
orders its triangles along a Morton curve, so a chunk is a compact piece of one mesh), per screen tile of `TILE` x
`TILE` pixels. Each chunk's bounding box is slab-tested against the tile's rays; a tile visits only the chunks some
ray of it enters before its current nearest hit (the primitives' included: furniture behind a wall costs nothing),
nearest entry first, and stops once no pixel's hit lies beyond the next chunk's nearest entry. The tiles run as one
vmapped loop (as long as the busiest tile). The result is exact for any chunk or tile size.

Shading is MuJoCo's fixed-function lighting (`shading.vertex_light`) evaluated at the triangle's three vertices with
their normals (`SceneMeshes.normal`) and interpolated with the hit's barycentric weights (Gouraud), as OpenGL draws a
mesh. Meshes are untextured (the loader refuses textured mesh materials). The per-geom colour randomisation
`rgb_scale` may hold one row per mesh geom after the G primitive slots (`[G + T // 32, 3]`, as the env draws
it): the triangles of mesh geom i are scaled by row G + i (`SceneMeshes.owner`); a `[G, 3]` table leaves meshes
as authored.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from tvenet_jax.render.fast import render_fast
from tvenet_jax.render.raycast import RenderOut, camera_rays, exact_float32, render, table_rays
from tvenet_jax.render.shading import Lights, vertex_light
from tvenet_jax.sim.geoms import SceneGeoms, SceneMeshes

TRI_CHUNK = 32  # = sim.mesh_loader.GEOM_ALIGN: a chunk holds triangles of one geom
TILE = 16  # screen tile side (pixels) of the per-tile chunk culling
_INF = 1e9
_OPEN_FAR = 1e8  # the far clip the primitives are rendered with, so their true depth is known before merging
_EPS = 1e-6


def _safe(d):
    return jnp.where(jnp.abs(d) < _EPS, jnp.where(d < 0, -_EPS, _EPS), d)


def _chunked(mesh: SceneMeshes, chunk: int):
    """(vert float[K, C, 3, 3], valid bool[K, C], lo float[K, 3], hi float[K, 3]): the table in K chunks of C
    triangles (padding invalid) and each chunk's bounding box over its valid triangles (empty: lo > hi)."""
    t = mesh.capacity
    c = min(chunk, t)
    k = -(-t // c)
    pad = k * c - t
    vert = jnp.concatenate([mesh.vert, jnp.zeros((pad, 3, 3), mesh.vert.dtype)]).reshape(k, c, 3, 3)
    valid = jnp.concatenate([mesh.valid, jnp.zeros((pad,), bool)]).reshape(k, c)
    ok = valid[..., None, None]
    lo = jnp.min(jnp.where(ok, vert, jnp.inf), axis=(1, 2))
    hi = jnp.max(jnp.where(ok, vert, -jnp.inf), axis=(1, 2))
    return vert, valid, lo, hi


def _box_entry(o, dirs, lo, hi):
    """float[R, K]: ray parameter where each ray enters each box (0 when it starts inside; +inf: missed)."""
    inv = 1.0 / _safe(dirs)[:, None, :]  # [R, 1, 3]
    t1, t2 = (lo[None] - o) * inv, (hi[None] - o) * inv  # [R, K, 3]
    tmin = jnp.max(jnp.minimum(t1, t2), axis=-1)
    tmax = jnp.min(jnp.maximum(t1, t2), axis=-1)
    enter = jnp.maximum(tmin, 0.0)
    return jnp.where((tmax >= enter) & (tmax > _EPS), enter, jnp.inf)


def _comps(a):
    return a[..., 0], a[..., 1], a[..., 2]


def _dot(a, b):
    """Dot product of component tuples, written out (XLA:CPU miscompiles some size-3 reductions: `shading._dot`)."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def hit_triangles(o, dirs, vert, valid):
    """Möller–Trumbore. o float[3] ray origin (shared); dirs float[R, 3]; vert float[C, 3, 3]; valid bool[C].
    Returns (t float[R, C] ray parameter, +_INF where missed; u, v float[R, C] barycentric weights of vertices 1,
    2). Both faces count; hits on an edge count for both triangles (no cracks)."""
    v0 = _comps(vert[:, 0])
    e1 = _comps(vert[:, 1] - vert[:, 0])  # components float[C]
    e2 = _comps(vert[:, 2] - vert[:, 0])
    d = tuple(c[:, None] for c in _comps(dirs))  # float[R, 1]
    pvec = _cross(d, e2)  # float[R, C]
    det = _dot(e1, pvec)
    scale = jnp.sqrt(_dot(e1, e1) * _dot(e2, e2) * _dot(d, d))
    ok = jnp.abs(det) > 1e-7 * scale
    inv = 1.0 / jnp.where(ok, det, 1.0)
    tvec = tuple(o[k] - v0[k] for k in range(3))  # float[C]
    qvec = _cross(tvec, e1)
    u = _dot(tvec, pvec) * inv
    v = _dot(d, qvec) * inv
    t = _dot(e2, qvec) * inv
    hit = ok & valid[None] & (u >= 0.0) & (v >= 0.0) & (u + v <= 1.0) & (t > _EPS)
    return jnp.where(hit, t, _INF), u, v


def nearest_triangle(mesh: SceneMeshes, o, dirs, best_t, chunk: int = TRI_CHUNK):
    """(t float[R], tri int32[R]) nearest triangle hit per ray that is nearer than best_t float[R] (the
    primitives' hits; _INF or more where none), tri = -1 where no triangle is nearer (t is then best_t)."""
    vert, valid, lo, hi = _chunked(mesh, chunk)
    k, c = valid.shape
    entry = _box_entry(o, dirs, lo, hi)  # [R, K]
    # [K] nearest entry of the rays that could still hit the chunk (entry before their current hit): a chunk no ray
    # needs now is never needed later (hits only get nearer), so it sorts last at +inf and is never visited
    key = jnp.min(jnp.where(entry < best_t[:, None], entry, jnp.inf), axis=0)
    order = jnp.argsort(key)
    keys = jnp.concatenate([key[order], jnp.full((1,), jnp.inf)])

    def cond(carry):
        i, bt, _ = carry
        return (i < k) & jnp.any(bt > keys[i])

    def body(carry):
        i, bt, bi = carry
        ch = order[i]
        t, _, _ = hit_triangles(o, dirs, vert[ch], valid[ch])
        j = jnp.argmin(t, axis=-1)
        tm = jnp.min(t, axis=-1)
        better = tm < bt
        return i + 1, jnp.where(better, tm, bt), jnp.where(better, ch * c + j, bi).astype(jnp.int32)

    bi = jnp.full(best_t.shape, -1, jnp.int32)
    _, bt, bi = jax.lax.while_loop(cond, body, (jnp.int32(0), best_t, bi))
    return bt, bi


def _tiled_nearest(mesh: SceneMeshes, o, dirs, best, size: int):
    """`nearest_triangle` per TILE x TILE screen tile (one culled chunk loop each): (t float[S*S], tri int32[S*S])
    for rays dirs float[S*S, 3] (row-major pixels) and the primitives' depth best float[S, S]."""
    k = TILE if size % TILE == 0 else size
    n = size // k

    def tiles(a):  # [S, S, ...] -> [n*n, k*k, ...]
        a = a.reshape((n, k, n, k) + a.shape[2:]).swapaxes(1, 2)
        return a.reshape((n * n, k * k) + a.shape[4:])

    def untile(a):
        return a.reshape(n, n, k, k).swapaxes(1, 2).reshape(-1)

    t, tri = jax.vmap(lambda d, b: nearest_triangle(mesh, o, d, b))(tiles(dirs.reshape(size, size, 3)), tiles(best))
    return untile(t), untile(tri)


def shade_triangles(mesh: SceneMeshes, lights: Lights, tri, o, dirs, eye, forward, mesh_scale=None):
    """uint8[R, 3] colour of the hits on triangles tri int[R] (>= 0) of rays o + t dirs, as MuJoCo's OpenGL
    renderer draws a mesh: the fixed-function lighting at the three vertices (their normals), interpolated with
    the hit's barycentric weights. mesh_scale: optional float[T // 32, 3] colour multiplier per mesh geom."""
    vert = mesh.vert[tri]  # [R, 3 vertices, 3]
    _, u, v = jax.vmap(lambda d, tv: hit_triangles(o, d[None], tv[None], jnp.ones((1,), bool)))(dirs, vert)
    u, v = jnp.clip(u[:, 0, 0], 0.0, 1.0), jnp.clip(v[:, 0, 0], 0.0, 1.0)
    w = jnp.stack([1.0 - u - v, u, v])  # [3 vertices, R]
    vp = jax.lax.optimization_barrier(vert.transpose(2, 1, 0))  # [3 coords, 3 vertices, R]
    vn = mesh.normal[tri].transpose(2, 1, 0)
    shin, spec, emis = mesh.shininess[tri], mesh.specular[tri], mesh.emission[tri]
    amb, spc = vertex_light(lights, vp, vn, eye, forward, shin[None])
    rgb = mesh.rgb[tri] if mesh_scale is None else mesh.rgb[tri] * mesh_scale[mesh.owner[tri]]
    rgb = rgb.T  # [3, R]
    vc = jnp.clip(rgb[:, None] * (emis + amb) + spec * spc, 0.0, 1.0)  # [3 channels, 3 vertices, R]
    col = w[0] * vc[:, 0] + w[1] * vc[:, 1] + w[2] * vc[:, 2]
    return jnp.round(jnp.clip(col, 0.0, 1.0) * 255.0).astype(jnp.uint8).T


@functools.partial(jax.jit, static_argnames=("size", "chunk", "outputs", "method", "kernel", "shade_kernel"))
@exact_float32
def render_with_meshes(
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
    outputs: str = "rgb_depth_seg",
    rays: jnp.ndarray | None = None,
    method: str = "fast",
    kernel: str = "auto",
    shade_kernel: str = "auto",
) -> RenderOut:
    """One view of a table with triangles (arguments as `render.render_view`): the primitives by the `method` ray
    caster, the triangles here, the nearer per pixel. Fields not in `outputs` are zeros."""
    prims = geoms.replace(mesh=None)
    g = geoms.capacity
    mesh_scale = None if rgb_scale is None or rgb_scale.shape[0] == g else rgb_scale[g:]
    rgb_scale = None if rgb_scale is None else rgb_scale[:g]
    if method == "fast":
        prim = render_fast(prims, lights, cam_pos, cam_rot, hfov, size=size, far=_OPEN_FAR, chunk=chunk,
                           rgb_scale=rgb_scale, outputs=outputs, rays=rays, kernel=kernel,
                           shade_kernel=shade_kernel)
    else:
        prim = render(prims, lights, cam_pos, cam_rot, hfov, size=size, far=_OPEN_FAR, chunk=chunk,
                      rgb_scale=rgb_scale, rays=rays)
    dirs = (camera_rays(size, hfov) if rays is None else table_rays(size, rays)) @ cam_rot.T
    t, tri = _tiled_nearest(geoms.mesh, cam_pos, dirs, prim.depth, size)
    mesh_wins = tri >= 0
    depth = jnp.where(t < far, t, far).reshape(size, size).astype(jnp.float32)
    safe = jnp.maximum(tri, 0)
    win2 = mesh_wins.reshape(size, size)
    seg = prim.seg
    if outputs != "rgb_depth":
        seg = jnp.where(win2, geoms.mesh.seg[safe].reshape(size, size), prim.seg).astype(jnp.int32)
    if outputs == "rgb_depth":
        seg = jnp.zeros_like(prim.seg)
    rgb = prim.rgb
    if outputs == "depth_seg":
        rgb = jnp.zeros_like(prim.rgb)
    else:
        col = shade_triangles(geoms.mesh, lights, safe, cam_pos, dirs, cam_pos, cam_rot[:, 0],
                              mesh_scale).reshape(size, size, 3)
        rgb = jnp.where(win2[..., None], col, prim.rgb)
    return RenderOut(rgb=rgb, depth=depth, seg=seg)
