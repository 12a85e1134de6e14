"""Shading as MuJoCo's OpenGL renderer does it (`render_gl3.c`: the fixed-function pipeline), for the ray casters.

MuJoCo draws every geom with OpenGL 1.x lighting, evaluated at the *vertices* of its builtin tessellation and
interpolated over the triangles (Gouraud), then multiplied by the texture (GL_MODULATE). Per vertex, per channel:

    c = clamp(e rgb + a rgb + sum_i att_i spot_i (amb_i rgb + max(n.L_i, 0) dif_i rgb
                                                  + [n.L_i > 0] max(n.h_i, 0)^(128 shininess) spec_i specular))

with the material colour `rgb` (ambient and diffuse: GL_COLOR_MATERIAL), `a` the headlight's ambient (plus 0.3 when
no light is on), a local viewer (h_i = normalise(L_i + V)), the headlight a directional light from the camera along
its forward axis, spotlights with GL's cone (0 beyond `cutoff`, else (-L.d)^exponent) and attenuation
1 / (k0 + k1 r + k2 r^2). Boxes are tessellated into `numquads` x `numquads` quads per face and an infinite plane
into a coarse grid that follows the camera (`tess` in `SceneGeoms`); both are lit per vertex here. Cylinders,
spheres and ellipsoids are finely tessellated in MuJoCo (28 slices x 16 stacks) and are lit per pixel.

Textures use the explicit UVs of the builtin shapes (each box face spans [0, 1]^2, spheres and cylinders are
mapped by azimuth and elevation / height, planes in metres) scaled by the texture matrix (`SceneGeoms.uv`).
Shadows, reflections, fog and skyboxes are not rendered: pixels that hit nothing are black (MuJoCo's clear colour
without a skybox).
"""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp

from tvenet_jax.render.shading_kernel import shade_pixels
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
    SceneGeoms,
    ellipsoid_radii,
)

_EPS = 1e-6
# How OpenGL splits a GL_QUADS quad (v0 v1 v2 v3) into two triangles: (0 1 3)(1 2 3) (Mesa) or (0 1 2)(0 2 3).
QUAD_SPLIT_013 = True


@flax.struct.dataclass
class Lights:
    """Scene lights as MuJoCo's OpenGL renderer uses them, capacity L (unused slots have valid = False).

    pos, dir: float32[L, 3] world position and direction; directional: bool[L] (else a spotlight);
    diffuse, specular, light_ambient: float32[L, 3]; attenuation: float32[L, 3] (constant, linear, quadratic);
    cutoff_cos: float32[L] cosine of the cone half-angle (-1: no cone); exponent: float32[L]; castshadow: bool[L]
    (MuJoCo's shadow maps; not rendered); valid: bool[L];
    ambient: float32[3] the headlight's ambient plus OpenGL's global ambient; headlight, head_specular: float32[3]
    diffuse and specular of the headlight (a directional light along the camera's view axis).
    """

    pos: jnp.ndarray
    dir: jnp.ndarray
    directional: jnp.ndarray
    diffuse: jnp.ndarray
    valid: jnp.ndarray
    ambient: jnp.ndarray
    headlight: jnp.ndarray
    head_specular: jnp.ndarray
    light_ambient: jnp.ndarray
    specular: jnp.ndarray
    attenuation: jnp.ndarray
    cutoff_cos: jnp.ndarray
    exponent: jnp.ndarray
    castshadow: jnp.ndarray


# The per-slot fields of `Lights` (leading axis L); the others are the headlight's and the global ambient.
LIGHT_SLOT_FIELDS = ("pos", "dir", "directional", "diffuse", "valid", "light_ambient", "specular", "attenuation",
                     "cutoff_cos", "exponent", "castshadow")


def _dot(a, b):
    """Dot product over the leading (component) axis: float[3, ...] x float[3, ...] -> float[...]. Written out:
    XLA:CPU (jax 0.10) miscompiles some small-axis reductions of [3, 3, R] arrays for R >= 16384."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _unit(v):
    return v / jnp.maximum(jnp.sqrt(_dot(v, v)), _EPS)[None]


def _pow(x, e):
    """x^e for x >= 0 with 0^0 = 1 (OpenGL's specular and spot exponents)."""
    return jnp.where(x > 0, jnp.exp(e * jnp.log(jnp.maximum(x, 1e-30))), jnp.where(e == 0, 1.0, 0.0))


def _col(v, nd: int):
    """A float[3] vector as float[3, 1, ...] against points float[3, ...] of `nd` dims."""
    return v.reshape((3,) + (1,) * (nd - 1))


def vertex_light(lights: Lights, p, n, eye, forward, shin):
    """(diffuse+ambient light, specular light), float[3, ...] per channel, at points p float[3, ...] with unit
    normals n float[3, ...]: what multiplies the material colour and the material specular in the fixed-function
    equation. eye, forward float[3]; shin float[...] (MuJoCo shininess)."""
    nd = p.ndim
    v = _unit(_col(eye, nd) - p)
    srm = 128.0 * shin
    hl = -_col(forward, nd)  # the headlight: directional, towards the camera
    ndl = _dot(n, hl)
    sp = jnp.where(ndl > 0, _pow(jnp.maximum(_dot(n, _unit(hl + v)), 0.0), srm), 0.0)
    amb = _col(lights.ambient, nd) + jnp.maximum(ndl, 0.0)[None] * _col(lights.headlight, nd)
    spc = sp[None] * _col(lights.head_specular, nd)

    def one_light(amb, spc, li):
        directional = li["directional"]
        raw = jnp.where(directional, -_col(li["dir"], nd), _col(li["pos"], nd) - p)
        dist = jnp.sqrt(_dot(raw, raw))
        lv = raw / jnp.maximum(dist, _EPS)[None]
        ka, kb, kc = li["attenuation"][0], li["attenuation"][1], li["attenuation"][2]
        att = jnp.where(directional, 1.0, 1.0 / jnp.maximum(ka + kb * dist + kc * dist * dist, _EPS))
        dn = li["dir"] / jnp.maximum(jnp.linalg.norm(li["dir"]), _EPS)
        cos_sp = -_dot(lv, _col(dn, nd))
        spot = jnp.where(cos_sp >= li["cutoff_cos"], _pow(jnp.maximum(cos_sp, 0.0), li["exponent"]), 0.0)
        scale = jnp.where(li["valid"], att * jnp.where(directional, 1.0, spot), 0.0)
        ndl = _dot(n, lv)
        sp = jnp.where(ndl > 0, _pow(jnp.maximum(_dot(n, _unit(lv + v)), 0.0), srm), 0.0) * scale
        ndl = jnp.maximum(ndl, 0.0) * scale
        amb = amb + scale[None] * _col(li["light_ambient"], nd) + ndl[None] * _col(li["diffuse"], nd)
        spc = spc + sp[None] * _col(li["specular"], nd)
        return amb, spc

    slots = {k: getattr(lights, k) for k in LIGHT_SLOT_FIELDS if k != "castshadow"}  # shadows: not rendered
    # Unrolled over the L (<= MAX_LIGHTS) slots, so XLA fuses all of them into one pass over the points: a
    # `lax.scan` wrote and re-read the [3, ...] sums once per light (render +8.8 % on an H200 at 1,024 envs, 1.35x
    # one batched CPU render at 128^2; docs/PERFORMANCE.md).
    for i in range(lights.valid.shape[0]):
        amb, spc = one_light(amb, spc, {k: v[i] for k, v in slots.items()})
    return amb, spc


def _rotate_written_out(rot, v):
    """`_rotate` as products and sums."""
    rt = rot.transpose(1, 2, 0)  # [3, M, R]
    out = rt[:, 0] * v[..., 0, None, :]
    for k in range(1, rot.shape[2]):
        out = out + rt[:, k] * v[..., k, None, :]
    return out


def _rotate(rot, v):
    """Per point, rot float[R, 3, M] applied to v float[..., M, R]: float[..., 3, R]. On a GPU written out as products
    and sums: an einsum lowers to a batched small matrix product per point, a library call that fuses with nothing
    (render +11 % at 1,024 envs on an H100); the CPU runs the einsum faster (1.1x). The pictures are bit-identical
    either way (docs/PERFORMANCE.md)."""
    return jax.lax.platform_dependent(
        rot, v, cpu=lambda rot, v: jnp.einsum("rck,...kr->...cr", rot, v), default=_rotate_written_out)


def _local(geoms: SceneGeoms, safe, p):
    """Hit points p float[3, R] in the frames of their geoms: float[3, R]."""
    rel = p - geoms.pos[safe].T
    return _rotate(geoms.rot[safe].transpose(0, 2, 1), rel)


def _gouraud_vertices(geoms: SceneGeoms, safe, loc, eye):
    """The three tessellation vertices (float[3 vertices, 3, R], world) of the triangle holding each hit, and
    their barycentric weights float[3, R]; a hit lit per pixel (not a box or plane) gets weights (1, 0, 0) on its
    own point. loc float[3, R] hit points in their geoms' frames."""
    gt = geoms.type[safe]
    rot = geoms.rot[safe]
    pos = geoms.pos[safe].T  # [3, R]
    size = geoms.size[safe].T
    tess = geoms.tess[safe].T  # [6, R]
    is_box = (gt == BOX) & (tess[0] > 0)
    is_plane = (gt == PLANE) & (tess[2] > 0)

    # Box: the face the point lies on (largest |local / half size|), its in-face axes (a, b) in MuJoCo's order.
    r = jnp.abs(loc) / jnp.maximum(size, _EPS)
    kx = (r[0] >= r[1]) & (r[0] >= r[2])
    ky = ~kx & (r[1] >= r[2])
    kz = ~kx & ~ky
    sign = jnp.sign(jnp.where(kx, loc[0], jnp.where(ky, loc[1], loc[2])))
    sign = jnp.where(sign == 0, 1.0, sign)
    a_loc = jnp.where(kx, loc[1], loc[0])  # faces x: (y, z); faces y: (x, z); faces z: (x, y)
    b_loc = jnp.where(kz, loc[1], loc[2])
    a_half = jnp.where(kx, size[1], size[0])
    b_half = jnp.where(kz, size[1], size[2])
    nq = jnp.maximum(tess[0], 1.0)
    fa = (a_loc / jnp.maximum(a_half, _EPS) + 1.0) * 0.5 * nq
    fb = (b_loc / jnp.maximum(b_half, _EPS) + 1.0) * 0.5 * nq
    # MuJoCo lists the quads of the +z, +x and -y faces as (a0 b0)(a1 b0)(a1 b1)(a0 b1), the others with b reversed.
    anti_box = ((kz | kx) & (sign > 0)) | (ky & (sign < 0))

    # Plane: the camera-following grid of its frame (x, y).
    cl = _rotate(rot[:, :, :2].transpose(0, 2, 1), eye[:, None] - pos)
    q = tess[4:6]
    origin = jnp.where(q > 0, q * jnp.round(cl / jnp.maximum(q, _EPS)), 0.0) + tess[0:2]
    dcell = jnp.maximum(tess[2:4], _EPS)
    pg = (loc[:2] - origin) / dcell

    ga = jnp.where(is_box, fa, pg[0])
    gb = jnp.where(is_box, fb, pg[1])
    ia = jnp.where(is_box, jnp.clip(jnp.floor(ga), 0, nq - 1), jnp.floor(ga))
    ib = jnp.where(is_box, jnp.clip(jnp.floor(gb), 0, nq - 1), jnp.floor(gb))
    u = jnp.clip(ga - ia, 0.0, 1.0)
    w = jnp.clip(gb - ib, 0.0, 1.0)
    anti = jnp.where(is_box, anti_box, True)  # a plane's quads are listed like the box's +z face
    if not QUAD_SPLIT_013:
        anti = ~anti
    # The triangle holding (u, w) in its quad: corner offsets (du, dw) of its three vertices and their weights.
    # anti-diagonal split: (0,0)(1,0)(0,1) if u + w <= 1 else (1,0)(1,1)(0,1); main: (0,0)(1,0)(1,1) if u >= w
    # else (0,0)(1,1)(0,1).
    low, first = u + w <= 1.0, u >= w
    one, zero = jnp.ones_like(u), jnp.zeros_like(u)

    def sel(a_low, a_high, m_first, m_second):
        return jnp.where(anti, jnp.where(low, a_low, a_high), jnp.where(first, m_first, m_second))

    du = jnp.stack([sel(zero, one, zero, zero), one, sel(zero, zero, one, zero)])  # [3 vertices, R]
    dw = jnp.stack([zero, sel(zero, one, zero, one), one])
    wts = jnp.stack([sel(1.0 - u - w, 1.0 - w, 1.0 - u, 1.0 - w), sel(u, u + w - 1.0, u - w, u),
                     sel(w, 1.0 - u, w, w - u)])
    ca, cb = ia[None] + du, ib[None] + dw  # [3 vertices, R] corner indices
    box_a = (2.0 * ca / nq - 1.0) * a_half
    box_b = (2.0 * cb / nq - 1.0) * b_half
    box_n = jnp.broadcast_to(sign * jnp.where(kx, size[0], jnp.where(ky, size[1], size[2])), box_a.shape)
    box = jnp.stack([jnp.where(kx, box_n, box_a), jnp.where(kx, box_a, jnp.where(kz, box_b, box_n)),
                     jnp.where(kz, box_n, box_b)], axis=1)  # [3 vertices, 3, R]
    plane = jnp.stack([origin[0] + ca * dcell[0], origin[1] + cb * dcell[1], jnp.zeros_like(ca)], axis=1)
    lc = jnp.where(is_box, box, plane)
    world = pos[None] + _rotate(rot, lc)
    tessellated = is_box | is_plane
    first_only = jnp.stack([one, zero, zero])
    return world, jnp.where(tessellated, wts, first_only), tessellated


def _atan01(y, x):
    """atan2(y, x) / 2 pi in [0, 1)."""
    a = jnp.arctan2(y, x) / (2.0 * jnp.pi)
    return jnp.where(a < 0, a + 1.0, a)


def texture(geoms: SceneGeoms, safe, loc):
    """Texel colour float[3, R] at hit points (loc float[3, R] in their geoms' frames): the UVs of MuJoCo's builtin
    shapes (`render_context.c`) times the texture matrix `uv[:, :2]` (nearest texel of the tile, repeated)."""
    tsize = geoms.tex.shape[1]
    uvp = geoms.uv[safe].T  # [3, R]
    mode = uvp[2].astype(jnp.int32)
    gt = geoms.type[safe]
    size = geoms.size[safe]
    radii = ellipsoid_radii(gt, size)
    half = jnp.where((gt == CYLINDER)[:, None], jnp.stack([size[:, 0], size[:, 0], size[:, 1]], -1),
                     jnp.where(((gt == SPHERE) | (gt == ELLIPSOID))[:, None], radii, size)).T
    x, y, z = loc / jnp.maximum(half, _EPS)  # unit-shape coordinates
    # box: the face (largest |unit coordinate|) and its (first, second) axes: z faces (x, y), x faces (y, z),
    # y faces (x, z); u = (A + 1) / 2, v = (1 - B) / 2
    ax, ay, az = jnp.abs(x), jnp.abs(y), jnp.abs(z)
    fx = (ax >= ay) & (ax >= az)
    fz = ~fx & (az >= ay)
    u_box, v_box = 0.5 * (jnp.where(fx, y, x) + 1.0), 0.5 * (1.0 - jnp.where(fz, y, z))
    # plane: finite planes anchored at a corner, infinite ones at the centre, in metres
    sx, sy = jnp.maximum(size[:, 0], _EPS), jnp.maximum(size[:, 1], _EPS)
    u_pl, v_pl = (loc[0] + sx) / (2.0 * sx), 1.0 - (loc[1] + sy) / (2.0 * sy)
    # round shapes: azimuth, and elevation (spheres) or height (cylinder side); cylinder caps: planar
    u_az = _atan01(y, x)
    el = jnp.arcsin(jnp.clip(z, -1.0, 1.0)) / jnp.pi
    cap = az >= 1.0 - 1e-4
    u = jnp.select([mode == UV_BOX, mode == UV_PLANE, mode == UV_PLANE_INF, (mode == UV_CYLINDER) & cap],
                   [u_box, u_pl, 0.5 * loc[0], 0.5 + 0.5 * x], u_az)
    v = jnp.select([mode == UV_BOX, mode == UV_PLANE, mode == UV_PLANE_INF, mode == UV_CYLINDER, mode == UV_SPHERE,
                    mode == UV_CAP_TOP],
                   [v_box, v_pl, -0.5 * loc[1], jnp.where(cap, 0.5 + 0.5 * y, 0.5 * (1.0 - z)), 0.5 - el,
                    1.0 - 2.0 * el],
                   -2.0 * el)
    off = jnp.where(mode == UV_PLANE_INF, -0.5, 0.0)
    st = uvp[:2] * jnp.stack([u, v]) + off
    idx = jnp.clip(jnp.floor((st - jnp.floor(st)) * tsize).astype(jnp.int32), 0, tsize - 1)  # (col, row)
    flat = (safe * tsize + idx[1]) * tsize + idx[0]
    texel = geoms.tex.reshape(-1, 3)[flat].T
    return jnp.where(mode == UV_NONE, 1.0, texel)


def _stages(geoms: SceneGeoms, lights: Lights, safe, hit, p, n, eye, forward, base):
    """float32[3, R] 255 x the colour of materialised hits (p, n float[3, R]; base float[G, 3] the material colours)
    through XLA's Gouraud, texture and lighting stages."""
    rgb = base[safe].T  # [3, R]
    spec, shin, emis = geoms.specular[safe], geoms.shininess[safe], geoms.emission[safe]
    with jax.named_scope("gouraud"):  # names its ops in profiles (bench.trace_top), as do the scopes below
        loc = _local(geoms, safe, p)
        verts, weights, tessellated = _gouraud_vertices(geoms, safe, loc, eye)
        # the three vertices of every hit [3 vertices, 3, R], materialised (the barrier keeps XLA from fusing the
        # vertex construction into every consumer, which multiplies compile and run time)
        vp = jax.lax.optimization_barrier(jnp.where(tessellated, verts, p[None]))
    with jax.named_scope("texture"):
        texel = texture(geoms, safe, loc)
    with jax.named_scope("lighting"):
        # One vertex at a time, each folded into the pixel's colour at once: no [3 channels, 3 vertices, R] light
        # sums to write and read back.
        def weighted(k):  # vertex k's colour float[3 channels, R] times its barycentric weight
            amb, spc = vertex_light(lights, vp[k], n, eye, forward, shin)
            vc = jnp.clip(rgb * (emis + amb) + spec * spc, 0.0, 1.0)
            return weights[k] * vc

        col = weighted(0) + weighted(1) + weighted(2)
        return jnp.where(hit[None], jnp.clip(col * texel, 0.0, 1.0), 0.0) * 255.0


def shade_gl(geoms: SceneGeoms, lights: Lights, safe, hit, p, n, eye, forward, rgb_scale=None, kernel="auto"):
    """uint8[R, 3] colour of the hit points as MuJoCo's OpenGL renderer draws them (black where nothing is hit).

    safe int[R] winning slot (0 where none); hit bool[R]; p, n: (x, y, z) tuples of float[R] world hit points and
    unit normals; eye float[3] camera position; forward float[3] camera view axis (the headlight's direction);
    rgb_scale optional float[G, 3] colour multiplier (domain randomisation). kernel: the three stages (Gouraud
    vertices, texture, lighting) in XLA ("xla"), or as the one Pallas kernel `shading_kernel.shade_pixels`
    ("pallas": compiled on a CUDA GPU, interpreted elsewhere; "auto": the kernel on a CUDA GPU, XLA elsewhere).
    """
    safe, hit, p, n = jax.lax.optimization_barrier((safe, hit, jnp.stack(p), jnp.stack(n)))  # materialised hits
    base = geoms.rgb if rgb_scale is None else geoms.rgb * rgb_scale  # [G, 3]
    xla = lambda: _stages(geoms, lights, safe, hit, p, n, eye, forward, base)  # noqa: E731
    if kernel == "xla":
        color = xla()
    else:
        def fused(interpret):
            return lambda: shade_pixels(geoms, lights, safe, hit, p, n, eye, forward, rgb_scale,
                                        quad_split_013=QUAD_SPLIT_013, interpret=interpret)

        color = jax.lax.platform_dependent(cuda=fused(False), default=fused(True) if kernel == "pallas" else xla)
    return jnp.round(color).astype(jnp.uint8).T
