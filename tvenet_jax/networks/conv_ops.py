"""2-D convolution with a hand-written VJP whose backward convolutions XLA:CPU runs fast inside loops.

Why: inside a `lax.scan` / `fori_loop` body (every training update here runs in one), XLA:CPU leaves the
weight- and input-gradient convolutions that autodiff emits in non-canonical dimension orders and runs them
through its slow generic emitter: 14-28x slower than the same gradient outside a loop (a 3x3, 32-channel conv on
[32, 32, 32, 32]: 2.1 s vs 0.08 s per gradient on 2 cores). Writing both gradients as ordinary NHWC/HWIO
convolutions on explicitly transposed operands keeps them on the fast path. Values are identical to autodiff's
(tests/test_conv_ops.py compares them).

Only on the CPU: elsewhere `conv2d` is `lax`'s convolution with autodiff's gradients, which cuDNN runs natively.
The hand-written ones cost a GPU memory and time (the strided weight gradient's im2col materialises k^2 copies of
the layer input): on an H200 the Global Policy's gradient at a PPO minibatch of 640 maps took 58.6 ms and 10.7 GB of
temp memory with them against 40.2 ms and 8.2 GB with autodiff's (`python -m tvenet_jax.bench.conv_grads`).

`conv_general_dilated` has `lax.conv_general_dilated`'s signature, so Flax's `nn.Conv` takes it as its
`conv_general_dilated` argument; cases other than 2-D NHWC/HWIO without dilation and with 1 or C groups go
straight to `lax`.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

_DN = ("NHWC", "HWIO", "NHWC")


def _lax_conv(x, w, stride, padding, groups, lhs_dilation=(1, 1)):
    return jax.lax.conv_general_dilated(
        x, w, stride, padding, lhs_dilation=lhs_dilation, dimension_numbers=_DN, feature_group_count=groups
    )


def conv2d(x, w, stride: tuple[int, int], padding: tuple[tuple[int, int], tuple[int, int]], groups: int = 1):
    """NHWC x HWIO convolution; `groups` is 1 or the input channel count (depth-wise, one filter per channel).
    Its gradients are the hand-written ones on the CPU backend, autodiff's elsewhere (module docstring)."""
    if jax.default_backend() == "cpu":
        return cpu_conv2d(x, w, stride, padding, groups)
    return lax_conv2d(x, w, stride, padding, groups)


def lax_conv2d(x, w, stride: tuple[int, int], padding: tuple[tuple[int, int], tuple[int, int]], groups: int = 1):
    """`conv2d` with autodiff's gradients on any backend."""
    return _lax_conv(x, w, stride, padding, groups)


@functools.partial(jax.custom_vjp, nondiff_argnums=(2, 3, 4))
def cpu_conv2d(x, w, stride: tuple[int, int], padding: tuple[tuple[int, int], tuple[int, int]], groups: int = 1):
    """`conv2d` with the hand-written gradients on any backend."""
    return _lax_conv(x, w, stride, padding, groups)


def _fwd(x, w, stride, padding, groups):
    return _lax_conv(x, w, stride, padding, groups), (x, w)


def _input_grad(dy, w, x_shape, stride, padding, groups):
    """Transposed convolution of dy with the flipped kernel (input dilated by the stride)."""
    if groups == 1 and stride != (1, 1):
        return _strided_input_grad(dy, w, x_shape, stride, padding)
    kh, kw = w.shape[:2]
    h, wd = x_shape[1:3]
    ho, wo = dy.shape[1:3]
    (ph, _), (pw, _) = padding
    pads = (
        (kh - 1 - ph, h + ph - (ho - 1) * stride[0] - 1),
        (kw - 1 - pw, wd + pw - (wo - 1) * stride[1] - 1),
    )
    wf = w[::-1, ::-1] if groups > 1 else jnp.transpose(w[::-1, ::-1], (0, 1, 3, 2))
    return _lax_conv(dy, wf, (1, 1), pads, groups, lhs_dilation=stride)


def _strided_input_grad(dy, w, x_shape, stride, padding):
    """The input gradient of a strided convolution as one stride-1 convolution plus a pixel shuffle.

    XLA:CPU runs the input-dilated form slowly (18 ms vs 1 ms for ResT's last patch embedding, [32, 4, 4, 128]
    -> 256). Input pixel m = s q + r - p only meets kernel taps r + s t, so each phase r is a stride-1
    correlation of dy with the flipped sub-kernel w[r + s t]; all s^2 phases run as one convolution (sub-kernels
    zero-padded to ceil(k / s) taps) whose output channels are then interleaved back into space."""
    kh, kw, cin, cout = w.shape
    n, ho, wo, _ = dy.shape
    sh, sw = stride
    (pt, _), (pl, _) = padding
    h, wd = x_shape[1:3]
    th, tw = -(-kh // sh), -(-kw // sw)
    qh, qw = -(-(h + pt) // sh), -(-(wd + pl) // sw)
    wp = jnp.pad(w, ((0, th * sh - kh), (0, tw * sw - kw), (0, 0), (0, 0)))
    wk = wp.reshape(th, sh, tw, sw, cin, cout)[::-1, :, ::-1]  # [t_h, r_h, t_w, r_w, Cin, Cout], taps flipped
    wk = jnp.transpose(wk, (0, 2, 5, 1, 3, 4)).reshape(th, tw, cout, sh * sw * cin)
    pads = ((th - 1, max(qh - ho, 0)), (tw - 1, max(qw - wo, 0)))
    z = _lax_conv(dy, wk, (1, 1), pads, 1)[:, :qh, :qw]
    z = z.reshape(n, qh, qw, sh, sw, cin).transpose(0, 1, 3, 2, 4, 5).reshape(n, qh * sh, qw * sw, cin)
    return z[:, pt : pt + h, pl : pl + wd]


def _weight_grad(x, dy, w_shape, stride, padding, groups):
    kh, kw = w_shape[:2]
    if groups == 1 and stride != (1, 1):
        # im2col: one matrix product of the k^2 strided input slices with dy (the batch-as-features
        # correlation below takes XLA:CPU's slow path when its dy kernel is dilated by the stride: 2-3x slower).
        ho, wo = dy.shape[1:3]
        sh, sw = stride
        xp = jnp.pad(x, ((0, 0), padding[0], padding[1], (0, 0)))
        taps = [xp[:, a : a + (ho - 1) * sh + 1 : sh, b : b + (wo - 1) * sw + 1 : sw]
                for a in range(kh) for b in range(kw)]
        dw = jnp.einsum("nhwkc,nhwd->kcd", jnp.stack(taps, axis=3), dy)
        return dw.reshape(kh, kw, x.shape[-1], dy.shape[-1])
    if groups == 1:
        # Correlate x with dy over the batch: Cin plays the batch axis, N the feature axis.
        xt = jnp.transpose(x, (3, 1, 2, 0))  # [Cin, H, W, N]
        dyt = jnp.transpose(dy, (1, 2, 0, 3))  # [Ho, Wo, N, Cout] as an HWIO kernel
        dw = jax.lax.conv_general_dilated(xt, dyt, (1, 1), padding, rhs_dilation=stride, dimension_numbers=_DN)
        return jnp.transpose(dw[:, :kh, :kw], (1, 2, 0, 3))
    # Depth-wise: k*k strided slices of the padded input times dy, summed over batch and space.
    ho, wo = dy.shape[1:3]
    sh, sw = stride
    xp = jnp.pad(x, ((0, 0), padding[0], padding[1], (0, 0)))
    rows = []
    for a in range(kh):
        cols = []
        for b in range(kw):
            patch = xp[:, a : a + (ho - 1) * sh + 1 : sh, b : b + (wo - 1) * sw + 1 : sw]
            cols.append(jnp.sum(patch * dy, axis=(0, 1, 2)))
        rows.append(jnp.stack(cols))
    return jnp.stack(rows)[:, :, None, :]


def _bwd(stride, padding, groups, res, dy):
    x, w = res
    return (
        _input_grad(dy, w, x.shape, stride, padding, groups),
        _weight_grad(x, dy, w.shape, stride, padding, groups),
    )


cpu_conv2d.defvjp(_fwd, _bwd)


def conv_general_dilated(lhs, rhs, window_strides, padding, lhs_dilation=None, rhs_dilation=None,
                         dimension_numbers=None, feature_group_count=1, batch_group_count=1, precision=None,
                         preferred_element_type=None):
    """Drop-in for `lax.conv_general_dilated` that routes plain 2-D NHWC/HWIO convolutions to `conv2d`."""
    nd = lhs.ndim - 2
    simple = (
        nd == 2
        and all(d == 1 for d in (lhs_dilation or (1, 1)))
        and all(d == 1 for d in (rhs_dilation or (1, 1)))
        and batch_group_count == 1
        and preferred_element_type is None
        and feature_group_count in (1, lhs.shape[-1])
        and (feature_group_count == 1 or rhs.shape[-1] == lhs.shape[-1])
    )
    if simple and dimension_numbers is not None:
        want = jax.lax.conv_dimension_numbers(lhs.shape, rhs.shape, _DN)
        simple = jax.lax.conv_dimension_numbers(lhs.shape, rhs.shape, dimension_numbers) == want
    if not simple:
        return jax.lax.conv_general_dilated(
            lhs, rhs, window_strides, padding, lhs_dilation, rhs_dilation, dimension_numbers,
            feature_group_count, batch_group_count, precision, preferred_element_type,
        )
    stride = tuple(int(s) for s in window_strides)
    if isinstance(padding, str):
        padding = jax.lax.padtype_to_pads(lhs.shape[1:3], rhs.shape[:2], stride, padding)
    padding = tuple((int(lo), int(hi)) for lo, hi in padding)
    return conv2d(lhs, rhs, stride, padding, int(feature_group_count))
