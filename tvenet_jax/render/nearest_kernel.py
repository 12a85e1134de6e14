"""The column method's nearest box/cylinder hit as one Pallas kernel (GPU: Triton lowering; elsewhere interpreted).

`fast._nearest` scans the view's slots in chunks, nearest first, with one XLA reduction per chunk over every pixel:
each chunk writes its [H, W] minimum and slot to memory, and under the envs' `vmap` the chunk loop runs as long as
the slowest view of the batch needs. Here a program owns a tile of pixels and keeps their running nearest depth and
slot in registers while it walks the slots in the same nearest-first order, one slot at a time, and it stops as
soon as the next slot's nearest possible entry lies beyond every pixel of its tile (at equal depth it still tests the
slot, which could win the tie): each tile does only the work
its own pixels need (on generated apartments at 128^2 a pixel has ~7 slots nearer than its hit, of the 26 a view
sees). The hit test and the tie-break (the lower slot on equal depth) are `fast._chunk_hits` / `fast._merge`
operation for operation, so the result is the XLA path's exactly (`tests/test_render_fast.py`).

Pinhole views only (the per-column footprint table); a calibrated camera's per-pixel rays stay on the XLA path.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jax.experimental import pallas as pl

_INF = 1e9  # fast._INF
_EPS = 1e-6  # fast._EPS
TILE = (16, 128)  # pixels (rows, columns) per program; columns are the contiguous axis of the footprint table


def _kernel(t0_ref, t1_ref, zlo_ref, zhi_ref, key_ref, slot_ref, nvis_ref, inv_ref, bt_ref, bi_ref, ot_ref, oi_ref):
    """One tile: t0/t1 [N, tw] the sorted slots' footprint entry/exit per column; zlo/zhi/key/slot [N] sorted (zlo,
    zhi already minus the camera height); nvis [1] how many slots any ray meets; inv [th] 1 / dz per row; bt/bi
    [th, tw] the sphere/plane hits to merge into; ot/oi the merged result."""
    n = key_ref.shape[0]
    inv = inv_ref[...][:, None]  # [th, 1]
    nvis = nvis_ref[0]

    def cond(carry):
        s, bt, _ = carry
        return (s < nvis) & (key_ref[jnp.minimum(s, n - 1)] <= jnp.max(jnp.max(bt, axis=1)))

    def body(carry):
        s, bt, bi = carry
        tza, tzb = zlo_ref[s] * inv, zhi_ref[s] * inv
        enter = jnp.maximum(t0_ref[s, :][None, :], jnp.minimum(tza, tzb))
        leave = jnp.minimum(t1_ref[s, :][None, :], jnp.maximum(tza, tzb))
        t = jnp.where((enter <= leave) & (enter > _EPS), enter, _INF)
        i = slot_ref[s]
        better = (t < bt) | ((t == bt) & (i < bi))
        return s + 1, jnp.where(better, t, bt), jnp.where(better, i, bi)

    _, bt, bi = jax.lax.while_loop(cond, body, (jnp.int32(0), bt_ref[...], bi_ref[...]))
    ot_ref[...] = bt
    oi_ref[...] = bi


def _pad(x, axis, to, value):
    pad = [(0, 0)] * x.ndim
    pad[axis] = (0, to - x.shape[axis])
    return jnp.pad(x, pad, constant_values=value)


@functools.partial(jax.jit, static_argnames=("interpret",))
def nearest_extrusions(t0, t1, zlo, zhi, key, oz, inv_dz, bt, bi, *, interpret: bool = False):
    """Merge the nearest box/cylinder hit of every pixel into (bt float[H, W], bi int32[H, W]) (the sphere / plane
    hits, -1 where none): the result of `fast._nearest`'s chunk scan for a pinhole view.

    t0, t1 float[W, N] the per-column footprint entry / exit depths of slots [0, N) (`ColumnFootprints.t0[0]`);
    zlo, zhi float[N] their vertical extents; key float[N] their nearest entry over all columns (+inf: no ray meets
    the slot); oz the camera height; inv_dz float[H] 1 / the rows' vertical ray component. interpret: run the kernel
    in Pallas's interpreter (any backend; slow) instead of compiling it (a GPU)."""
    h, w = bt.shape
    n = key.shape[0]
    th, tw = min(TILE[0], pl.next_power_of_2(h)), min(TILE[1], pl.next_power_of_2(w))
    hp, wp = pl.cdiv(h, th) * th, pl.cdiv(w, tw) * tw
    order = jnp.argsort(key)
    key_s = key[order]
    nvis = jnp.sum(key_s < _INF).astype(jnp.int32)[None]
    # The padded columns meet nothing (entry +inf), the padded rows are cut off below.
    t0_s = _pad(t0[:, order].T, 1, wp, _INF)  # [N, Wp]
    t1_s = _pad(t1[:, order].T, 1, wp, -_INF)
    inv = _pad(inv_dz, 0, hp, 0.0)
    bt_p = _pad(_pad(bt, 0, hp, _INF), 1, wp, _INF)
    bi_p = _pad(_pad(bi, 0, hp, -1), 1, wp, -1)
    whole = lambda shape: pl.BlockSpec(shape, lambda i, j: (0,) * len(shape))  # noqa: E731
    tile = pl.BlockSpec((th, tw), lambda i, j: (i, j))
    kwargs = {}
    if not interpret:
        from jax.experimental.pallas import triton as pltriton  # the GPU's lowering; importing it needs no GPU

        kwargs["compiler_params"] = pltriton.CompilerParams(num_warps=4, num_stages=1)
    ot, oi = pl.pallas_call(
        _kernel,
        out_shape=(jax.ShapeDtypeStruct((hp, wp), jnp.float32), jax.ShapeDtypeStruct((hp, wp), jnp.int32)),
        grid=(hp // th, wp // tw),
        in_specs=[
            pl.BlockSpec((n, tw), lambda i, j: (0, j)),
            pl.BlockSpec((n, tw), lambda i, j: (0, j)),
            whole((n,)), whole((n,)), whole((n,)), whole((n,)), whole((1,)),
            pl.BlockSpec((th,), lambda i, j: (i,)),
            tile, tile,
        ],
        out_specs=(tile, tile),
        interpret=interpret,
        name="nearest_extrusions",
        **kwargs,
    )(t0_s, t1_s, (zlo - oz)[order], (zhi - oz)[order], key_s, order.astype(jnp.int32), nvis, inv, bt_p, bi_p)
    return ot[:h, :w], oi[:h, :w]
