"""TFPM mapper (paper section III.B): ResT extractor + U-Net neck + task head -> egocentric map.

rgb float32[B, S, S, 3] in [0, 1] -> ImageNet normalisation -> ResT f1..f4 -> neck (f_m, 32-d at stride 4)
-> head (bilinear up to V x V, conv3x3 -> ReLU -> conv3x3 -> 2) -> `MapperOutput(probs, logits)` with
float32[B, V, V, 2] (channel 0 occupied, 1 explored).
"""

from __future__ import annotations

import flax.linen as nn
import jax

from tvenet_jax.core.config import TFPMConfig  # noqa: F401  (re-exported)
from tvenet_jax.networks.base import Network, TensorSpec, check_input
from tvenet_jax.networks.layers import MapHead, MapperOutput, UNetNeck, normalize_image
from tvenet_jax.networks.rest import ResT


class TFPM(nn.Module):
    """The TFPM mapper module (see the module docstring)."""

    cfg: TFPMConfig

    @nn.compact
    def __call__(self, rgb: jax.Array, train: bool = False) -> MapperOutput:
        s = self.cfg.image_size
        check_input("tfpm", "rgb", rgb, (s, s, 3), "float32 RGB in [0, 1], channels-last")
        feats = ResT(self.cfg.extractor, name="encoder")(normalize_image(rgb), train)
        fm = UNetNeck(self.cfg.neck_dims, self.cfg.neck_convs, name="neck")(feats, train)
        logits = MapHead(self.cfg.map_size, self.cfg.head_hidden, name="head")(fm)
        return MapperOutput(probs=nn.sigmoid(logits), logits=logits)


def mapper_specs(image_size: int, map_size: int) -> tuple[tuple[TensorSpec, ...], tuple[TensorSpec, ...]]:
    """Input/output specs shared by both mappers."""
    ins = (TensorSpec("rgb", (image_size, image_size, 3)),)
    outs = (TensorSpec("probs", (map_size, map_size, 2)), TensorSpec("logits", (map_size, map_size, 2)))
    return ins, outs


def make_tfpm(cfg: TFPMConfig = TFPMConfig()) -> Network:
    """TFPM mapper: `apply(variables, rgb) -> MapperOutput` (see `Network` for train mode)."""
    ins, outs = mapper_specs(cfg.image_size, cfg.map_size)
    return Network("tfpm", TFPM(cfg), cfg, ins, outs)
