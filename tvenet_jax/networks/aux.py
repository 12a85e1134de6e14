"""Auxiliary pre-training heads (paper "Aux" trick) on the mapper's feature extractor.

`make_aux_model(mapper_cfg)` builds the mapper's extractor (ResT for TFPM, ResNet-18 for the baseline) under
the same subtree name `encoder`, plus
- classification: multi-label presence of each semantic class in the frame: mean-pooled f4 -> Dense ->
  float32[B, NUM_SEMANTIC_CLASSES] logits (train with sigmoid BCE);
- segmentation: light FPN over f1..f4 (1x1 laterals to `fpn_dim`, top-down bilinear-up + add, conv3x3 + BN +
  ReLU on the stride-4 map, 1x1 classifier) upsampled bilinearly to S x S:
  float32[B, S, S, NUM_SEMANTIC_CLASSES] logits (train with softmax cross-entropy over class ids).
`transfer_encoder(aux_variables, mapper_variables)` then copies the pretrained encoder into the mapper.
"""

from __future__ import annotations

import flax.linen as nn
import flax.struct
import jax

from tvenet_jax.core.config import AuxConfig  # noqa: F401  (re-exported)
from tvenet_jax.networks.base import Network, TensorSpec, check_input
from tvenet_jax.networks.layers import conv, norm_layer, normalize_image, resize_bilinear
from tvenet_jax.networks.resnet import ResNet18, ResNetMapperConfig
from tvenet_jax.networks.rest import ResT
from tvenet_jax.networks.tfpm import TFPMConfig


@flax.struct.dataclass
class AuxOutput:
    """cls_logits float32[B, K] (class present in frame); seg_logits float32[B, S, S, K] (per-pixel class)."""

    cls_logits: jax.Array
    seg_logits: jax.Array


class AuxModel(nn.Module):
    mapper_cfg: TFPMConfig | ResNetMapperConfig
    cfg: AuxConfig = AuxConfig()

    @nn.compact
    def __call__(self, rgb: jax.Array, train: bool = False) -> AuxOutput:
        mc, cfg = self.mapper_cfg, self.cfg
        s = mc.image_size
        check_input("aux", "rgb", rgb, (s, s, 3), "float32 RGB in [0, 1]")
        x = normalize_image(rgb)
        if isinstance(mc, TFPMConfig):
            feats = ResT(mc.extractor, name="encoder")(x, train)
            norm, groups = "batch", 8
        else:
            feats = ResNet18(mc.widths, mc.norm, mc.groups, name="encoder")(x, train)
            norm, groups = mc.norm, mc.groups
        cls_logits = nn.Dense(cfg.num_classes, name="cls_head")(feats[3].mean(axis=(1, 2)))

        p = conv(cfg.fpn_dim, 1, padding=0, name="seg_lateral4")(feats[3])
        for i in (2, 1, 0):
            lat = conv(cfg.fpn_dim, 1, padding=0, name=f"seg_lateral{i + 1}")(feats[i])
            p = lat + resize_bilinear(p, lat.shape[1:3])
        p = conv(cfg.fpn_dim, 3, bias=False, name="seg_smooth")(p)
        p = nn.relu(norm_layer(norm, train, groups, "seg_smooth_norm")(p))
        seg = conv(cfg.num_classes, 1, padding=0, name="seg_classifier")(p)
        return AuxOutput(cls_logits=cls_logits, seg_logits=resize_bilinear(seg, (s, s)))


def make_aux_model(mapper_cfg, cfg: AuxConfig = AuxConfig()) -> Network:
    """Aux model sharing the mapper's extractor; `mapper_cfg` is a MapperConfig, TFPMConfig or ResNetMapperConfig."""
    mc = getattr(mapper_cfg, "active", mapper_cfg)
    s = mc.image_size
    ins = (TensorSpec("rgb", (s, s, 3)),)
    outs = (TensorSpec("cls_logits", (cfg.num_classes,), kind="vector"),
            TensorSpec("seg_logits", (s, s, cfg.num_classes)))
    return Network("aux", AuxModel(mc, cfg), mc, ins, outs)


def _copy_subtree(dst: dict, src: dict, path: str) -> dict:
    """`src` with its structure and shapes checked against `dst` (errors name the first mismatching path)."""
    def walk(d, s, p):
        if isinstance(d, dict) != isinstance(s, dict):
            raise ValueError(f"transfer_encoder: {p} is a {'subtree' if isinstance(d, dict) else 'leaf'} in the "
                             f"mapper but not in the aux model")
        if not isinstance(d, dict):
            if tuple(d.shape) != tuple(s.shape):
                raise ValueError(f"transfer_encoder: {p} has shape {tuple(s.shape)} in the aux model, expected "
                                 f"{tuple(d.shape)} (mapper); build the aux model from the same mapper config")
            return s
        if set(d) != set(s):
            raise ValueError(f"transfer_encoder: {p} keys differ: missing {sorted(set(d) - set(s))}, "
                             f"unexpected {sorted(set(s) - set(d))}; build both from the same mapper config")
        return {k: walk(d[k], s[k], f"{p}/{k}") for k in d}
    return walk(dst, src, path)


def transfer_encoder(aux_variables: dict, mapper_variables: dict) -> dict:
    """Copy the `encoder` subtree (params, and BN stats when given full variables) from aux into the mapper.

    Accepts either full variable dicts (`{'params': ..., 'batch_stats': ...}`) or bare params trees; returns
    the updated mapper tree of the same kind (the input is not modified).
    """
    if "params" in mapper_variables:
        out = dict(mapper_variables)
        for col in sorted(mapper_variables, key=lambda c: c != "params"):  # report params mismatches first
            tree = mapper_variables[col]
            if "encoder" in tree:
                if col not in aux_variables or "encoder" not in aux_variables[col]:
                    raise ValueError(f"transfer_encoder: aux variables lack {col}/encoder")
                out[col] = {**tree, "encoder": _copy_subtree(tree["encoder"], aux_variables[col]["encoder"],
                                                             f"{col}/encoder")}
        return out
    src = aux_variables.get("params", aux_variables)
    if "encoder" not in src or "encoder" not in mapper_variables:
        raise ValueError("transfer_encoder: both trees need an 'encoder' subtree")
    return {**mapper_variables, "encoder": _copy_subtree(mapper_variables["encoder"], src["encoder"], "encoder")}
