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
share horizontal rays along columns, so step 1 runs per pixel, inside each scanned chunk's hit search for that
chunk's slots only (an [H, W, slots] table would be ~40 MB at 128^2 with 150 slots), and the culling order uses
a cheap per-slot lower bound of the nearest entry (`_wedge_key`) instead of the exact minimum over rays; exactness
is unchanged.
"""

from __future__ import annotations

import functools

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from tvenet_jax.render.nearest_kernel import nearest_extrusions
from tvenet_jax.render.raycast import Lights, RenderOut, exact_float32
from tvenet_jax.render.shading import shade_gl
from tvenet_jax.sim.geoms import BOX, CYLINDER, ELLIPSOID, PLANE, SPHERE, SceneGeoms, ellipsoid_radii, type_ranges

OUTPUTS = ("rgb_depth_seg", "depth_seg", "rgb_depth")
KERNELS = ("auto", "xla", "pallas")
_INF = 1e9
_EPS = 1e-6
_UPRIGHT = 1.0 - 1e-4  # |rot[2, 2]| above this: the geom's local z axis is vertical


def _safe(d):
    return jnp.where(jnp.abs(d) < _EPS, jnp.where(d < 0, -_EPS, _EPS), d)


def _footprint(fields, o, dh, tabled: bool):
    """2-D footprint test of horizontal rays (forward component 1) against box/cylinder slots.

    fields: the slots' (type, pos, rot, size, valid), leading axis F (`geoms.type[:n]`, ...); o float[3] camera
    position; dh float[..., 2] the rays' world (x, y). tabled: every ray against every slot through matmuls
    (dh [..., W, 2] -> [..., W, F], the pinhole's per-column table); else elementwise, dh broadcasting against F
    ([H, W, 1, 2] -> [H, W, F] for a chunk of slots, [F, 2] for one slot per ray), which fuses into its consumer.
    Returns (t0, t1, nx, ny): planar depths where each ray enters / leaves the footprint (t0 = +inf, t1 = -inf where
    it misses, the slot is invalid or not upright, or the footprint is behind) and the world side-face normal at
    entry.
    """
    typ, pos, rot, size, valid = fields
    if tabled:
        dot, per_ray = (lambda d, w: d @ w.T), (lambda x: x[..., None])
        norm2 = jnp.sum(dh * dh, -1)
    else:  # two-term sums, not a reduction: a reduce would end the fusion and write [H, W, F] arrays to memory
        dot, per_ray = (lambda d, w: d[..., 0] * w[:, 0] + d[..., 1] * w[:, 1]), (lambda x: x)
        norm2 = dh[..., 0] * dh[..., 0] + dh[..., 1] * dh[..., 1]
    rel = o[None, :2] - pos[:, :2]  # [F, 2]
    ax, ay = rot[:, :2, 0], rot[:, :2, 1]  # [F, 2] horizontal parts of the local x and y axes
    # Box: slab test in the box's yaw frame.
    olx, oly = jnp.sum(rel * ax, -1), jnp.sum(rel * ay, -1)  # [F]
    dlx, dly = dot(dh, ax), dot(dh, ay)
    ix, iy = 1.0 / _safe(dlx), 1.0 / _safe(dly)
    tx1, tx2 = (-size[:, 0] - olx) * ix, (size[:, 0] - olx) * ix
    ty1, ty2 = (-size[:, 1] - oly) * iy, (size[:, 1] - oly) * iy
    txn, tyn = jnp.minimum(tx1, tx2), jnp.minimum(ty1, ty2)
    b_t0 = jnp.maximum(txn, tyn)
    b_t1 = jnp.minimum(jnp.maximum(tx1, tx2), jnp.maximum(ty1, ty2))
    use_y = tyn > txn  # the reference's argmax picks x on ties
    sx, sy = -jnp.sign(dlx), -jnp.sign(dly)
    b_nx = jnp.where(use_y, sy * ay[:, 0], sx * ax[:, 0])
    b_ny = jnp.where(use_y, sy * ay[:, 1], sx * ax[:, 1])
    # Cylinder: the circle of radius size[0].
    r = size[:, 0]
    a = per_ray(norm2)
    b = 2.0 * dot(dh, rel)
    c = jnp.sum(rel * rel, -1) - r**2
    disc = b * b - 4.0 * a * c
    sq = jnp.sqrt(jnp.maximum(disc, 0.0))
    den = jnp.maximum(2.0 * a, _EPS)
    c_t0, c_t1 = (-b - sq) / den, (-b + sq) / den
    rr = jnp.maximum(r, _EPS)
    c_nx = (rel[:, 0] + c_t0 * per_ray(dh[..., 0])) / rr
    c_ny = (rel[:, 1] + c_t0 * per_ray(dh[..., 1])) / rr

    is_box, is_cyl = typ == BOX, typ == CYLINDER
    t0 = jnp.where(is_box, b_t0, c_t0)
    t1 = jnp.where(is_box, b_t1, c_t1)
    upright = jnp.abs(rot[:, 2, 2]) > _UPRIGHT
    ok = (valid & upright & (is_box | is_cyl)) & (t0 <= t1) & (t1 > _EPS) & (is_box | (disc > 0))
    return (jnp.where(ok, t0, _INF), jnp.where(ok, t1, -_INF), jnp.where(is_box, b_nx, c_nx),
            jnp.where(is_box, b_ny, c_ny))


def _wedge_key(fields, o, fwd, left, lat_lo, lat_hi):
    """float[N]: a lower bound of each slot's nearest footprint entry over every horizontal ray o + t (fwd + lat
    left), lat in [lat_lo, lat_hi] (+inf where the slot's bounding circle misses that wedge, or the slot is not
    drawn). Cheap per slot, where the exact key of a per-pixel ray table would cost a pass over pixels x slots."""
    typ, pos, rot, size, valid = fields
    relx, rely = pos[:, 0] - o[0], pos[:, 1] - o[1]
    u, v = relx * fwd[0] + rely * fwd[1], relx * left[0] + rely * left[1]  # centre in the camera's (forward, left)
    is_box, is_cyl = typ == BOX, typ == CYLINDER
    radius = jnp.where(is_box, jnp.sqrt(size[:, 0] ** 2 + size[:, 1] ** 2), size[:, 0])

    def ray_dist(lat):  # distance from the centre to the half-line s (1, lat), s >= 0
        n = jnp.sqrt(1.0 + lat * lat)
        s = jnp.maximum((u + v * lat) / n, 0.0)
        return jnp.sqrt((u - s / n) ** 2 + (v - s * lat / n) ** 2)

    inside = (u > 0) & (v >= lat_lo * u) & (v <= lat_hi * u)
    meets = jnp.minimum(ray_dist(lat_lo), ray_dist(lat_hi)) <= radius + 1e-3
    drawn = valid & (jnp.abs(rot[:, 2, 2]) > _UPRIGHT) & (is_box | is_cyl)
    # 1 mm below the disc's nearest point: the float32 entry depths of the footprint tests round by ~1e-4 m.
    return jnp.where(drawn & (meets | inside), jnp.maximum(u - radius - 1e-3, 0.0), _INF)


@flax.struct.dataclass
class ColumnFootprints:
    """A pinhole view's footprint tests of the N box/cylinder slots (slots [0, N)), tabled per image column (the
    column's pixels share its horizontal ray): t0, t1, nx, ny float32[1, W, N] (see `_footprint`); zlo, zhi
    float32[N] vertical extent; key float32[N] the smallest t0 over all columns (negative where the camera is
    inside the footprint; +inf: no ray meets the slot), the scan's culling order."""

    zlo: jnp.ndarray
    zhi: jnp.ndarray
    key: jnp.ndarray
    t0: jnp.ndarray
    t1: jnp.ndarray
    nx: jnp.ndarray
    ny: jnp.ndarray

    def entry_exit(self, slots):
        """(t0, t1) float[1, W, M] of the slots int[M]."""
        return self.t0[..., slots], self.t1[..., slots]

    def at(self, rows, cols, slots):
        """(t0, nx, ny) float[R] of pixels (rows, cols int[R]) against one slot each (slots int[R])."""
        return self.t0[0, cols, slots], self.nx[0, cols, slots], self.ny[0, cols, slots]


@flax.struct.dataclass
class PixelFootprints:
    """A calibrated camera's footprint tests: its ray table has one horizontal ray per pixel, so nothing is tabled
    (an [H, W, N] table is ~40 MB at 128^2 for N = 150); `entry_exit` tests each scanned chunk's slots per pixel.
    fields: the N slots' (type, pos, rot, size, valid); o float32[3]; dh float32[H, W, 2]; zlo, zhi as in
    `ColumnFootprints`; key float32[N] a lower bound of every ray's entry (`_wedge_key`; +inf: no ray meets it)."""

    zlo: jnp.ndarray
    zhi: jnp.ndarray
    key: jnp.ndarray
    fields: tuple
    o: jnp.ndarray
    dh: jnp.ndarray

    def entry_exit(self, slots):
        """(t0, t1) float[H, W, M] of the slots int[M]."""
        t0, t1, _, _ = _footprint(tuple(x[slots] for x in self.fields), self.o, self.dh[..., None, :], False)
        return t0, t1

    def at(self, rows, cols, slots):
        """(t0, nx, ny) float[R] of pixels (rows, cols int[R]) against one slot each (slots int[R])."""
        t0, _, nx, ny = _footprint(tuple(x[slots] for x in self.fields), self.o, self.dh[rows, cols], False)
        return t0, nx, ny


Footprints = ColumnFootprints | PixelFootprints


def _footprints(geoms: SceneGeoms, n: int, o, dh, wedge=None) -> Footprints:
    """o float[3] camera position; dh float[1, W, 2] one horizontal ray per image column (pinhole: tabled), or
    float[H, W, 2] one per pixel (a calibrated camera's ray table) with wedge = (fwd, left, lat_lo, lat_hi) the
    camera's horizontal axes and the range of its rays' left / forward ratios (for the key's bound)."""
    fields = (geoms.type[:n], geoms.pos[:n], geoms.rot[:n], geoms.size[:n], geoms.valid[:n])
    typ, pos, size = fields[0], fields[1], fields[3]
    half_h = jnp.where(typ == BOX, size[:, 2], size[:, 1])
    zlo, zhi = pos[:, 2] - half_h, pos[:, 2] + half_h
    if wedge is None:
        t0, t1, nx, ny = _footprint(fields, o, dh, True)
        return ColumnFootprints(zlo=zlo, zhi=zhi, key=jnp.min(t0.reshape(-1, n), axis=0), t0=t0, t1=t1, nx=nx,
                                ny=ny)
    return PixelFootprints(zlo=zlo, zhi=zhi, key=_wedge_key(fields, o, *wedge), fields=fields, o=o, dh=dh)


def _chunk_hits(fp: Footprints, slots, oz, inv_dz):
    """Nearest hit over box/cylinder `slots` int[M] for every pixel: (t float[H, W], slot int32[H, W]).
    inv_dz float[H, 1] (per row) or [H, W] (per pixel), broadcast against the footprints' [1 or H, W, M]."""
    tza = (fp.zlo[slots] - oz) * inv_dz[..., None]  # [H, 1 or W, M]
    tzb = (fp.zhi[slots] - oz) * inv_dz[..., None]
    tlo, thi = jnp.minimum(tza, tzb), jnp.maximum(tza, tzb)
    t0, t1 = fp.entry_exit(slots)
    enter = jnp.maximum(t0, tlo)  # [H, W, M]
    leave = jnp.minimum(t1, thi)
    t = jnp.where((enter <= leave) & (enter > _EPS), enter, _INF)
    return jax.lax.platform_dependent(t, slots, cpu=_first_min_two_passes, default=_first_min_argmin)


def _first_min_argmin(t, slots):
    """(min over the last axis of t float[..., M], the slot int32[...] where it is first reached)."""
    return jnp.min(t, axis=-1), slots[jnp.argmin(t, axis=-1)].astype(jnp.int32)


def _first_min_two_passes(t, slots):
    """`_first_min_argmin` as two plain reductions: the min, then the lowest slot at that depth (`slots` is
    ascending, so that is argmin's first index). Same result; XLA:CPU runs argmin's (value, index) reduction
    1.2-1.4x slower (the whole render, 16 envs at 128^2 on a 2-core EPYC). On a GPU not yet timed, so not used there."""
    tmin = jnp.min(t, axis=-1)
    slot = jnp.min(jnp.where(t == tmin[..., None], slots.astype(jnp.int32), jnp.iinfo(jnp.int32).max), axis=-1)
    return tmin, slot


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


def _nearest(geoms: SceneGeoms, fp: Footprints, n: int, o, dh, dz, visible_chunk: int, kernel: str = "xla"):
    """Exact nearest hit per pixel over all slots: (t float[H, W], slot int32[H, W], -1 where none). kernel (see
    `render_fast`) picks the box/cylinder scan of a pinhole view: "xla" the chunk loop below, "pallas" the tiled
    kernel of `nearest_kernel` (compiled on a GPU, interpreted elsewhere), "auto" the kernel on a CUDA GPU."""
    bt, bi = _spheres_and_plane(geoms, o, dh, dz)
    inv_dz = 1.0 / _safe(dz)
    if kernel == "xla" or not isinstance(fp, ColumnFootprints):
        return _chunk_scan(fp, n, o, inv_dz, bt, bi, visible_chunk)

    def tiled(interpret):
        return lambda: nearest_extrusions(fp.t0[0], fp.t1[0], fp.zlo, fp.zhi, fp.key, o[2], inv_dz[:, 0], bt, bi,
                                          interpret=interpret)

    default = tiled(True) if kernel == "pallas" else lambda: _chunk_scan(fp, n, o, inv_dz, bt, bi, visible_chunk)
    return jax.lax.platform_dependent(cuda=tiled(False), default=default)


def _chunk_scan(fp: Footprints, n: int, o, inv_dz, bt, bi, visible_chunk: int):
    """`_nearest`'s box/cylinder part in XLA: chunks of `visible_chunk` slots, nearest first, merged into (bt, bi)."""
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


def auto_uses_kernels(backend: str, device_count: int) -> bool:
    """Whether "auto" picks the Pallas kernels (then still only in a program lowered for a CUDA GPU). Not with
    several devices: a Pallas call is one custom call, which XLA's SPMD partitioner cannot split over the devices
    that the env batch is sharded over (training.sharding), so it would run every env on every device. Not where
    JAX's backend is the CPU: the program would be XLA's all the same, but tracing the kernels' bodies would add
    ~0.3 s to every render compile."""
    return backend != "cpu" and device_count == 1


@functools.partial(jax.jit, static_argnames=("size", "chunk", "outputs", "kernel", "shade_kernel"))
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
    kernel: str = "auto",
    shade_kernel: str = "auto",
) -> RenderOut:
    """Render one view of a level camera (same arguments and result as `raycast.render`).

    cam_pos float[3]; cam_rot float[3, 3] columns forward, left, up with up = world z (`yaw_camera_rot`); hfov
    radians; rgb_scale optional float[G, 3]. `chunk` is how many box/cylinder slots one pass tests per pixel
    (nearest first; exact for any value). `outputs` see the module doc. rays: optional float[S, S, 3] body-frame
    ray of every pixel (forward > 0, any length; `core.camera.sim_ray_table` of a calibrated camera) instead of
    the hfov pinhole; depth stays planar (along forward). Its pixels do not share columns, so the footprint test
    runs per pixel and scanned chunk instead of once per column.
    kernel: how a pinhole view finds its nearest box/cylinder hits: "auto" (the Pallas kernel of
    `nearest_kernel` on a CUDA GPU when it is the only device, else the XLA chunk scan), "xla", or "pallas"
    (interpreted off a GPU: slow, for tests). The pictures are the same. shade_kernel: the shading (Gouraud vertices,
    texture, lighting) in XLA ("xla") or as one Pallas kernel, `shading_kernel.shade_pixels` ("auto": as for
    `kernel`; "pallas": everywhere, interpreted off a GPU); pictures within 1/255, 1.76x the render on an H100.
    Returns RenderOut with size x size pixels; fields not in `outputs` are zeros.
    """
    if geoms.mesh is not None:
        raise ValueError("this table has mesh triangles (geoms.mesh), which this ray caster does not draw: render it "
                         "with tvenet_jax.render.render_view (adds the triangle pass)")
    if outputs not in OUTPUTS:
        raise ValueError(f"outputs={outputs!r}; use one of {OUTPUTS}")
    if kernel not in KERNELS:
        raise ValueError(f"kernel={kernel!r}; use one of {KERNELS}")
    if shade_kernel not in KERNELS:
        raise ValueError(f"shade_kernel={shade_kernel!r}; use one of {KERNELS}")
    if not auto_uses_kernels(jax.default_backend(), jax.device_count()):
        kernel = "xla" if kernel == "auto" else kernel
        shade_kernel = "xla" if shade_kernel == "auto" else shade_kernel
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
    wedge = None if rays is None else (cam_rot[:2, 0], cam_rot[:2, 1], jnp.min(lat), jnp.max(lat))
    with jax.named_scope("raycast"):  # names its ops in profiles (bench.trace_top), as do the scopes below
        fp = _footprints(geoms, n, cam_pos, dh, wedge)
        t, idx = _nearest(geoms, fp, n, cam_pos, dh, dz, chunk, kernel)
    hit = idx >= 0
    safe = jnp.maximum(idx, 0)
    depth = jnp.where(hit & (t < far), t, far).astype(jnp.float32)

    if outputs == "rgb_depth":
        seg = jnp.zeros((size, size), jnp.int32)
    else:
        seg = jnp.where(hit, geoms.seg[safe], 0).astype(jnp.int32)
    if outputs == "depth_seg":
        return RenderOut(rgb=jnp.zeros((size, size, 3), jnp.uint8), depth=depth, seg=seg)

    # Normals of the winners (components float[R]): box/cylinder side (from the footprint test) or top/bottom face,
    # sphere, plane.
    with jax.named_scope("normals"):
        r = size * size
        safe, hit, t = safe.reshape(r), hit.reshape(r), t.reshape(r)
        rows, cols = jnp.repeat(jnp.arange(size), size), jnp.tile(jnp.arange(size), size)
        pr = rows if dh.shape[0] > 1 else 0  # horizontal rays per pixel, or per column (pinhole)
        sb = jnp.minimum(safe, n - 1)
        dzp = dz[rows, cols if dz.shape[1] > 1 else 0]
        inv = 1.0 / _safe(dzp)
        tlo = jnp.minimum((fp.zlo[sb] - cam_pos[2]) * inv, (fp.zhi[sb] - cam_pos[2]) * inv)
        fp_t0, fp_nx, fp_ny = fp.at(rows, cols, sb)
        from_z = tlo > fp_t0
        zero = jnp.zeros_like(dzp)
        d = (dh[pr, cols, 0], dh[pr, cols, 1], dzp)
        p = tuple(cam_pos[c] + t * d[c] for c in range(3))
        gt = geoms.type[safe]
        is_sph, is_pl = (gt == SPHERE) | (gt == ELLIPSOID), gt == PLANE
        n_pl = geoms.rot[ranges[PLANE][0], :, 2]  # the one plane slot's normal
        n_bc = (
            jnp.where(from_z, zero, fp_nx),
            jnp.where(from_z, zero, fp_ny),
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
    rgb = shade_gl(geoms, lights, safe, hit, p, nw, cam_pos, cam_rot[:, 0], rgb_scale, kernel=shade_kernel)
    rgb = rgb.reshape(size, size, 3)
    return RenderOut(rgb=rgb, depth=depth, seg=seg)


def supports_fast_path(geoms: SceneGeoms) -> bool:
    """Host-side check that every valid box/cylinder of a table (or a stacked batch) is a vertical extrusion,
    which `render_fast` requires (spheres and the plane floor are always fine; mesh triangles too: `render_view`
    draws them in their own pass, `render.mesh`, after either ray caster)."""
    typ, rot, valid = (np.asarray(x) for x in (geoms.type, geoms.rot, geoms.valid))
    extr = valid & ((typ == BOX) | (typ == CYLINDER))
    return bool(np.all(np.abs(rot[..., 2, 2])[extr] > _UPRIGHT))
