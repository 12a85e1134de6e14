"""The hand-written convolution VJP (networks/conv_ops.py) against autodiff of `lax.conv_general_dilated`."""

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tvenet_jax.networks.conv_ops import conv2d, conv_general_dilated, cpu_conv2d

DN = ("NHWC", "HWIO", "NHWC")

CASES = [  # (x shape, kernel, stride, padding, out channels, depthwise)
    ((2, 9, 9, 3), 3, 1, 1, 4, False),
    ((2, 16, 16, 5), 3, 2, 1, 6, False),
    ((2, 17, 15, 4), 7, 4, 3, 8, False),
    ((2, 15, 15, 4), 4, 2, 0, 3, False),
    ((2, 8, 8, 6), 1, 1, 0, 2, False),
    ((2, 9, 9, 6), 3, 1, 1, 6, True),
    ((2, 16, 16, 4), 5, 2, 2, 4, True),
    ((2, 11, 13, 4), 3, 2, 0, 4, True),
]


@pytest.mark.parametrize("shape,k,s,p,cout,dw", CASES)
def test_gradients_equal_autodiff(shape, k, s, p, cout, dw):
    kx, kw, kd = jax.random.split(jax.random.PRNGKey(0), 3)
    x = jax.random.normal(kx, shape)
    groups = shape[-1] if dw else 1
    w = jax.random.normal(kw, (k, k, shape[-1] // groups, cout))
    pad = ((p, p), (p, p))

    def ref(x, w):
        return jax.lax.conv_general_dilated(x, w, (s, s), pad, dimension_numbers=DN, feature_group_count=groups)

    y_ref, vjp_ref = jax.vjp(ref, x, w)
    y, vjp = jax.vjp(lambda x, w: cpu_conv2d(x, w, (s, s), pad, groups), x, w)
    dy = jax.random.normal(kd, y.shape)
    np.testing.assert_allclose(y, y_ref, rtol=1e-6, atol=1e-6)
    for got, want in zip(vjp(dy), vjp_ref(dy), strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-4 * float(jnp.abs(want).max()))


def test_flax_conv_with_it_matches_plain_flax_conv_inside_a_scan():
    x = jax.random.normal(jax.random.PRNGKey(1), (3, 12, 12, 4))
    fast = nn.Conv(5, (3, 3), strides=2, padding="SAME", conv_general_dilated=conv_general_dilated)
    plain = nn.Conv(5, (3, 3), strides=2, padding="SAME")
    v = plain.init(jax.random.PRNGKey(2), x)

    def grads(m):
        g = jax.grad(lambda p, x: (m.apply({"params": p}, x) ** 2).sum())
        return jax.lax.scan(lambda c, i: (c, g(v["params"], x * i)), 0, jnp.arange(1.0, 3.0))[1]

    close = lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-4)  # noqa: E731
    jax.tree_util.tree_map(close, grads(fast), grads(plain))


def test_unsupported_cases_fall_back_to_lax():
    x = jnp.ones((1, 8, 8, 4))
    w = jnp.ones((3, 3, 2, 4))  # 2 groups: not 1 or C
    y = conv_general_dilated(x, w, (1, 1), ((1, 1), (1, 1)), dimension_numbers=DN, feature_group_count=2)
    ref = jax.lax.conv_general_dilated(x, w, (1, 1), ((1, 1), (1, 1)), dimension_numbers=DN, feature_group_count=2)
    np.testing.assert_allclose(y, ref)


def test_the_hand_written_gradients_are_the_cpu_backends_only():
    x, w = jnp.ones((1, 8, 8, 4)), jnp.ones((3, 3, 4, 4))
    jaxpr = str(jax.make_jaxpr(lambda x, w: conv2d(x, w, (2, 2), ((1, 1), (1, 1)), 1))(x, w))
    assert ("custom_vjp" in jaxpr) == (jax.default_backend() == "cpu")
