"""PyTorch mirrors of the Flax networks: what the robot runs, and what the export converts the Flax variables into.

Built from the plain configs of `tvenet_jax.core.config` (never from Flax), so the runtime loads the exported
`<name>.pt` state dicts into them with jax, flax and mujoco unavailable (`build_torch`, `load_state_dict_file`).
Every module attribute is named like the Flax submodule it mirrors, so `tvenet_jax.export.convert` maps parameters
by path. Inputs and outputs are NCHW float32 (images in [0, 1], maps in [0, 1]); scalars and vectors as in Flax.
Bilinear resizing uses `F.interpolate(mode='bilinear', align_corners=False)`, which is what
`tvenet_jax.networks.layers.resize_bilinear` computes.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from tvenet_jax.core.config import (
    IMAGE_MEAN,
    IMAGE_STD,
    NORM_EPS,
    Buckets,
    GlobalPolicyConfig,
    LocalPolicyConfig,
    PoseConfig,
    ResNetMapperConfig,
    ResTConfig,
    TFPMConfig,
    config_for,
)


def _resize(x: torch.Tensor, size) -> torch.Tensor:
    if tuple(x.shape[-2:]) == tuple(size):
        return x
    return F.interpolate(x, size=tuple(int(s) for s in size), mode="bilinear", align_corners=False)


def _norm(kind: str, channels: int, groups: int) -> nn.Module:
    if kind == "batch":
        return nn.BatchNorm2d(channels, eps=NORM_EPS)
    return nn.GroupNorm(groups, channels, eps=NORM_EPS)


class ImageNorm(nn.Module):
    """(rgb - mean) / std with ImageNet constants (non-persistent buffers: not in the state_dict)."""

    def __init__(self):
        super().__init__()
        self.register_buffer("mean", torch.tensor(IMAGE_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGE_STD).view(1, 3, 1, 1), persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std


# ----------------------------------------------------------------------------------------------- ResT
class PA(nn.Module):
    def __init__(self, dim: int):
        super().__init__()
        self.pa_conv = nn.Conv2d(dim, dim, 3, padding=1, groups=dim)

    def forward(self, x):
        return x * torch.sigmoid(self.pa_conv(x))


class EMSA(nn.Module):
    def __init__(self, dim: int, heads: int, sr: int, qkv_bias: bool, apply_transform: bool):
        super().__init__()
        self.heads, self.sr_ratio = heads, sr
        self.scale = (dim // heads) ** -0.5
        self.q = nn.Linear(dim, dim, bias=qkv_bias)
        self.kv = nn.Linear(dim, 2 * dim, bias=qkv_bias)
        self.proj = nn.Linear(dim, dim)
        if sr > 1:
            self.sr = nn.Conv2d(dim, dim, sr + 1, stride=sr, padding=sr // 2, groups=dim)
            self.sr_norm = nn.LayerNorm(dim, eps=NORM_EPS)
        self.transform = apply_transform and heads > 1
        if self.transform:
            self.transform_conv = nn.Conv2d(heads, heads, 1)
            self.transform_norm = nn.InstanceNorm2d(heads, eps=NORM_EPS)

    def forward(self, x, h: int, w: int):
        b, n, c = x.shape
        nh = self.heads
        q = self.q(x).reshape(b, n, nh, c // nh).permute(0, 2, 1, 3)
        if self.sr_ratio > 1:
            xr = self.sr(x.transpose(1, 2).reshape(b, c, h, w)).flatten(2).transpose(1, 2)
            x = self.sr_norm(xr)
        kv = self.kv(x).reshape(b, -1, 2, nh, c // nh).permute(2, 0, 3, 1, 4)
        attn = (q @ kv[0].transpose(-2, -1)) * self.scale
        if self.transform:
            attn = self.transform_norm(self.transform_conv(attn).softmax(dim=-1))
        else:
            attn = attn.softmax(dim=-1)
        out = (attn @ kv[1]).transpose(1, 2).reshape(b, n, c)
        return self.proj(out)


class Block(nn.Module):
    def __init__(self, dim, heads, sr, mlp_ratio, qkv_bias, apply_transform):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=NORM_EPS)
        self.attn = EMSA(dim, heads, sr, qkv_bias, apply_transform)
        self.norm2 = nn.LayerNorm(dim, eps=NORM_EPS)
        self.fc1 = nn.Linear(dim, int(dim * mlp_ratio))
        self.fc2 = nn.Linear(int(dim * mlp_ratio), dim)

    def forward(self, x, h, w):
        x = x + self.attn(self.norm1(x), h, w)
        return x + self.fc2(F.gelu(self.fc1(self.norm2(x))))


class Stem(nn.Module):
    def __init__(self, dim: int):
        super().__init__()
        h = dim // 2
        self.conv1 = nn.Conv2d(3, h, 3, 2, 1, bias=False)
        self.norm1 = nn.BatchNorm2d(h, eps=NORM_EPS)
        self.conv2 = nn.Conv2d(h, h, 3, 1, 1, bias=False)
        self.norm2 = nn.BatchNorm2d(h, eps=NORM_EPS)
        self.conv3 = nn.Conv2d(h, dim, 3, 2, 1, bias=False)
        self.pos = PA(dim)

    def forward(self, x):
        x = F.relu(self.norm1(self.conv1(x)))
        x = F.relu(self.norm2(self.conv2(x)))
        return self.pos(self.conv3(x))


class PatchEmbed(nn.Module):
    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, 3, 2, 1)
        self.norm = nn.BatchNorm2d(cout, eps=NORM_EPS)
        self.pos = PA(cout)

    def forward(self, x):
        return self.pos(self.norm(self.conv(x)))


class ResT(nn.Module):
    """Normalised NCHW image -> [f1, f2, f3, f4] NCHW."""

    def __init__(self, cfg: ResTConfig):
        super().__init__()
        self.cfg = cfg
        self.stem = Stem(cfg.dims[0])
        for i in range(4):
            if i > 0:
                self.add_module(f"patch_embed{i + 1}", PatchEmbed(cfg.dims[i - 1], cfg.dims[i]))
            for j in range(cfg.depths[i]):
                self.add_module(
                    f"stage{i + 1}_block{j}",
                    Block(
                        cfg.dims[i], cfg.heads[i], cfg.sr_ratios[i], cfg.mlp_ratio, cfg.qkv_bias, cfg.apply_transform
                    ),
                )
            self.add_module(f"norm{i + 1}", nn.LayerNorm(cfg.dims[i], eps=NORM_EPS))

    def forward(self, x):
        feats = []
        for i in range(4):
            x = self.stem(x) if i == 0 else getattr(self, f"patch_embed{i + 1}")(x)
            b, c, h, w = x.shape
            t = x.flatten(2).transpose(1, 2)
            for j in range(self.cfg.depths[i]):
                t = getattr(self, f"stage{i + 1}_block{j}")(t, h, w)
            t = getattr(self, f"norm{i + 1}")(t)
            x = t.transpose(1, 2).reshape(b, c, h, w)
            feats.append(x)
        return feats


# ------------------------------------------------------------------------------------- neck and head
class ConvNormReLU(nn.Module):
    def __init__(self, cin, cout, norm="batch", groups=8, kernel=3):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, kernel, padding=kernel // 2, bias=False)
        self.norm = _norm(norm, cout, groups)

    def forward(self, x):
        return F.relu(self.norm(self.conv(x)))


class UNetNeck(nn.Module):
    def __init__(self, in_dims, dims, convs_per_merge, norm="batch", groups=8):
        super().__init__()
        self.convs = convs_per_merge
        up = in_dims[3]
        for k, i in enumerate((2, 1, 0)):
            cin = in_dims[i] + up
            for j in range(convs_per_merge):
                self.add_module(f"merge{i + 1}_{j}", ConvNormReLU(cin, dims[k], norm, groups))
                cin = dims[k]
            up = dims[k]

    def forward(self, feats):
        u = feats[3]
        for i in (2, 1, 0):
            f = feats[i]
            u = torch.cat([f, _resize(u, f.shape[-2:])], dim=1)
            for j in range(self.convs):
                u = getattr(self, f"merge{i + 1}_{j}")(u)
        return u


class MapHead(nn.Module):
    def __init__(self, cin, map_size, hidden):
        super().__init__()
        self.map_size = map_size
        self.conv1 = nn.Conv2d(cin, hidden, 3, padding=1)
        self.conv2 = nn.Conv2d(hidden, 2, 3, padding=1)

    def forward(self, fm):
        x = _resize(fm, (self.map_size, self.map_size))
        return self.conv2(F.relu(self.conv1(x)))


class TFPMTorch(nn.Module):
    """rgb [B, 3, S, S] in [0, 1] -> (probs [B, 2, V, V], logits [B, 2, V, V])."""

    def __init__(self, cfg: TFPMConfig):
        super().__init__()
        self.image_norm = ImageNorm()
        self.encoder = ResT(cfg.extractor)
        self.neck = UNetNeck(cfg.extractor.dims, cfg.neck_dims, cfg.neck_convs)
        self.head = MapHead(cfg.neck_dims[-1], cfg.map_size, cfg.head_hidden)

    def forward(self, rgb):
        logits = self.head(self.neck(self.encoder(self.image_norm(rgb))))
        return torch.sigmoid(logits), logits


# --------------------------------------------------------------------------------------------- ResNet
class BasicBlock(nn.Module):
    def __init__(self, cin, cout, stride, norm, groups):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.norm1 = _norm(norm, cout, groups)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.norm2 = _norm(norm, cout, groups)
        self.has_down = stride != 1 or cin != cout
        if self.has_down:
            self.down_conv = nn.Conv2d(cin, cout, 1, stride, 0, bias=False)
            self.down_norm = _norm(norm, cout, groups)

    def forward(self, x):
        y = F.relu(self.norm1(self.conv1(x)))
        y = self.norm2(self.conv2(y))
        if self.has_down:
            x = self.down_norm(self.down_conv(x))
        return F.relu(x + y)


class ResNet18(nn.Module):
    def __init__(self, widths, norm, groups):
        super().__init__()
        self.conv1 = nn.Conv2d(3, widths[0], 7, 2, 3, bias=False)
        self.norm1 = _norm(norm, widths[0], groups)
        cin = widths[0]
        for i, w in enumerate(widths):
            for j in range(2):
                stride = 2 if (i > 0 and j == 0) else 1
                self.add_module(f"layer{i + 1}_{j}", BasicBlock(cin, w, stride, norm, groups))
                cin = w

    def forward(self, x):
        x = F.max_pool2d(F.relu(self.norm1(self.conv1(x))), 3, 2, 1)
        feats = []
        for i in range(4):
            for j in range(2):
                x = getattr(self, f"layer{i + 1}_{j}")(x)
            feats.append(x)
        return feats


class ResNetMapperTorch(nn.Module):
    """rgb [B, 3, S, S] in [0, 1] -> (probs [B, 2, V, V], logits [B, 2, V, V])."""

    def __init__(self, cfg: ResNetMapperConfig):
        super().__init__()
        self.image_norm = ImageNorm()
        self.encoder = ResNet18(cfg.widths, cfg.norm, cfg.groups)
        self.neck = UNetNeck(cfg.widths, cfg.neck_dims, cfg.neck_convs, cfg.norm, cfg.groups)
        self.head = MapHead(cfg.neck_dims[-1], cfg.map_size, cfg.head_hidden)

    def forward(self, rgb):
        logits = self.head(self.neck(self.encoder(self.image_norm(rgb))))
        return torch.sigmoid(logits), logits


# ------------------------------------------------------------------------------------------------ pose
class PoseTorch(nn.Module):
    """(ego_map, prev_ego_map_warped) [B, 2, V, V] -> pose correction [B, 3]."""

    def __init__(self, cfg: PoseConfig):
        super().__init__()
        c1, c2, c3 = cfg.channels
        self.conv1 = nn.Conv2d(4, c1, 4, 2, 0)
        self.conv2 = nn.Conv2d(c1, c2, 4, 2, 0)
        self.conv3 = nn.Conv2d(c2, c3, 3, 1, 0)
        n = cfg.map_size
        for k, s in ((4, 2), (4, 2), (3, 1)):
            n = (n - k) // s + 1
        self.fc = nn.Linear(n * n * c3, cfg.hidden)
        self.dropout = nn.Dropout(cfg.dropout)
        for axis in ("x", "y", "theta"):
            self.add_module(f"head_{axis}_fc1", nn.Linear(cfg.hidden, cfg.head_hidden))
            self.add_module(f"head_{axis}_fc2", nn.Linear(cfg.head_hidden, 1))

    def forward(self, ego_map, prev_ego_map_warped):
        x = torch.cat([prev_ego_map_warped, ego_map], dim=1)
        x = F.relu(self.conv3(F.relu(self.conv2(F.relu(self.conv1(x))))))
        x = x.permute(0, 2, 3, 1).flatten(1)  # channels-last flatten order, as Flax
        x = self.dropout(F.relu(self.fc(x)))
        outs = [getattr(self, f"head_{a}_fc2")(F.relu(getattr(self, f"head_{a}_fc1")(x))) for a in ("x", "y", "theta")]
        return torch.cat(outs, dim=1)


# --------------------------------------------------------------------------------------- global policy
class GlobalPolicyTorch(nn.Module):
    """maps [B, 4, G, G] -> (logits [B, goal_grid**2], value [B])."""

    def __init__(self, cfg: GlobalPolicyConfig):
        super().__init__()
        self.grid = cfg.grid
        cin = cfg.in_channels
        for i, (ch, stride) in enumerate(zip(cfg.actor_channels, (1, 2, 2, 2), strict=True)):
            self.add_module(f"actor_conv{i + 1}", nn.Conv2d(cin, ch, 3, stride, 1))
            cin = ch
        self.actor_conv5 = nn.Conv2d(cin, 1, 3, 1, 1)
        cin = cfg.in_channels
        for i, (ch, stride) in enumerate(zip(cfg.critic_channels, (1, 2, 2, 2, 2), strict=True)):
            self.add_module(f"critic_conv{i + 1}", nn.Conv2d(cin, ch, 3, stride, 1))
            cin = ch
        self.critic_fc1 = nn.Linear(cin, cfg.critic_hidden)
        self.critic_fc2 = nn.Linear(cfg.critic_hidden, 1)

    def forward(self, maps):
        a = maps
        for i in range(4):
            a = F.relu(getattr(self, f"actor_conv{i + 1}")(a))
        a = _resize(a, (self.grid, self.grid))
        logits = self.actor_conv5(a).flatten(1)
        c = maps
        for i in range(5):
            c = F.relu(getattr(self, f"critic_conv{i + 1}")(c))
        c = F.relu(self.critic_fc1(c.mean(dim=(2, 3))))
        return logits, self.critic_fc2(c)[:, 0]


# ---------------------------------------------------------------------------------------- local policy
def _bucket(x: torch.Tensor, b: Buckets) -> torch.Tensor:
    x = x.float()
    lo, hi = b.low, b.high
    if b.log_scale:
        x, lo, hi = torch.log2(x), math.log2(lo), math.log2(hi)
    x = b.count * (x - lo) / (hi - lo)
    return torch.clamp(x, 0, b.count - 1).long()


class ResNetEncoder(nn.Module):
    def __init__(self, out_dim, widths, norm, groups):
        super().__init__()
        self.trunk = ResNet18(widths, norm, groups)
        self.fc = nn.Linear(widths[-1], out_dim)

    def forward(self, x):
        return F.relu(self.fc(self.trunk(x)[-1].mean(dim=(2, 3))))


class LocalPolicyTorch(nn.Module):
    """(rgb [B, 3, S, S], rho [B], phi [B], t [B] int, h [B, H]) -> (logits [B, A], value [B], h_new [B, H])."""

    def __init__(self, cfg: LocalPolicyConfig):
        super().__init__()
        self.cfg = cfg
        self.image_norm = ImageNorm()
        self.encoder = ResNetEncoder(cfg.feature_dim, cfg.widths, cfg.norm, cfg.groups)
        self.rho_embed = nn.Embedding(cfg.rho_buckets.count, cfg.embed_dim)
        self.phi_embed = nn.Embedding(cfg.phi_buckets.count, cfg.embed_dim)
        self.t_embed = nn.Embedding(cfg.t_buckets.count, cfg.embed_dim)
        self.gru = nn.GRU(cfg.feature_dim + 3 * cfg.embed_dim, cfg.hidden)
        self.actor = nn.Linear(cfg.hidden, cfg.num_actions)
        self.critic = nn.Linear(cfg.hidden, 1)

    def forward(self, rgb, rho, phi, t, h):
        cfg = self.cfg
        x = torch.cat(
            [
                self.encoder(self.image_norm(rgb)),
                self.rho_embed(_bucket(rho, cfg.rho_buckets)),
                self.phi_embed(_bucket(phi, cfg.phi_buckets)),
                self.t_embed(_bucket(t, cfg.t_buckets)),
            ],
            dim=1,
        )
        _, h_new = self.gru(x.unsqueeze(0), h.unsqueeze(0))
        h_new = h_new[0]
        return self.actor(h_new), self.critic(h_new)[:, 0], h_new


TORCH_MODULES = {
    "tfpm": TFPMTorch,
    "resnet18": ResNetMapperTorch,
    "pose": PoseTorch,
    "global_policy": GlobalPolicyTorch,
    "local_policy": LocalPolicyTorch,
}


def build_torch(name: str, cfg) -> nn.Module:
    """The PyTorch mirror of network `name` (`cfg`: a `core.config.NetworksConfig` or that network's config), in eval
    mode with torch's random init."""
    if name not in TORCH_MODULES:
        raise ValueError(f"no torch mirror for network {name!r}; expected one of {sorted(TORCH_MODULES)}")
    return TORCH_MODULES[name](config_for(name, cfg)).eval()


def load_state_dict_file(name: str, cfg, path: str | Path) -> nn.Module:
    """`build_torch` + the exported state dict `<name>.pt` (strict) -> eval-mode module. A file that does not fit
    the config raises ValueError naming it."""
    path = Path(path)
    module = build_torch(name, cfg)
    try:
        state = torch.load(str(path), map_location="cpu", weights_only=True)
        module.load_state_dict(state, strict=True)
    except (RuntimeError, OSError, EOFError, ValueError) as e:  # torch raises RuntimeError for both damage and misfit
        raise ValueError(
            f"{path}: cannot load the state dict of {name!r} ({type(e).__name__}: {str(e).splitlines()[0][:160]}); "
            "re-export with `python -m tvenet_jax.export`"
        ) from None
    return module.eval()
