"""The shading of `shading.shade_gl` as one Pallas kernel (GPU: Triton lowering; elsewhere interpreted).

XLA runs the three shading stages (the Gouraud vertices of each hit's tessellation triangle, the texel, the
lighting: three vertices x (headlight + the light slots) of square roots, divisions and `exp(e log x)` powers) as
dozens of fusions whose per-pixel intermediates go through memory, with the winners' geom fields gathered and
transposed once per stage; on an H100 that was 80 % of the render (docs/PERFORMANCE.md). Here a program shades a
block of pixels with everything in registers: it reads each pixel's winning slot, hit point and normal once,
gathers its geom's fields from a small per-view table (`_geom_table`, where what depends only on the geom and the
view is done beforehand), and writes its colour. The arithmetic is `shading._gouraud_vertices`, `shading.texture`,
`shading.vertex_light` and `shade_gl`'s fold written per component (Triton holds no [3, ...] arrays: every value
is a pixel block or a scalar), in the same order of operations.

The kernel returns the colour times 255 before rounding (Triton has no round-half-even); `shade_gl` rounds.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import pallas as pl

from tvenet_jax.sim.geoms import (
    BOX,
    CYLINDER,
    ELLIPSOID,
    PLANE,
    SPHERE,
    UV_BOX,
    UV_CAP_TOP,
    UV_CYLINDER,
    UV_NONE,
    UV_PLANE,
    UV_PLANE_INF,
    UV_SPHERE,
    ellipsoid_radii,
)

_EPS = 1e-6  # shading._EPS
# Typed, not Python, constants in `where`: Pallas's Triton rule gives a weak-typed literal case the predicate's
# dtype (i1), and the GPU's Triton verifier then rejects the select.
_ZERO, _ONE = np.float32(0.0), np.float32(1.0)
# Per light slot, the scalars the kernel reads (in this order): position, direction, its unit vector, diffuse,
# light ambient, specular, attenuation (3 each), cutoff cosine, exponent, directional and valid (0/1).
_PER_LIGHT = 3 * 7 + 4
_HEAD = 15  # eye, forward (the headlight's direction), ambient, headlight diffuse, headlight specular


def _pack(lights, eye, forward):
    """float32[15 + 25 L]: the view's constants (lights: `shading.Lights`, capacity L) in the order the kernel reads
    them."""
    dn = lights.dir / jnp.maximum(jnp.linalg.norm(lights.dir, axis=-1, keepdims=True), _EPS)  # as vertex_light's
    per = [lights.pos, lights.dir, dn, lights.diffuse, lights.light_ambient, lights.specular, lights.attenuation,
           lights.cutoff_cos[:, None], lights.exponent[:, None], lights.directional[:, None].astype(jnp.float32),
           lights.valid[:, None].astype(jnp.float32)]
    head = [eye, forward, lights.ambient, lights.headlight, lights.head_specular]
    return jnp.concatenate([jnp.concatenate(head).astype(jnp.float32),
                            jnp.concatenate(per, axis=1).astype(jnp.float32).reshape(-1)])


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _unit(v):
    norm = jnp.maximum(jnp.sqrt(_dot(v, v)), _EPS)
    return tuple(c / norm for c in v)


def _pow(x, e):
    return jnp.where(x > 0, jnp.exp(e * jnp.log(jnp.maximum(x, 1e-30))), jnp.where(e == 0, _ONE, _ZERO))


def _vertex_light(c, n_lights, p, n, shin):
    """`shading.vertex_light` per component: p, n (x, y, z) pixel blocks; c(i) the i-th packed constant."""
    eye, fwd = (c(0), c(1), c(2)), (c(3), c(4), c(5))
    v = _unit(tuple(eye[k] - p[k] for k in range(3)))
    srm = 128.0 * shin
    hl = tuple(-x for x in fwd)
    ndl = _dot(n, hl)
    sp = jnp.where(ndl > 0, _pow(jnp.maximum(_dot(n, _unit(tuple(hl[k] + v[k] for k in range(3)))), 0.0), srm), _ZERO)
    amb = [c(6 + k) + jnp.maximum(ndl, 0.0) * c(9 + k) for k in range(3)]
    spc = [sp * c(12 + k) for k in range(3)]
    for i in range(n_lights):
        b = _HEAD + i * _PER_LIGHT
        lpos, ldir, dn = (tuple(c(b + 3 * j + k) for k in range(3)) for j in range(3))
        diffuse, lamb, lspec, att3 = (tuple(c(b + 9 + 3 * j + k) for k in range(3)) for j in range(4))
        cutoff, expo, directional, valid = c(b + 21), c(b + 22), c(b + 23) > 0.5, c(b + 24) > 0.5
        raw = tuple(jnp.where(directional, -ldir[k], lpos[k] - p[k]) for k in range(3))
        dist = jnp.sqrt(_dot(raw, raw))
        dmax = jnp.maximum(dist, _EPS)
        lv = tuple(x / dmax for x in raw)
        att = jnp.where(directional, _ONE, 1.0 / jnp.maximum(att3[0] + att3[1] * dist + att3[2] * dist * dist, _EPS))
        cos_sp = -_dot(lv, dn)
        spot = jnp.where(cos_sp >= cutoff, _pow(jnp.maximum(cos_sp, 0.0), expo), _ZERO)
        scale = jnp.where(valid, att * jnp.where(directional, _ONE, spot), _ZERO)
        ndl = _dot(n, lv)
        half = _unit(tuple(lv[k] + v[k] for k in range(3)))
        sp = jnp.where(ndl > 0, _pow(jnp.maximum(_dot(n, half), 0.0), srm), _ZERO) * scale
        ndl = jnp.maximum(ndl, 0.0) * scale
        amb = [amb[k] + scale * lamb[k] + ndl * diffuse[k] for k in range(3)]
        spc = [spc[k] + sp * lspec[k] for k in range(3)]
    return amb, spc


# The per-geom table of `shade_pixels` (float32[G, _F]): what its gathers read, in this order.
_TYPE, _POS, _ROT, _SIZE, _RGB, _MAT, _UV, _TESS, _ORIGIN, _DCELL, _HALF = 0, 1, 4, 13, 16, 19, 22, 25, 28, 30, 32
_F = 35  # _MAT: specular, shininess, emission; _UV: scale_s, scale_t, mode; _TESS: numquads >= 1, is box, is plane
PIXEL_BLOCK = 512  # pixels per program of `shade_pixels`


def _geom_table(geoms, rgb_scale, eye):
    """float32[G * _F], padded to a power of two: the slots' fields `shade_pixels` reads, with what depends only on
    the geom and the view done here (the scaled colour, the plane's camera-following grid origin, the texture's
    unit-shape half sizes) as `shading._gouraud_vertices` and `shading.texture` compute it per pixel."""
    g = geoms.type.shape[0]
    gt, size, tess, rot, pos = geoms.type, geoms.size, geoms.tess, geoms.rot, geoms.pos
    rgb = geoms.rgb if rgb_scale is None else geoms.rgb * rgb_scale
    flags = jnp.stack([jnp.maximum(tess[:, 0], 1.0), ((gt == BOX) & (tess[:, 0] > 0)).astype(jnp.float32),
                       ((gt == PLANE) & (tess[:, 2] > 0)).astype(jnp.float32)], -1)
    rel = eye[None] - pos  # [G, 3]
    cl = jnp.stack([rot[:, 0, c] * rel[:, 0] + rot[:, 1, c] * rel[:, 1] + rot[:, 2, c] * rel[:, 2] for c in range(2)],
                   -1)
    q = tess[:, 4:6]
    origin = jnp.where(q > 0, q * jnp.round(cl / jnp.maximum(q, _EPS)), 0.0) + tess[:, 0:2]
    radii = ellipsoid_radii(gt, size)
    half = jnp.where((gt == CYLINDER)[:, None], jnp.stack([size[:, 0], size[:, 0], size[:, 1]], -1),
                     jnp.where(((gt == SPHERE) | (gt == ELLIPSOID))[:, None], radii, size))
    cols = [gt[:, None].astype(jnp.float32), pos, rot.reshape(g, 9), size, rgb,
            jnp.stack([geoms.specular, geoms.shininess, geoms.emission], -1), geoms.uv, flags, origin,
            jnp.maximum(tess[:, 2:4], _EPS), half]
    table = jnp.concatenate([c.astype(jnp.float32) for c in cols], -1)
    assert table.shape[1] == _F, table.shape
    flat = table.reshape(-1)
    return jnp.pad(flat, (0, pl.next_power_of_2(flat.shape[0]) - flat.shape[0]))


def _texture(g, tex_ref, tsize, safe, loc):
    """`shading.texture` per component: the texel (r, g, b) blocks at hit points loc (x, y, z) in their geoms'
    frames; g(j) gathers table field j of each pixel's geom; tex_ref the flattened tiles `SceneGeoms.tex`."""
    mode = g(_UV + 2)
    x, y, z = (loc[k] / jnp.maximum(g(_HALF + k), _EPS) for k in range(3))
    ax, ay, az = jnp.abs(x), jnp.abs(y), jnp.abs(z)
    fx = (ax >= ay) & (ax >= az)
    fz = ~fx & (az >= ay)
    u_box, v_box = 0.5 * (jnp.where(fx, y, x) + 1.0), 0.5 * (1.0 - jnp.where(fz, y, z))
    sx, sy = jnp.maximum(g(_SIZE), _EPS), jnp.maximum(g(_SIZE + 1), _EPS)
    u_pl, v_pl = (loc[0] + sx) / (2.0 * sx), 1.0 - (loc[1] + sy) / (2.0 * sy)
    a = jnp.arctan2(y, x) / (2.0 * np.pi)
    u_az = jnp.where(a < 0, a + 1.0, a)
    el = jnp.arcsin(jnp.clip(z, -1.0, 1.0)) / np.pi
    cap = az >= 1.0 - 1e-4
    m = lambda k: mode == np.float32(k)  # noqa: E731
    u = jnp.where(m(UV_BOX), u_box, jnp.where(m(UV_PLANE), u_pl, jnp.where(
        m(UV_PLANE_INF), 0.5 * loc[0], jnp.where(m(UV_CYLINDER) & cap, 0.5 + 0.5 * x, u_az))))
    v = jnp.where(m(UV_BOX), v_box, jnp.where(m(UV_PLANE), v_pl, jnp.where(m(UV_PLANE_INF), -0.5 * loc[1], jnp.where(
        m(UV_CYLINDER), jnp.where(cap, 0.5 + 0.5 * y, 0.5 * (1.0 - z)), jnp.where(
            m(UV_SPHERE), 0.5 - el, jnp.where(m(UV_CAP_TOP), 1.0 - 2.0 * el, -2.0 * el))))))
    off = jnp.where(m(UV_PLANE_INF), np.float32(-0.5), _ZERO)
    idx = []
    for k, uk in enumerate((u, v)):
        st = g(_UV + k) * uk + off
        idx.append(jnp.clip(jnp.floor((st - jnp.floor(st)) * tsize).astype(jnp.int32), 0, tsize - 1))
    flat = ((safe * tsize + idx[1]) * tsize + idx[0]) * 3
    return tuple(jnp.where(m(UV_NONE), _ONE, tex_ref[flat + k]) for k in range(3))


def _gouraud(g, p, loc, quad_split_013):
    """`shading._gouraud_vertices` per component: the three vertices ((x, y, z) blocks, world) of the triangle
    holding each hit, or the hit itself where the geom is lit per pixel, and their weights."""
    size = tuple(g(_SIZE + k) for k in range(3))
    nq, is_box, is_plane = g(_TESS), g(_TESS + 1) > 0.5, g(_TESS + 2) > 0.5
    r = tuple(jnp.abs(loc[k]) / jnp.maximum(size[k], _EPS) for k in range(3))
    kx = (r[0] >= r[1]) & (r[0] >= r[2])
    ky = ~kx & (r[1] >= r[2])
    kz = ~kx & ~ky
    sign = jnp.sign(jnp.where(kx, loc[0], jnp.where(ky, loc[1], loc[2])))
    sign = jnp.where(sign == 0, _ONE, sign)
    a_loc, b_loc = jnp.where(kx, loc[1], loc[0]), jnp.where(kz, loc[1], loc[2])
    a_half, b_half = jnp.where(kx, size[1], size[0]), jnp.where(kz, size[1], size[2])
    fa = (a_loc / jnp.maximum(a_half, _EPS) + 1.0) * 0.5 * nq
    fb = (b_loc / jnp.maximum(b_half, _EPS) + 1.0) * 0.5 * nq
    anti_box = ((kz | kx) & (sign > 0)) | (ky & (sign < 0))
    origin, dcell = (g(_ORIGIN), g(_ORIGIN + 1)), (g(_DCELL), g(_DCELL + 1))
    ga = jnp.where(is_box, fa, (loc[0] - origin[0]) / dcell[0])
    gb = jnp.where(is_box, fb, (loc[1] - origin[1]) / dcell[1])
    ia = jnp.where(is_box, jnp.clip(jnp.floor(ga), 0.0, nq - 1.0), jnp.floor(ga))
    ib = jnp.where(is_box, jnp.clip(jnp.floor(gb), 0.0, nq - 1.0), jnp.floor(gb))
    u, w = jnp.clip(ga - ia, 0.0, 1.0), jnp.clip(gb - ib, 0.0, 1.0)
    anti = (is_box & anti_box) | ~is_box  # a plane's quads are listed like the box's +z face
    if not quad_split_013:
        anti = ~anti
    low, first = u + w <= 1.0, u >= w
    one, zero = jnp.full_like(u, _ONE), jnp.full_like(u, _ZERO)

    def sel(a_low, a_high, m_first, m_second):
        return jnp.where(anti, jnp.where(low, a_low, a_high), jnp.where(first, m_first, m_second))

    du = (sel(zero, one, zero, zero), one, sel(zero, zero, one, zero))
    dw = (zero, sel(zero, one, zero, one), one)
    wts = (sel(1.0 - u - w, 1.0 - w, 1.0 - u, 1.0 - w), sel(u, u + w - 1.0, u - w, u), sel(w, 1.0 - u, w, w - u))
    tessellated = is_box | is_plane
    box_n = sign * jnp.where(kx, size[0], jnp.where(ky, size[1], size[2]))
    pos = tuple(g(_POS + k) for k in range(3))
    verts = []
    for j in range(3):
        ca, cb = ia + du[j], ib + dw[j]
        box_a = (2.0 * ca / nq - 1.0) * a_half
        box_b = (2.0 * cb / nq - 1.0) * b_half
        box = (jnp.where(kx, box_n, box_a), jnp.where(kx, box_a, jnp.where(kz, box_b, box_n)),
               jnp.where(kz, box_n, box_b))
        plane = (origin[0] + ca * dcell[0], origin[1] + cb * dcell[1], zero)
        lc = tuple(jnp.where(is_box, box[k], plane[k]) for k in range(3))
        world = tuple(pos[c] + (g(_ROT + 3 * c) * lc[0] + g(_ROT + 3 * c + 1) * lc[1] + g(_ROT + 3 * c + 2) * lc[2])
                      for c in range(3))
        verts.append(tuple(jnp.where(tessellated, world[k], p[k]) for k in range(3)))
    first_only = (one, zero, zero)
    return verts, tuple(jnp.where(tessellated, wts[j], first_only[j]) for j in range(3))


def _shade_kernel(n_lights, tsize, quad_split_013, c_ref, tab_ref, tex_ref, slot_ref, p_ref, n_ref, out_ref):
    """One block of pixels: slot [B] the winning slot (-1: no hit); p, n [3, B] hit points and unit normals; tab the
    geom table (`_geom_table`), tex the flattened texture tiles; out [3, B] colour x 255."""
    slot = slot_ref[...]
    hit = slot >= 0
    safe = jnp.maximum(slot, 0)
    base = safe * _F
    fields = {}

    def g(j):  # field j of every pixel's geom, gathered once per block however often the stages read it
        if j not in fields:
            fields[j] = tab_ref[base + j]
        return fields[j]

    c = lambda i: c_ref[i]  # noqa: E731
    p = tuple(p_ref[k, :] for k in range(3))
    n = tuple(n_ref[k, :] for k in range(3))
    rel = tuple(p[k] - g(_POS + k) for k in range(3))
    loc = tuple(g(_ROT + c0) * rel[0] + g(_ROT + 3 + c0) * rel[1] + g(_ROT + 6 + c0) * rel[2] for c0 in range(3))
    verts, weights = _gouraud(g, p, loc, quad_split_013)
    texel = _texture(g, tex_ref, tsize, safe, loc)
    rgb = tuple(g(_RGB + k) for k in range(3))
    spec, shin, emis = g(_MAT), g(_MAT + 1), g(_MAT + 2)
    col = None
    for j in range(3):
        amb, spc = _vertex_light(c, n_lights, verts[j], n, shin)
        vc = [weights[j] * jnp.clip(rgb[k] * (emis + amb[k]) + spec * spc[k], 0.0, 1.0) for k in range(3)]
        col = vc if col is None else [col[k] + vc[k] for k in range(3)]
    for k in range(3):
        out_ref[k, :] = jnp.where(hit, jnp.clip(col[k] * texel[k], 0.0, 1.0), _ZERO) * 255.0


@functools.partial(jax.jit, static_argnames=("quad_split_013", "interpret"))
def shade_pixels(geoms, lights, safe, hit, p, n, eye, forward, rgb_scale=None, *, quad_split_013: bool = True,
                 interpret: bool = False):
    """float32[3, R]: 255 x the colour `shading.shade_gl` computes (before rounding), with its three stages (the
    Gouraud vertices, the texel, the lighting) in one kernel that reads each pixel's hit and normal once and
    gathers its geom's fields from a per-view table.

    geoms `SceneGeoms`; lights `shading.Lights`; safe int32[R] winning slot (0 where none); hit bool[R]; p, n
    float[3, R] world hit points and unit normals; eye, forward float[3]; rgb_scale optional float[G, 3].
    interpret: Pallas's interpreter (any backend) instead of the compiled kernel (a GPU)."""
    r = hit.shape[0]
    tsize = geoms.tex.shape[1]
    blk = min(PIXEL_BLOCK, pl.next_power_of_2(r))
    rp = pl.cdiv(r, blk) * blk
    consts = _pack(lights, eye, forward)
    table = _geom_table(geoms, rgb_scale, eye)
    # Inputs as they are (interleaved texels, the hit folded into the slot): a split, stack or cast here is a copy
    # of every view's textures or pixels, which the profile showed at a tenth of the kernel's time.
    tex = geoms.tex.astype(jnp.float32).reshape(-1)
    tex = jnp.pad(tex, (0, pl.next_power_of_2(tex.shape[0]) - tex.shape[0]))
    slot = jnp.pad(jnp.where(hit, safe, -1).astype(jnp.int32), (0, rp - r), constant_values=-1)
    pts = [jnp.pad(x.astype(jnp.float32), ((0, 0), (0, rp - r))) for x in (p, n)]
    kwargs = {}
    if not interpret:
        from jax.experimental.pallas import triton as pltriton  # the GPU's lowering; importing it needs no GPU

        kwargs["compiler_params"] = pltriton.CompilerParams(num_warps=4, num_stages=1)
    whole = lambda x: pl.BlockSpec(x.shape, lambda i: (0,))  # noqa: E731
    out = pl.pallas_call(
        functools.partial(_shade_kernel, lights.valid.shape[0], tsize, quad_split_013),
        out_shape=jax.ShapeDtypeStruct((3, rp), jnp.float32),
        grid=(rp // blk,),
        in_specs=[whole(consts), whole(table), whole(tex), pl.BlockSpec((blk,), lambda i: (i,)),
                  pl.BlockSpec((3, blk), lambda i: (0, i)), pl.BlockSpec((3, blk), lambda i: (0, i))],
        out_specs=pl.BlockSpec((3, blk), lambda i: (0, i)),
        interpret=interpret,
        name="shade_pixels",
        **kwargs,
    )(consts, table, tex, slot, *pts)
    return out[:, :r]
