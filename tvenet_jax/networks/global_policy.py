"""Global policy: actor-critic over the G x G map crop choosing a long-term goal cell.

Input float32[B, G, G, 4]: channels (obstacle prob, explored prob, current position, visited), in [0, 1].
- actor (fully convolutional, five convs): conv3x3 -> 32, three conv3x3 stride 2 (-> ceil(G/8) cells, 64 ch),
  bilinear resize to goal_grid x goal_grid when that differs from ceil(G/8), conv3x3 -> 1 logit per goal cell.
  Logits flattened row-major: index k is goal-grid cell (row k // goal_grid, col k % goal_grid), whose centre is
  at map pixel ((row + 0.5) * G / goal_grid, (col + 0.5) * G / goal_grid) of the input (same row/col axes).
- critic: conv3x3 -> 32 then four conv3x3 stride 2 (64, 64, 64, 32), global average pool, Dense 256 -> ReLU,
  Dense 1. No normalisation layers (PPO minibatches make batch statistics unreliable).
Outputs `(logits float32[B, goal_grid**2], value float32[B])`.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from tvenet_jax.core.config import GlobalPolicyConfig  # noqa: F401  (re-exported)
from tvenet_jax.networks.base import Network, TensorSpec, check_input
from tvenet_jax.networks.layers import conv, resize_bilinear


class GlobalPolicy(nn.Module):
    cfg: GlobalPolicyConfig

    @nn.compact
    def __call__(self, maps: jax.Array, train: bool = False) -> tuple[jax.Array, jax.Array]:
        cfg = self.cfg
        g = cfg.map_size
        check_input("global_policy", "maps", maps, (g, g, cfg.in_channels),
                    "channels: obstacles, explored, current position, visited")
        a = maps
        for i, (ch, stride) in enumerate(zip(cfg.actor_channels, (1, 2, 2, 2), strict=True)):
            a = nn.relu(conv(ch, 3, stride, name=f"actor_conv{i + 1}")(a))
        a = resize_bilinear(a, (cfg.grid, cfg.grid))
        logits = conv(1, 3, name="actor_conv5")(a).reshape(maps.shape[0], -1)

        c = maps
        for i, (ch, stride) in enumerate(zip(cfg.critic_channels, (1, 2, 2, 2, 2), strict=True)):
            c = nn.relu(conv(ch, 3, stride, name=f"critic_conv{i + 1}")(c))
        c = nn.relu(nn.Dense(cfg.critic_hidden, name="critic_fc1")(c.mean(axis=(1, 2))))
        value = nn.Dense(1, name="critic_fc2")(c)[:, 0]
        return logits, value


def make_global_policy(cfg: GlobalPolicyConfig = GlobalPolicyConfig()) -> Network:
    """`apply(variables, maps) -> (logits [B, goal_grid**2], value [B])`."""
    g = cfg.map_size
    ins = (TensorSpec("maps", (g, g, cfg.in_channels)),)
    outs = (TensorSpec("logits", (cfg.grid * cfg.grid,), kind="vector"), TensorSpec("value", (), kind="scalar"))
    return Network("global_policy", GlobalPolicy(cfg), cfg, ins, outs)


def add_view_channel(variables: dict) -> dict:
    """Global Policy variables for a 4-channel view -> the same policy on the 5-channel view (`GlobalPolicyConfig`
    `in_channels` 5): the first actor and critic convolutions get zero weights on the new channel."""
    params = dict(variables["params"])
    for name in ("actor_conv1", "critic_conv1"):
        layer = dict(params[name])
        k = jnp.asarray(layer["kernel"])
        if k.shape[2] != 4:
            raise ValueError(f"global_policy.{name}.kernel has {k.shape[2]} input channels; expected 4 to widen")
        layer["kernel"] = jnp.concatenate([k, jnp.zeros(k.shape[:2] + (1,) + k.shape[3:], k.dtype)], axis=2)
        params[name] = layer
    return {**variables, "params": params}
