"""ResT feature extractor (Zhang & Yang, NeurIPS 2021) without the classifier, as TFPM's backbone.

Architecture (NHWC; layer names match the PyTorch mirror in `tvenet_jax.deploy.torch_modules`):
- stem: conv3x3 s2 -> C/2 (no bias) + BN + ReLU, conv3x3 -> C/2 (no bias) + BN + ReLU, conv3x3 s2 -> C (no bias),
  then PA. PA(x) = x * sigmoid(DWConv3x3(x)).
- stage i (i = 1..4): `depths[i]` pre-LN blocks y' = x + EMSA(LN(x)), y = y' + MLP(LN(y')) (GELU, exact; MLP ratio
  4); stages 2..4 start with a patch embedding conv3x3 s2 (bias) + BN + PA.
- EMSA: q = Linear(x); for sr > 1 the keys/values come from LN(DWConv_{k=sr+1, s=sr, p=sr//2}(x)); scores
  q k^T / sqrt(d_head); with heads > 1 a 1x1 conv mixes the heads' score maps, then softmax, then instance norm
  over each score map (no affine); output projection Linear.
- every stage output gets a LayerNorm (`norm1..norm4`, as ResT's detection backbone) and that normalised map is
  what the next stage consumes; outputs f1..f4 at strides 4, 8, 16, 32 with `dims` channels.
LayerNorm/BatchNorm eps 1e-5 as in PyTorch's ResT. Input: an ImageNet-normalised image float32[B, S, S, 3].
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from tvenet_jax.core.config import NORM_EPS, ResTConfig, rest_lite, rest_small  # noqa: F401  (re-exported)
from tvenet_jax.networks.layers import DepthwiseConv, batch_norm, conv, layer_norm

# Reference ResT-Lite size reported by the ResT paper, with its 512 -> 1000 classifier.
REST_LITE_REPORTED_PARAMS = 10.49e6
REST_SMALL_REPORTED_PARAMS = 13.66e6


def rest_reference_param_count(cfg: ResTConfig, num_classes: int = 0) -> int:
    """Parameter count of the ResT architecture written out layer by layer from the paper's description.

    Independent of the Flax code (used to test it). `num_classes > 0` adds the pooled Linear classifier of the
    original ResT; the feature extractor here has per-stage output norms instead (2 * dims[i] each).
    """
    c = cfg.dims[0]
    h = c // 2
    n = 3 * h * 9 + 2 * h + h * h * 9 + 2 * h + h * c * 9 + (c * 9 + c)  # stem convs, BNs, PA
    for i, (d, depth, heads, sr) in enumerate(zip(cfg.dims, cfg.depths, cfg.heads, cfg.sr_ratios, strict=True)):
        if i > 0:
            n += cfg.dims[i - 1] * d * 9 + d + 2 * d + (d * 9 + d)  # patch-embed conv, BN, PA
        hidden = int(d * cfg.mlp_ratio)
        qkv_b = 1 if cfg.qkv_bias else 0
        block = 2 * d + (d * d + qkv_b * d) + (2 * d * d + qkv_b * 2 * d) + (d * d + d)  # LN, q, kv, proj
        if sr > 1:
            block += d * (sr + 1) ** 2 + d + 2 * d  # depth-wise reduction conv + its LN
        if heads > 1 and cfg.apply_transform:
            block += heads * heads + heads  # 1x1 head-mixing conv
        block += 2 * d + (d * hidden + hidden) + (hidden * d + d)  # LN, MLP
        n += depth * block
    if num_classes > 0:
        return n + 2 * cfg.dims[3] + cfg.dims[3] * num_classes + num_classes
    return n + sum(2 * d for d in cfg.dims)


class PA(nn.Module):
    """Pixel-attention positional encoding: x * sigmoid(DWConv3x3(x))."""

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        return x * nn.sigmoid(DepthwiseConv(3, name="pa_conv")(x))


class EMSA(nn.Module):
    """Efficient multi-head self-attention on float32[B, H, W, C] -> float32[B, H, W, C]."""

    heads: int
    sr_ratio: int
    qkv_bias: bool = True
    apply_transform: bool = True

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        b, hh, ww, c = x.shape
        nh, dh = self.heads, c // self.heads
        tokens = x.reshape(b, hh * ww, c)
        q = nn.Dense(c, use_bias=self.qkv_bias, name="q")(tokens).reshape(b, hh * ww, nh, dh)
        if self.sr_ratio > 1:
            s = self.sr_ratio
            xr = DepthwiseConv(s + 1, stride=s, padding=s // 2, name="sr")(x)
            kv_in = layer_norm("sr_norm")(xr.reshape(b, -1, c))
        else:
            kv_in = tokens
        kv = nn.Dense(2 * c, use_bias=self.qkv_bias, name="kv")(kv_in).reshape(b, -1, 2, nh, dh)
        k, v = kv[:, :, 0], kv[:, :, 1]
        attn = jnp.einsum("bnhd,bmhd->bnmh", q, k) * (dh ** -0.5)  # score maps, heads last: [B, N, M, nh]
        if self.apply_transform and nh > 1:
            attn = conv(nh, 1, name="transform_conv")(attn)
            attn = jax.nn.softmax(attn, axis=2)
            mean = attn.mean(axis=(1, 2), keepdims=True)
            var = jnp.square(attn - mean).mean(axis=(1, 2), keepdims=True)
            attn = (attn - mean) * jax.lax.rsqrt(var + NORM_EPS)  # InstanceNorm2d over each head's N x M map
        else:
            attn = jax.nn.softmax(attn, axis=2)
        out = jnp.einsum("bnmh,bmhd->bnhd", attn, v).reshape(b, hh * ww, c)
        return nn.Dense(c, name="proj")(out).reshape(b, hh, ww, c)


class Block(nn.Module):
    """Pre-LN transformer block: y' = x + EMSA(LN(x)); y = y' + MLP(LN(y'))."""

    heads: int
    sr_ratio: int
    mlp_ratio: float = 4.0
    qkv_bias: bool = True
    apply_transform: bool = True

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        c = x.shape[-1]
        x = x + EMSA(self.heads, self.sr_ratio, self.qkv_bias, self.apply_transform, name="attn")(
            layer_norm("norm1")(x))
        y = layer_norm("norm2")(x)
        y = nn.Dense(int(c * self.mlp_ratio), name="fc1")(y)
        y = nn.Dense(c, name="fc2")(nn.gelu(y, approximate=False))
        return x + y


class Stem(nn.Module):
    """conv3x3 s2 -> C/2 + BN + ReLU, conv3x3 + BN + ReLU, conv3x3 s2 -> C, PA (stride 4 overall)."""

    dim: int

    @nn.compact
    def __call__(self, x: jax.Array, train: bool = False) -> jax.Array:
        h = self.dim // 2
        x = nn.relu(batch_norm(train, "norm1")(conv(h, 3, 2, bias=False, name="conv1")(x)))
        x = nn.relu(batch_norm(train, "norm2")(conv(h, 3, 1, bias=False, name="conv2")(x)))
        x = conv(self.dim, 3, 2, bias=False, name="conv3")(x)
        return PA(name="pos")(x)


class PatchEmbed(nn.Module):
    """conv3x3 s2 (bias) + BN + PA."""

    dim: int

    @nn.compact
    def __call__(self, x: jax.Array, train: bool = False) -> jax.Array:
        x = batch_norm(train, "norm")(conv(self.dim, 3, 2, name="conv")(x))
        return PA(name="pos")(x)


class ResT(nn.Module):
    """ResT extractor: normalised image float32[B, S, S, 3] -> (f1, f2, f3, f4), f_i float32[B, S/2^(i+1), ..]."""

    cfg: ResTConfig

    @nn.compact
    def __call__(self, x: jax.Array, train: bool = False) -> tuple[jax.Array, ...]:
        cfg = self.cfg
        feats = []
        for i in range(4):
            if i == 0:
                x = Stem(cfg.dims[0], name="stem")(x, train)
            else:
                x = PatchEmbed(cfg.dims[i], name=f"patch_embed{i + 1}")(x, train)
            for j in range(cfg.depths[i]):
                x = Block(cfg.heads[i], cfg.sr_ratios[i], cfg.mlp_ratio, cfg.qkv_bias, cfg.apply_transform,
                          name=f"stage{i + 1}_block{j}")(x)
            x = layer_norm(f"norm{i + 1}")(x)
            feats.append(x)
        return tuple(feats)

