"""ResNet-18 (BasicBlock x [2, 2, 2, 2]): the OccAnt-RGB baseline mapper and the local policy's RGB encoder.

- `ResNet18`: conv7x7 s2 (no bias) + norm + ReLU + maxpool3x3 s2, then layer1..4 (strides 1, 2, 2, 2) ->
  (c2, c3, c4, c5) at strides 4, 8, 16, 32 with `widths` channels. `norm='batch'` or `'group'`.
- `ResNetMapper`: ResNet18 + the same U-Net neck and task head as TFPM -> `MapperOutput` (float32[B, V, V, 2]),
  interchangeable with TFPM (same signature, outputs and encoder subtree name `encoder`).
- `ResNetEncoder`: ResNet18 -> global average pool -> Dense -> ReLU -> float32[B, out_dim].
"""

from __future__ import annotations

import flax.linen as nn
import jax

from tvenet_jax.core.config import RESNET18_WIDTHS, ResNetMapperConfig  # noqa: F401  (re-exported)
from tvenet_jax.networks.base import Network, check_input
from tvenet_jax.networks.layers import (
    MapHead,
    MapperOutput,
    UNetNeck,
    conv,
    max_pool,
    norm_layer,
    normalize_image,
)
from tvenet_jax.networks.tfpm import mapper_specs


class BasicBlock(nn.Module):
    """conv3x3(s) + norm + ReLU, conv3x3 + norm, plus identity or conv1x1(s) + norm shortcut, ReLU."""

    features: int
    stride: int = 1
    norm: str = "batch"
    groups: int = 16

    @nn.compact
    def __call__(self, x: jax.Array, train: bool = False) -> jax.Array:
        y = conv(self.features, 3, self.stride, bias=False, name="conv1")(x)
        y = nn.relu(norm_layer(self.norm, train, self.groups, "norm1")(y))
        y = conv(self.features, 3, 1, bias=False, name="conv2")(y)
        y = norm_layer(self.norm, train, self.groups, "norm2")(y)
        if self.stride != 1 or x.shape[-1] != self.features:
            x = conv(self.features, 1, self.stride, padding=0, bias=False, name="down_conv")(x)
            x = norm_layer(self.norm, train, self.groups, "down_norm")(x)
        return nn.relu(x + y)


class ResNet18(nn.Module):
    """Normalised image float32[B, S, S, 3] -> (c2, c3, c4, c5) at strides 4, 8, 16, 32."""

    widths: tuple[int, int, int, int] = RESNET18_WIDTHS
    norm: str = "batch"
    groups: int = 16

    @nn.compact
    def __call__(self, x: jax.Array, train: bool = False) -> tuple[jax.Array, ...]:
        x = conv(self.widths[0], 7, 2, padding=3, bias=False, name="conv1")(x)
        x = nn.relu(norm_layer(self.norm, train, self.groups, "norm1")(x))
        x = max_pool(x, 3, 2, 1)
        feats = []
        for i, w in enumerate(self.widths):
            for j in range(2):
                stride = 2 if (i > 0 and j == 0) else 1
                x = BasicBlock(w, stride, self.norm, self.groups, name=f"layer{i + 1}_{j}")(x, train)
            feats.append(x)
        return tuple(feats)


class ResNetMapper(nn.Module):
    """rgb float32[B, S, S, 3] in [0, 1] -> MapperOutput (float32[B, V, V, 2] probs and logits)."""

    cfg: ResNetMapperConfig

    @nn.compact
    def __call__(self, rgb: jax.Array, train: bool = False) -> MapperOutput:
        cfg = self.cfg
        check_input("resnet18", "rgb", rgb, (cfg.image_size, cfg.image_size, 3), "float32 RGB in [0, 1]")
        feats = ResNet18(cfg.widths, cfg.norm, cfg.groups, name="encoder")(normalize_image(rgb), train)
        fm = UNetNeck(cfg.neck_dims, cfg.neck_convs, cfg.norm, cfg.groups, name="neck")(feats, train)
        logits = MapHead(cfg.map_size, cfg.head_hidden, name="head")(fm)
        return MapperOutput(probs=nn.sigmoid(logits), logits=logits)


def make_resnet_mapper(cfg: ResNetMapperConfig = ResNetMapperConfig()) -> Network:
    """ResNet-18 mapper: `apply(variables, rgb) -> MapperOutput`, same as `make_tfpm`."""
    ins, outs = mapper_specs(cfg.image_size, cfg.map_size)
    return Network("resnet18", ResNetMapper(cfg), cfg, ins, outs)


class ResNetEncoder(nn.Module):
    """Normalised image float32[B, S, S, 3] -> ResNet-18 -> mean over space -> Dense -> ReLU -> [B, out_dim]."""

    out_dim: int = 256
    widths: tuple[int, int, int, int] = RESNET18_WIDTHS
    norm: str = "group"
    groups: int = 16

    @nn.compact
    def __call__(self, x: jax.Array, train: bool = False) -> jax.Array:
        c5 = ResNet18(self.widths, self.norm, self.groups, name="trunk")(x, train)[-1]
        return nn.relu(nn.Dense(self.out_dim, name="fc")(c5.mean(axis=(1, 2))))
