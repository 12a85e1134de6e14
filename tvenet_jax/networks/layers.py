"""Building blocks shared by the networks, chosen so that a PyTorch mirror computes the same function.

- Convolutions always get explicit symmetric padding (PyTorch style); Flax's 'SAME' pads stride-2 convs
  asymmetrically and would not match.
- Norms use PyTorch's eps (1e-5) and exact two-pass variance; BatchNorm momentum 0.9 here is PyTorch's 0.1.
- `resize_bilinear` is PyTorch's `F.interpolate(mode='bilinear', align_corners=False)` without antialiasing
  (also ONNX `Resize` linear/half_pixel), written as two small interpolation matrices.
"""

from __future__ import annotations

import functools

import flax.linen as nn
import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

# ImageNet statistics (ResT, torchvision ResNet and OccAnt all normalise with them; images in [0, 1]) and the
# norms' epsilon live in core.config, shared with the torch mirrors.
from tvenet_jax.core.config import IMAGE_MEAN, IMAGE_STD, NORM_EPS  # noqa: F401  (re-exported)
from tvenet_jax.networks.conv_ops import conv2d, conv_general_dilated

BN_MOMENTUM = 0.9  # Flax convention (running = m * running + (1 - m) * batch); PyTorch momentum 0.1


@flax.struct.dataclass
class MapperOutput:
    """Egocentric map prediction.

    probs: float32[B, V, V, 2] in [0, 1] (channel 0 occupied, 1 explored) = sigmoid(logits).
    logits: float32[B, V, V, 2] pre-sigmoid scores (use these for BCE).
    """

    probs: jax.Array
    logits: jax.Array


def normalize_image(rgb: jax.Array) -> jax.Array:
    """float32[B, S, S, 3] in [0, 1] -> ImageNet-normalised."""
    mean = jnp.asarray(IMAGE_MEAN, rgb.dtype)
    std = jnp.asarray(IMAGE_STD, rgb.dtype)
    return (rgb - mean) / std


@functools.lru_cache(maxsize=128)
def _interp_matrix(n_in: int, n_out: int) -> np.ndarray:
    """float32[n_out, n_in] linear-interpolation weights, half-pixel centres, edge-clamped (PyTorch rule)."""
    scale = n_in / n_out
    src = np.maximum((np.arange(n_out, dtype=np.float64) + 0.5) * scale - 0.5, 0.0)
    i0 = np.minimum(np.floor(src).astype(np.int64), n_in - 1)
    i1 = np.minimum(i0 + 1, n_in - 1)
    lam = src - i0
    m = np.zeros((n_out, n_in), np.float64)
    np.add.at(m, (np.arange(n_out), i0), 1.0 - lam)
    np.add.at(m, (np.arange(n_out), i1), lam)
    return m.astype(np.float32)


def resize_bilinear(x: jax.Array, size: tuple[int, int]) -> jax.Array:
    """Bilinear resize of NHWC `x` to spatial `size` (PyTorch `align_corners=False`, no antialias)."""
    h, w = x.shape[1], x.shape[2]
    if (h, w) == tuple(size):
        return x
    mh = jnp.asarray(_interp_matrix(h, size[0]), x.dtype)
    mw = jnp.asarray(_interp_matrix(w, size[1]), x.dtype)
    x = jnp.einsum("oh,bhwc->bowc", mh, x)
    return jnp.einsum("pw,bowc->bopc", mw, x)


def conv(features: int, kernel: int, stride: int = 1, padding: int | None = None, groups: int = 1,
         bias: bool = True, name: str | None = None) -> nn.Conv:
    """A square conv with explicit symmetric padding (`kernel // 2` unless given)."""
    p = kernel // 2 if padding is None else padding
    return nn.Conv(features, (kernel, kernel), strides=(stride, stride), padding=((p, p), (p, p)),
                   feature_group_count=groups, use_bias=bias, name=name,
                   conv_general_dilated=conv_general_dilated)


class DepthwiseConv(nn.Module):
    """Depth-wise conv (one k x k filter per channel, bias), params laid out as `nn.Conv` with groups = C.

    XLA:CPU's grouped convolution has a very slow input gradient when strided (85 ms vs 1 ms for ResT's
    stride-8 reduction conv on [8, 16, 16, 32]), so kernel = stride + 1 (padding stride // 2, ResT's EMSA
    reduction) is written as a blocked reshape plus the one-pixel overlap of neighbouring windows, which
    computes the same thing. Other shapes use `lax` grouped convolution.
    """

    kernel: int
    stride: int = 1
    padding: int | None = None

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        c, k, s = x.shape[-1], self.kernel, self.stride
        p = k // 2 if self.padding is None else self.padding
        w = self.param("kernel", nn.initializers.lecun_normal(), (k, k, 1, c))
        b = self.param("bias", nn.initializers.zeros_init(), (c,))
        if s == 1 or k != s + 1:
            return conv2d(x, w, (s, s), ((p, p), (p, p)), c) + b
        w = w[:, :, 0]
        n, h, wd = x.shape[0], x.shape[1], x.shape[2]
        ho, wo = (h + 2 * p - k) // s + 1, (wd + 2 * p - k) // s + 1
        rows, cols = (ho + 1) * s, (wo + 1) * s  # whole s x s blocks covering every window
        xp = jnp.pad(x, ((0, 0), (p, max(rows - h - p, 0)), (p, max(cols - wd - p, 0)), (0, 0)))
        xb = xp[:, :rows, :cols].reshape(n, ho + 1, s, wo + 1, s, c)
        out = jnp.einsum("niajbc,abc->nijc", xb[:, :ho, :, :wo], w[:s, :s])
        out = out + jnp.einsum("nijbc,bc->nijc", xb[:, 1:, 0, :wo], w[s, :s])  # last window row
        out = out + jnp.einsum("niajc,ac->nijc", xb[:, :ho, :, 1:, 0], w[:s, s])  # last window column
        out = out + xb[:, 1:, 0, 1:, 0] * w[s, s]
        return out + b


class OneHotEmbed(nn.Module):
    """`nn.Embed`'s table (parameter `embedding`, float[num_embeddings, features], the same initialiser) looked up
    as a one-hot product: int[...] -> [..., features], the same values (one exact product per entry). Its gradient
    is a small matmul instead of `take`'s scatter-add, which a GPU serialises where a batch repeats few indices
    (the Local Policy's step embedding: 37 ms of a 256-env local segment on an H100). Indices outside the table
    give zeros."""

    num_embeddings: int
    features: int

    @nn.compact
    def __call__(self, idx: jax.Array) -> jax.Array:
        table = self.param("embedding", nn.linear.default_embed_init, (self.num_embeddings, self.features))
        onehot = jax.nn.one_hot(idx, self.num_embeddings, dtype=table.dtype)
        return jnp.matmul(onehot, table, precision=jax.lax.Precision.HIGHEST)


def _pool_taps(x: jax.Array, window: int, stride: int, pad: int) -> list[jax.Array]:
    """The window's window**2 strided views of the -inf-padded NHWC input, row-major over the window."""
    h, w = x.shape[-3:-1]
    ho, wo = (h + 2 * pad - window) // stride + 1, (w + 2 * pad - window) // stride + 1
    xp = jnp.pad(x, [(0, 0)] * (x.ndim - 3) + [(pad, pad), (pad, pad), (0, 0)], constant_values=-jnp.inf)
    return [xp[..., dy:dy + stride * (ho - 1) + 1:stride, dx:dx + stride * (wo - 1) + 1:stride, :]
            for dy in range(window) for dx in range(window)]


@functools.partial(jax.custom_vjp, nondiff_argnums=(1, 2, 3))
def max_pool(x: jax.Array, window: int = 3, stride: int = 2, pad: int = 1) -> jax.Array:
    """`nn.max_pool(x, (window, window), (stride, stride), ((pad, pad), (pad, pad)))` on NHWC, with the same
    values and the same gradient (each output's cotangent to the first maximum of its window, row-major), built
    from the window's strided views and interior-padded sums instead of XLA's select_and_scatter, which is slow on
    a GPU (the Local Policy's stem pool: 53 ms of a 256-env local segment on an H100)."""
    return nn.max_pool(x, (window, window), (stride, stride), ((pad, pad), (pad, pad)))


def _max_pool_fwd(x, window, stride, pad):
    y = max_pool(x, window, stride, pad)
    return y, (x, y)


def _max_pool_bwd(window, stride, pad, res, g):
    x, y = res
    h, w = x.shape[-3:-1]
    hp, wp = h + 2 * pad, w + 2 * pad
    ho, wo = y.shape[-3:-1]
    zero = jnp.zeros((), g.dtype)
    taken = jnp.zeros(y.shape, bool)
    dxp = jnp.zeros(x.shape[:-3] + (hp, wp, x.shape[-1]), g.dtype)
    for k, tap in enumerate(_pool_taps(x, window, stride, pad)):
        dy, dx = divmod(k, window)
        first = (tap == y) & ~taken
        taken = taken | first
        cfg = [(0, 0, 0)] * (x.ndim - 3) + [(dy, hp - dy - stride * (ho - 1) - 1, stride - 1),
                                            (dx, wp - dx - stride * (wo - 1) - 1, stride - 1), (0, 0, 0)]
        dxp = dxp + jax.lax.pad(jnp.where(first, g, zero), zero, cfg)
    return (dxp[..., pad:pad + h, pad:pad + w, :],)


max_pool.defvjp(_max_pool_fwd, _max_pool_bwd)


def batch_norm(train: bool, name: str | None = None) -> nn.BatchNorm:
    return nn.BatchNorm(use_running_average=not train, momentum=BN_MOMENTUM, epsilon=NORM_EPS,
                        use_fast_variance=False, name=name)


def layer_norm(name: str | None = None) -> nn.LayerNorm:
    return nn.LayerNorm(epsilon=NORM_EPS, use_fast_variance=False, name=name)


def norm_layer(kind: str, train: bool, groups: int, name: str) -> nn.Module:
    """`kind='batch'` -> BatchNorm (running stats in `batch_stats`); `'group'` -> GroupNorm(`groups`)."""
    if kind == "batch":
        return batch_norm(train, name)
    if kind == "group":
        return nn.GroupNorm(num_groups=groups, epsilon=NORM_EPS, use_fast_variance=False, name=name)
    raise ValueError(f"norm must be 'batch' or 'group', got {kind!r}")


class ConvNormReLU(nn.Module):
    """conv k x k (no bias) -> norm -> ReLU."""

    features: int
    kernel: int = 3
    stride: int = 1
    norm: str = "batch"
    groups: int = 8

    @nn.compact
    def __call__(self, x: jax.Array, train: bool = False) -> jax.Array:
        x = conv(self.features, self.kernel, self.stride, bias=False, name="conv")(x)
        return nn.relu(norm_layer(self.norm, train, self.groups, "norm")(x))


class UNetNeck(nn.Module):
    """Top-down U-Net merge of a feature pyramid (paper eq. 11).

    u_i = Convs(Concat(f_i, Up(u_{i+1}))) for i = 3, 2, 1 with u_4 = f_4; each `Convs` is `convs_per_merge`
    (conv3x3 + norm + ReLU) blocks with `dims[k]` channels (dims ordered for i = 3, 2, 1). Returns u_1
    (float32[B, S/4, S/4, dims[-1]], the merged feature f_m).
    """

    dims: tuple[int, int, int] = (128, 64, 32)
    convs_per_merge: int = 2
    norm: str = "batch"
    groups: int = 8

    @nn.compact
    def __call__(self, feats: tuple[jax.Array, ...], train: bool = False) -> jax.Array:
        u = feats[3]
        for k, i in enumerate((2, 1, 0)):
            f = feats[i]
            u = jnp.concatenate([f, resize_bilinear(u, f.shape[1:3])], axis=-1)
            for j in range(self.convs_per_merge):
                u = ConvNormReLU(self.dims[k], norm=self.norm, groups=self.groups, name=f"merge{i + 1}_{j}")(
                    u, train)
        return u


class MapHead(nn.Module):
    """Task head (paper eq. 12): Up(f_m) to V x V, conv3x3 -> ReLU -> conv3x3 -> 2 logits."""

    map_size: int
    hidden: int = 16

    @nn.compact
    def __call__(self, fm: jax.Array) -> jax.Array:
        x = resize_bilinear(fm, (self.map_size, self.map_size))
        x = nn.relu(conv(self.hidden, 3, name="conv1")(x))
        return conv(2, 3, name="conv2")(x)
