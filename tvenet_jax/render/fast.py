"""Fast exact ray caster for a level camera in a scene of vertical extrusions: the column method.

Same interface and pictures as `tvenet_jax.render.raycast.render` (the reference), for the scenes the project
renders: the camera is level (yaw only, `yaw_camera_rot`), boxes and cylinders are vertical extrusions (their
local z axis is world-vertical; generated apartments only rotate about z), spheres, and a plane floor.

With a level camera the world ray of pixel (row i, column j) is ``o + t * (dh_x[j], dh_y[j], dz[i])`` with t the
planar depth: the horizontal part depends on the column only, the vertical part on the row only. So

1. per image column and box/cylinder slot, one 2-D footprint test of the column's horizontal ray gives the
   entry/exit depths [t0, t1] (slab test in the box's yaw frame, or the circle of the cylinder) and the side
   normal at entry; invalid/padded slots and footprints missed or behind the camera get t0 = +inf;
2. per row and slot, the height slab [zmin, zmax] gives the depths [tz_lo, tz_hi] where the ray is inside it;
3. per pixel and slot the hit is ``max(t0, tz_lo)`` when that is ``<= min(t1, tz_hi)`` (side face at entry, or
   top/bottom face inside the footprint) — the exact 3-D slab test, split into a column part and a row part,
   which costs a handful of flops per pixel and slot and fuses into one reduction (nothing [slots, rays]-sized is
   written to memory);
4. spheres and ellipsoids (any rotation: exact 3-D quadratic in the frame scaled by 1/radii, separable in the
   same way) and the plane floor are tested per pixel.

Per-view culling: slots are ordered by the nearest footprint entry over the view's columns (slots that no column
ray meets — padded, invalid, behind the camera or outside the horizontal wedge — sort last, at +inf) and scanned in
chunks of `chunk` slots, nearest first. Scanning stops once no pixel's current nearest hit lies beyond the next
chunk's nearest possible entry, so the result is exact whatever the chunk size (a bigger scene only costs more
chunks). Ties between slots are broken by the lowest slot index, as in the reference.

`outputs` renders only what is consumed: "rgb_depth_seg" (all, the default), "depth_seg" (no normals, shading or
texture lookups; rgb is zeros) for ground truth / frontier paths, "rgb_depth" (seg is zeros) for training.
Geoms that are not vertical extrusions are not drawn by this path; `supports_fast_path` checks a table host-side.

Calibrated cameras (`rays=`, a per-pixel ray table from `core.camera`): a distorted or fisheye pixel grid does not
share horizontal rays along columns, so steps 1 and 3 use one horizontal ray per pixel ([H, W] instead of [1, W]
and [H, 1], by broadcasting); everything else, culling and exactness included, is unchanged.
"""

from __future__ import annotations

import functools

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from tvenet_jax.render.raycast import Lights, RenderOut, exact_float32
from tvenet_jax.render.shading import shade_gl
from tvenet_jax.sim.geoms import BOX, CYLINDER, ELLIPSOID, PLANE, SPHERE, SceneGeoms, ellipsoid_radii, type_ranges

OUTPUTS = ("rgb_depth_seg", "depth_seg", "rgb_depth")
_INF = 1e9
_EPS = 1e-6
_UPRIGHT = 1.0 - 1e-4  # |rot[2, 2]| above this: the geom's local z axis is vertical


def _safe(d):
    return jnp.where(jnp.abs(d) < _EPS, jnp.where(d < 0, -_EPS, _EPS), d)


@flax.struct.dataclass
class Footprints:
    """2-D footprint test of the N box/cylinder slots (slots [0, N)) against the horizontal ray of each of the W
    image columns (leading axis 1), or of each pixel (leading axis H: a calibrated camera's ray table).

    t0, t1: float32[1 or H, W, N] planar depths where the horizontal ray enters / leaves slot n's footprint
    (t0 = +inf, t1 = -inf where it misses, the slot is invalid or not upright, or the footprint is behind);
    nx, ny: float32[1 or H, W, N] world side-face normal (x, y) at the entry; zlo, zhi: float32[N] vertical
    extent; key: float32[N] nearest entry over all rays (+inf: no ray meets the slot).
    """

    t0: jnp.ndarray
    t1: jnp.ndarray
    nx: jnp.ndarray
    ny: jnp.ndarray
    zlo: jnp.ndarray
    zhi: jnp.ndarray
    key: jnp.ndarray


def _footprints(geoms: SceneGeoms, n: int, o, dh) -> Footprints:
    """o float[3] camera position; dh float[..., W, 2] horizontal ray directions (forward component 1): [1, W, 2]
    one per image column (pinhole), [H, W, 2] one per pixel (a calibrated camera's ray table); the fields then
    have dh's leading axes, [..., W, N]."""
    typ, pos, rot, size, valid = geoms.type[:n], geoms.pos[:n], geoms.rot[:n], geoms.size[:n], geoms.valid[:n]
    rel = o[None, :2] - pos[:, :2]  # [N, 2]
    ax, ay = rot[:, :2, 0], rot[:, :2, 1]  # [N, 2] horizontal parts of the local x and y axes
    # Box: slab test in the box's yaw frame.
    olx, oly = jnp.sum(rel * ax, -1), jnp.sum(rel * ay, -1)  # [N]
    dlx, dly = dh @ ax.T, dh @ ay.T  # [W, N]
    ix, iy = 1.0 / _safe(dlx), 1.0 / _safe(dly)
    tx1, tx2 = (-size[:, 0] - olx) * ix, (size[:, 0] - olx) * ix
    ty1, ty2 = (-size[:, 1] - oly) * iy, (size[:, 1] - oly) * iy
    txn, tyn = jnp.minimum(tx1, tx2), jnp.minimum(ty1, ty2)
    b_t0 = jnp.maximum(txn, tyn)
    b_t1 = jnp.minimum(jnp.maximum(tx1, tx2), jnp.maximum(ty1, ty2))
    use_y = tyn > txn  # the reference's argmax picks x on ties
    sx, sy = -jnp.sign(dlx), -jnp.sign(dly)
    b_nx = jnp.where(use_y, sy * ay[None, :, 0], sx * ax[None, :, 0])
    b_ny = jnp.where(use_y, sy * ay[None, :, 1], sx * ax[None, :, 1])
    # Cylinder: the circle of radius size[0].
    r = size[:, 0]
    a = jnp.sum(dh * dh, -1)[..., None]  # [..., W, 1]
    b = 2.0 * (dh @ rel.T)  # [W, N]
    c = jnp.sum(rel * rel, -1) - r**2
    disc = b * b - 4.0 * a * c
    sq = jnp.sqrt(jnp.maximum(disc, 0.0))
    den = jnp.maximum(2.0 * a, _EPS)
    c_t0, c_t1 = (-b - sq) / den, (-b + sq) / den
    rr = jnp.maximum(r, _EPS)
    c_nx = (rel[:, 0] + c_t0 * dh[..., None, 0]) / rr
    c_ny = (rel[:, 1] + c_t0 * dh[..., None, 1]) / rr

    is_box, is_cyl = typ == BOX, typ == CYLINDER
    t0 = jnp.where(is_box, b_t0, c_t0)
    t1 = jnp.where(is_box, b_t1, c_t1)
    upright = jnp.abs(rot[:, 2, 2]) > _UPRIGHT
    ok = (valid & upright & (is_box | is_cyl))[None] & (t0 <= t1) & (t1 > _EPS) & (is_box | (disc > 0))
    t0 = jnp.where(ok, t0, _INF)
    t1 = jnp.where(ok, t1, -_INF)
    half_h = jnp.where(is_box, size[:, 2], size[:, 1])
    return Footprints(
        t0=t0,
        t1=t1,
        nx=jnp.where(is_box, b_nx, c_nx),
        ny=jnp.where(is_box, b_ny, c_ny),
        zlo=pos[:, 2] - half_h,
        zhi=pos[:, 2] + half_h,
        key=jnp.min(t0.reshape(-1, t0.shape[-1]), axis=0),
    )


def _chunk_hits(fp: Footprints, slots, oz, inv_dz):
    """Nearest hit over box/cylinder `slots` int[M] for every pixel: (t float[H, W], slot int32[H, W]).
    inv_dz float[H, 1] (per row) or [H, W] (per pixel), broadcast against the footprints' [1 or H, W, M]."""
    tza = (fp.zlo[slots] - oz) * inv_dz[..., None]  # [H, 1 or W, M]
    tzb = (fp.zhi[slots] - oz) * inv_dz[..., None]
    tlo, thi = jnp.minimum(tza, tzb), jnp.maximum(tza, tzb)
    enter = jnp.maximum(fp.t0[..., slots], tlo)  # [H, W, M]
    leave = jnp.minimum(fp.t1[..., slots], thi)
    t = jnp.where((enter <= leave) & (enter > _EPS), enter, _INF)
    k = jnp.argmin(t, axis=-1)
    return jnp.min(t, axis=-1), slots[k].astype(jnp.int32)


def _merge(bt, bi, t, i):
    """Keep the nearer hit; on equal depth the lower slot (the reference scans slots in order)."""
    better = (t < bt) | ((t == bt) & (i < bi) & (i >= 0))
    return jnp.where(better, t, bt), jnp.where(better, i, bi)


def _spheres_and_plane(geoms: SceneGeoms, o, dh, dz):
    """Nearest sphere / plane hit per pixel: (t float[H, W], slot int32[H, W], -1 where none); dh float[1 or H,
    W, 2], dz float[H, 1 or W] (per column and row, or per pixel)."""
    ranges = type_ranges(geoms.capacity)
    s0, s1 = ranges[SPHERE]
    # The sphere slots hold ellipsoids (a sphere: equal radii): in the frame scaled by 1/radii they are unit spheres,
    # and the scaled ray direction is still (per column part) + dz * (per slot part).
    typ = geoms.type[s0:s1]
    mat = geoms.rot[s0:s1].transpose(0, 2, 1) / jnp.maximum(ellipsoid_radii(typ, geoms.size[s0:s1]), _EPS)[..., None]
    ol = jnp.einsum("nij,nj->ni", mat, o[None] - geoms.pos[s0:s1])  # [Ns, 3] camera in the unit frames
    u = jnp.einsum("...wk,nik->...wni", dh, mat[:, :, :2])  # [1 or H, W, Ns, 3]
    wz = mat[:, :, 2]  # [Ns, 3]
    dzn = dz[..., None]  # [H, 1 or W, 1]
    b = jnp.sum(u * ol, -1) + dzn * jnp.sum(wz * ol, -1)  # [H, W, Ns]
    a = jnp.sum(u * u, -1) + 2.0 * dzn * jnp.sum(u * wz, -1) + dzn * dzn * jnp.sum(wz * wz, -1)
    c = jnp.sum(ol * ol, -1) - 1.0
    disc = b * b - a * c
    ts = (-b - jnp.sqrt(jnp.maximum(disc, 0.0))) / a
    ok = (disc > 0) & (ts > _EPS) & (geoms.valid[s0:s1] & ((typ == SPHERE) | (typ == ELLIPSOID)))
    ts = jnp.where(ok, ts, _INF)
    k = jnp.argmin(ts, axis=-1)
    bt = jnp.min(ts, axis=-1)
    bi = jnp.where(bt < _INF, s0 + k, -1).astype(jnp.int32)

    p = ranges[PLANE][0]
    nz = geoms.rot[p][:, 2]  # the plane's normal (local z) in world
    olz = jnp.dot(o - geoms.pos[p], nz)
    dlz = (dh @ nz[:2]) + dz * nz[2]  # [H, W]
    tp = -olz / _safe(dlz)
    okp = (dlz < -_EPS) & (olz > 0) & (tp > _EPS) & geoms.valid[p] & (geoms.type[p] == PLANE)
    tp = jnp.where(okp, tp, _INF)
    better = tp < bt
    return jnp.where(better, tp, bt), jnp.where(better, p, bi).astype(jnp.int32)


def _nearest(geoms: SceneGeoms, fp: Footprints, n: int, o, dh, dz, visible_chunk: int):
    """Exact nearest hit per pixel over all slots: (t float[H, W], slot int32[H, W], -1 where none)."""
    bt, bi = _spheres_and_plane(geoms, o, dh, dz)
    inv_dz = 1.0 / _safe(dz)
    m = min(visible_chunk, n)
    if m >= n:  # one chunk holds every slot: no sorting, no loop
        t, i = _chunk_hits(fp, jnp.arange(n), o[2], inv_dz)
        return _merge(bt, bi, t, i)
    n_chunks = -(-n // m)
    order = jnp.argsort(fp.key)
    pad = n_chunks * m - n
    order = jnp.concatenate([order, jnp.broadcast_to(order[-1:], (pad,))]).reshape(n_chunks, m)
    keys = jnp.concatenate([jnp.sort(fp.key), jnp.full((1,), _INF)])  # keys[c * m]: nearest entry of chunk c

    def cond(carry):
        c, bt, _ = carry
        return (c < n_chunks) & jnp.any(bt > keys[jnp.minimum(c * m, n)])

    def body(carry):
        c, bt, bi = carry
        slots = jnp.sort(order[c])  # slot order inside the chunk, so argmin keeps the reference's tie-break
        t, i = _chunk_hits(fp, slots, o[2], inv_dz)
        bt, bi = _merge(bt, bi, t, i)
        return c + 1, bt, bi

    _, bt, bi = jax.lax.while_loop(cond, body, (jnp.int32(0), bt, bi))
    return bt, bi


@functools.partial(jax.jit, static_argnames=("size", "chunk", "outputs"))
@exact_float32
def render_fast(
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
) -> RenderOut:
    """Render one view of a level camera (same arguments and result as `raycast.render`).

    cam_pos float[3]; cam_rot float[3, 3] columns forward, left, up with up = world z (`yaw_camera_rot`); hfov
    radians; rgb_scale optional float[G, 3]. `chunk` is how many box/cylinder slots one pass tests per pixel
    (nearest first; exact for any value). `outputs` see the module doc. rays: optional float[S, S, 3] body-frame
    ray of every pixel (forward > 0, any length; `core.camera.sim_ray_table` of a calibrated camera) instead of
    the hfov pinhole; depth stays planar (along forward). Its pixels do not share columns, so the footprint test
    runs per pixel instead of per column (about the cost of one extra pass over all slots).
    Returns RenderOut with size x size pixels; fields not in `outputs` are zeros.
    """
    if geoms.mesh is not None:
        raise ValueError("this table has mesh triangles (geoms.mesh), which this ray caster does not draw: render it "
                         "with tvenet_jax.render.render_view (adds the triangle pass)")
    if outputs not in OUTPUTS:
        raise ValueError(f"outputs={outputs!r}; use one of {OUTPUTS}")
    if rays is None:  # pinhole: one horizontal ray per column [1, W, 2], one slope per row [H, 1]
        f = (size / 2.0) / jnp.tan(hfov / 2.0)
        cc = jnp.arange(size, dtype=jnp.float32) + 0.5 - size / 2.0
        side = -cc / f  # body left / up component of column j / row i
        dh = (cam_rot[:2, 0][None] + side[:, None] * cam_rot[:2, 1][None])[None]  # [1, W, 2]
        dz = (side * cam_rot[2, 2])[:, None]  # [H, 1]
    else:  # a ray table: per pixel [H, W, 2] and [H, W]
        if rays.shape != (size, size, 3):
            raise ValueError(f"rays must be float[{size}, {size}, 3] (the image size), got {rays.shape}")
        lat = rays[..., 1] / rays[..., 0]  # body left / up component at unit forward
        up = rays[..., 2] / rays[..., 0]
        dh = cam_rot[:2, 0] + lat[..., None] * cam_rot[:2, 1]  # [H, W, 2]
        dz = up * cam_rot[2, 2]  # [H, W]
    ranges = type_ranges(geoms.capacity)
    n = ranges[CYLINDER][1]  # box and cylinder slots are [0, n)
    fp = _footprints(geoms, n, cam_pos, dh)
    t, idx = _nearest(geoms, fp, n, cam_pos, dh, dz, chunk)
    hit = idx >= 0
    safe = jnp.maximum(idx, 0)
    depth = jnp.where(hit & (t < far), t, far).astype(jnp.float32)

    if outputs == "rgb_depth":
        seg = jnp.zeros((size, size), jnp.int32)
    else:
        seg = jnp.where(hit, geoms.seg[safe], 0).astype(jnp.int32)
    if outputs == "depth_seg":
        return RenderOut(rgb=jnp.zeros((size, size, 3), jnp.uint8), depth=depth, seg=seg)

    # Normals of the winners (components float[R]): box/cylinder side (per column) or top/bottom face, sphere, plane.
    r = size * size
    safe, hit, t = safe.reshape(r), hit.reshape(r), t.reshape(r)
    rows, cols = jnp.repeat(jnp.arange(size), size), jnp.tile(jnp.arange(size), size)
    pr = rows if dh.shape[0] > 1 else 0  # footprints / horizontal rays per pixel, or per column (pinhole)
    sb = jnp.minimum(safe, n - 1)
    dzp = dz[rows, cols if dz.shape[1] > 1 else 0]
    inv = 1.0 / _safe(dzp)
    tlo = jnp.minimum((fp.zlo[sb] - cam_pos[2]) * inv, (fp.zhi[sb] - cam_pos[2]) * inv)
    from_z = tlo > fp.t0[pr, cols, sb]
    zero = jnp.zeros_like(dzp)
    d = (dh[pr, cols, 0], dh[pr, cols, 1], dzp)
    p = tuple(cam_pos[c] + t * d[c] for c in range(3))
    gt = geoms.type[safe]
    is_sph, is_pl = (gt == SPHERE) | (gt == ELLIPSOID), gt == PLANE
    n_pl = geoms.rot[ranges[PLANE][0], :, 2]  # the one plane slot's normal
    n_bc = (
        jnp.where(from_z, zero, fp.nx[pr, cols, sb]),
        jnp.where(from_z, zero, fp.ny[pr, cols, sb]),
        jnp.where(from_z, -jnp.sign(dzp), zero),
    )
    # ellipsoid normal: R diag(1/r^2) R^T (p - centre)
    rot_s = geoms.rot[safe]  # [R, 3, 3]
    inv_r2 = 1.0 / jnp.maximum(ellipsoid_radii(gt, geoms.size[safe]), _EPS) ** 2
    rel = [p[c] - geoms.pos[safe, c] for c in range(3)]
    lo = [(rel[0] * rot_s[:, 0, k] + rel[1] * rot_s[:, 1, k] + rel[2] * rot_s[:, 2, k]) * inv_r2[:, k]
          for k in range(3)]
    n_sph = [rot_s[:, c, 0] * lo[0] + rot_s[:, c, 1] * lo[1] + rot_s[:, c, 2] * lo[2] for c in range(3)]
    nw = [jnp.where(is_sph, n_sph[c], jnp.where(is_pl, n_pl[c], n_bc[c])) for c in range(3)]
    inv_n = 1.0 / jnp.maximum(jnp.sqrt(nw[0] * nw[0] + nw[1] * nw[1] + nw[2] * nw[2]), _EPS)
    nw = tuple(c * inv_n for c in nw)
    rgb = shade_gl(geoms, lights, safe, hit, p, nw, cam_pos, cam_rot[:, 0], rgb_scale).reshape(size, size, 3)
    return RenderOut(rgb=rgb, depth=depth, seg=seg)


def supports_fast_path(geoms: SceneGeoms) -> bool:
    """Host-side check that every valid box/cylinder of a table (or a stacked batch) is a vertical extrusion,
    which `render_fast` requires (spheres and the plane floor are always fine; mesh triangles too: `render_view`
    draws them in their own pass, `render.mesh`, after either ray caster)."""
    typ, rot, valid = (np.asarray(x) for x in (geoms.type, geoms.rot, geoms.valid))
    extr = valid & ((typ == BOX) | (typ == CYLINDER))
    return bool(np.all(np.abs(rot[..., 2, 2])[extr] > _UPRIGHT))
