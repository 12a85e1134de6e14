"""The lighting of `shading.shade_gl` as one Pallas kernel (GPU: Triton lowering; elsewhere interpreted).

XLA splits the per-pixel lighting (three Gouraud vertices x (headlight + the light slots) of square roots,
divisions and `exp(e log x)` powers) into several loop fusions whose intermediates go through memory; on an H100
it is ~46 % of the render (docs/PERFORMANCE.md). Here a program lights a block of pixels with everything in
registers: it reads each pixel's three vertices, normal, weights, material and texel once and writes its colour.
The arithmetic is `shading.vertex_light` and `shade_gl`'s fold written per component (Triton holds no
[3, ...] arrays: every value is a pixel block or a scalar), in the same order of operations.

The kernel returns the colour times 255 before rounding (Triton has no round-half-even); `shade_gl` rounds.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import pallas as pl

_EPS = 1e-6  # shading._EPS
# Typed, not Python, constants in `where`: Pallas's Triton rule gives a weak-typed literal case the predicate's
# dtype (i1), and the GPU's Triton verifier then rejects the select.
_ZERO, _ONE = np.float32(0.0), np.float32(1.0)
BLOCK = 1024  # pixels per program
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


def _kernel(n_lights, c_ref, vp_ref, n_ref, w_ref, rgb_ref, tex_ref, mat_ref, out_ref):
    """One block of pixels: vp [9, B] the three vertices (x, y, z each), n / w / rgb / tex [3, B] normal, Gouraud
    weights, material colour and texel; mat [4, B] specular, shininess, emission, hit (0/1); out [3, B] colour x 255."""
    c = lambda i: c_ref[i]  # noqa: E731
    n = tuple(n_ref[k, :] for k in range(3))
    rgb = [rgb_ref[k, :] for k in range(3)]
    spec, shin, emis, hit = mat_ref[0, :], mat_ref[1, :], mat_ref[2, :], mat_ref[3, :] > 0.5
    col = None
    for j in range(3):
        amb, spc = _vertex_light(c, n_lights, tuple(vp_ref[3 * j + k, :] for k in range(3)), n, shin)
        w = w_ref[j, :]
        vc = [w * jnp.clip(rgb[k] * (emis + amb[k]) + spec * spc[k], 0.0, 1.0) for k in range(3)]
        col = vc if col is None else [col[k] + vc[k] for k in range(3)]
    for k in range(3):
        out_ref[k, :] = jnp.where(hit, jnp.clip(col[k] * tex_ref[k, :], 0.0, 1.0), _ZERO) * 255.0


@functools.partial(jax.jit, static_argnames=("interpret",))
def light_pixels(lights, vp, n, weights, rgb, spec, shin, emis, texel, hit, eye, forward, *,
                 interpret: bool = False):
    """float32[3, R]: 255 x the colour `shade_gl` computes from its materialised hits (before rounding).

    lights `shading.Lights` (which imports this module); vp float[3 vertices, 3, R]; n, weights, rgb, texel
    float[3, R]; spec, shin, emis float[R]; hit bool[R];
    eye, forward float[3]. interpret: Pallas's interpreter (any backend) instead of the compiled kernel (a GPU)."""
    r = hit.shape[0]
    blk = min(BLOCK, pl.next_power_of_2(r))
    rp = pl.cdiv(r, blk) * blk
    pad = lambda x: jnp.pad(x.astype(jnp.float32), [(0, 0)] * (x.ndim - 1) + [(0, rp - r)])  # noqa: E731
    consts = _pack(lights, eye, forward)
    ins = (pad(vp.reshape(9, r)), pad(n), pad(weights), pad(rgb), pad(texel),
           pad(jnp.stack([spec, shin, emis, hit.astype(jnp.float32)])))
    kwargs = {}
    if not interpret:
        from jax.experimental.pallas import triton as pltriton  # the GPU's lowering; importing it needs no GPU

        kwargs["compiler_params"] = pltriton.CompilerParams(num_warps=4, num_stages=1)
    rows = lambda k: pl.BlockSpec((k, blk), lambda i: (0, i))  # noqa: E731
    out = pl.pallas_call(
        functools.partial(_kernel, lights.valid.shape[0]),
        out_shape=jax.ShapeDtypeStruct((3, rp), jnp.float32),
        grid=(rp // blk,),
        in_specs=[pl.BlockSpec(consts.shape, lambda i: (0,)), rows(9), rows(3), rows(3), rows(3), rows(3), rows(4)],
        out_specs=rows(3),
        interpret=interpret,
        name="light_pixels",
        **kwargs,
    )(consts, *ins)
    return out[:, :r]
