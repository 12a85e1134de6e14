"""Local policy: RGB + short-term goal (rho, phi) + time -> GRU -> action logits and value.

- RGB float32[B, S, S, 3] in [0, 1] -> ImageNet normalisation -> ResNet-18 encoder -> 256-d. The encoder uses
  GroupNorm by default: PPO minibatches are small and correlated (consecutive steps of few envs), so BatchNorm
  statistics would be unreliable and differ between rollout and update.
- rho (m, float32[B]), phi (rad, float32[B]) and t (int32[B] step) are bucketed as OccAnt's BucketingEmbedding:
  idx = clip(count * (x - min) / (max - min), 0, count - 1) truncated to int (x -> log2 x first when
  `log_scale`), then an embedding table of `embed_dim` (32) each
  (`OneHotEmbed`: nn.Embed's parameter and values, looked up as a one-hot product).
- concat (256 + 3 * 32) -> GRU (Flax GRUCell; PyTorch nn.GRU gate order r, z, n) -> hidden h_new.
- actor Dense(num_actions) on h_new, critic Dense(1) on h_new.
`apply(variables, rgb, rho, phi, t, h) -> (logits[B, 4], value[B], h_new[B, H])`.
"""

from __future__ import annotations

import dataclasses
import math

import flax.linen as nn
import jax
import jax.numpy as jnp

from tvenet_jax.core.config import Buckets, LocalPolicyConfig  # noqa: F401  (re-exported)
from tvenet_jax.networks.base import Network, TensorSpec, check_input
from tvenet_jax.networks.layers import OneHotEmbed, normalize_image
from tvenet_jax.networks.resnet import ResNetEncoder


class LocalPolicy(nn.Module):
    cfg: LocalPolicyConfig

    def setup(self):
        cfg = self.cfg
        self.encoder = ResNetEncoder(cfg.feature_dim, cfg.widths, cfg.norm, cfg.groups)
        self.rho_embed = OneHotEmbed(cfg.rho_buckets.count, cfg.embed_dim)
        self.phi_embed = OneHotEmbed(cfg.phi_buckets.count, cfg.embed_dim)
        self.t_embed = OneHotEmbed(cfg.t_buckets.count, cfg.embed_dim)
        self.gru = nn.GRUCell(cfg.hidden)
        self.actor = nn.Dense(cfg.num_actions)
        self.critic = nn.Dense(1)

    def features(self, rgb, rho, phi, t, train: bool = False) -> jax.Array:
        """GRU input float32[B, feature_dim + 3 * embed_dim]."""
        return self.goal_features(self.encode(rgb, train), rho, phi, t)

    def encode(self, rgb, train: bool = False) -> jax.Array:
        """Image features float32[B, feature_dim]."""
        s = self.cfg.image_size
        check_input("local_policy", "rgb", rgb, (s, s, 3), "float32 RGB in [0, 1]")
        return self.encoder(normalize_image(rgb), train)

    def goal_features(self, f, rho, phi, t) -> jax.Array:
        """Image features f float32[B, feature_dim] joined with the goal and time embeddings."""
        cfg = self.cfg
        for name, x in (("rho", rho), ("phi", phi), ("t", t)):
            check_input("local_policy", name, x, (), "one value per env")
        return jnp.concatenate([f, self.rho_embed(cfg.rho_buckets.index(rho)),
                                self.phi_embed(cfg.phi_buckets.index(phi)),
                                self.t_embed(cfg.t_buckets.index(t))], axis=-1)

    def core(self, x: jax.Array, h: jax.Array, train: bool = False) -> tuple[jax.Array, jax.Array, jax.Array]:
        """One GRU step on features x -> (logits, value, h_new) (`train` is accepted for the Network API)."""
        check_input("local_policy", "h", h, (self.cfg.hidden,), "GRU hidden state; see initial_carry")
        h_new, _ = self.gru(h, x)
        return self.actor(h_new), self.critic(h_new)[:, 0], h_new

    def __call__(self, rgb, rho, phi, t, h, train: bool = False):
        return self.core(self.features(rgb, rho, phi, t, train), h, train)


@dataclasses.dataclass(frozen=True)
class LocalPolicyNetwork(Network):
    """`Network` plus the recurrent helpers `initial_carry` and `apply_sequence`."""

    def initial_carry(self, batch: int) -> jax.Array:
        """Zero GRU state float32[batch, hidden]."""
        return jnp.zeros((batch, self.cfg.hidden), jnp.float32)

    def apply(self, variables: dict, *inputs, train: bool = False, rngs: dict | None = None, method=None):
        """As `Network.apply`; with a compute_dtype the recurrent core stays float32 (as in `apply_sequence`)."""
        if self.compute_dtype is None or method is not None:
            return super().apply(variables, *inputs, train=train, rngs=rngs, method=method)
        *obs, h = inputs
        res = super().apply(variables, *obs, train=train, rngs=rngs, method="features")
        feats, updates = res if train else (res, None)
        out = self.module.apply(variables, feats, h, method="core")
        return (out, updates) if train else out

    def apply_sequence(self, variables: dict, rgb, rho, phi, t, h0, reset=None, train: bool = False,
                       rngs: dict | None = None):
        """Run T steps: rgb [T, B, S, S, 3], rho/phi/t [T, B], h0 [B, H], reset bool[T, B] (zero h before step).

        The encoder runs once on all T * B frames; the GRU is a `lax.scan` over time. Returns
        `(logits [T, B, A], value [T, B], h_T [B, H])` (plus the updates dict when `train=True`).
        """
        tt, b = rgb.shape[:2]
        flat = [x.reshape(tt * b, *x.shape[2:]) for x in (rgb, rho, phi, t)]
        res = self.apply(variables, *flat, train=train, rngs=rngs, method="features")
        feats, updates = res if train else (res, None)
        feats = feats.reshape(tt, b, -1)
        reset = jnp.zeros((tt, b), bool) if reset is None else reset

        def step(h, inp):
            x, r = inp
            h = jnp.where(r[:, None], 0.0, h)
            logits, value, h = self.module.apply(variables, x, h, method="core")
            return h, (logits, value)

        h_t, (logits, value) = jax.lax.scan(step, h0, (feats, reset))
        return ((logits, value, h_t), updates) if train else (logits, value, h_t)


def make_local_policy(cfg: LocalPolicyConfig = LocalPolicyConfig()) -> LocalPolicyNetwork:
    """`apply(variables, rgb, rho, phi, t, h) -> (logits [B, A], value [B], h_new [B, H])`."""
    s = cfg.image_size
    ins = (TensorSpec("rgb", (s, s, 3)),
           TensorSpec("rho", (), kind="scalar", low=0.0, high=5.0),
           TensorSpec("phi", (), kind="scalar", low=-math.pi, high=math.pi),
           TensorSpec("t", (), dtype="int32", kind="scalar", low=0, high=1000),
           TensorSpec("h", (cfg.hidden,), kind="vector", low=-1.0, high=1.0))
    outs = (TensorSpec("logits", (cfg.num_actions,), kind="vector"), TensorSpec("value", (), kind="scalar"),
            TensorSpec("h_new", (cfg.hidden,), kind="vector"))
    return LocalPolicyNetwork("local_policy", LocalPolicy(cfg), cfg, ins, outs)
