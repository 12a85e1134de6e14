"""Pose estimator (Active Neural SLAM style): predicts a correction to the odometry pose change.

Inputs: the current egocentric map and the previous egocentric map already warped by odometry into the
current frame (the warp is the maps module's job), each float32[B, V, V, 2] in [0, 1]. They are stacked
[previous, current] on channels, then conv4x4 s2 -> ReLU -> conv4x4 s2 -> ReLU -> conv3x3 -> ReLU (no padding,
as ANS), flattened (channels-last order), Dense 1024 -> ReLU -> dropout, and three separate heads
Dense(head_hidden) -> ReLU -> Dense(1) for dx, dy, dtheta. Output float32[B, 3] = (dx m, dy m, dtheta rad),
a correction in the robot frame to add to the odometry increment.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from tvenet_jax.core.config import PoseConfig  # noqa: F401  (re-exported)
from tvenet_jax.networks.base import Network, TensorSpec, check_input
from tvenet_jax.networks.layers import conv


class PoseEstimator(nn.Module):
    cfg: PoseConfig

    @nn.compact
    def __call__(self, ego_map: jax.Array, prev_ego_map_warped: jax.Array, train: bool = False) -> jax.Array:
        cfg = self.cfg
        v = cfg.map_size
        check_input("pose", "ego_map", ego_map, (v, v, 2), "current egocentric map")
        check_input("pose", "prev_ego_map_warped", prev_ego_map_warped, (v, v, 2), "previous map warped")
        x = jnp.concatenate([prev_ego_map_warped, ego_map], axis=-1)
        c1, c2, c3 = cfg.channels
        x = nn.relu(conv(c1, 4, 2, padding=0, name="conv1")(x))
        x = nn.relu(conv(c2, 4, 2, padding=0, name="conv2")(x))
        x = nn.relu(conv(c3, 3, 1, padding=0, name="conv3")(x))
        x = nn.relu(nn.Dense(cfg.hidden, name="fc")(x.reshape(x.shape[0], -1)))
        x = nn.Dropout(cfg.dropout, deterministic=not train)(x)
        outs = []
        for axis in ("x", "y", "theta"):
            h = nn.relu(nn.Dense(cfg.head_hidden, name=f"head_{axis}_fc1")(x))
            # Zero-initialised output: an untrained estimator predicts no correction (plain odometry).
            outs.append(nn.Dense(1, kernel_init=nn.initializers.zeros, name=f"head_{axis}_fc2")(h))
        return jnp.concatenate(outs, axis=-1)


def make_pose(cfg: PoseConfig = PoseConfig()) -> Network:
    """`apply(variables, ego_map, prev_ego_map_warped) -> float32[B, 3]`; train=True needs a dropout rng."""
    v = cfg.map_size
    ins = (TensorSpec("ego_map", (v, v, 2)), TensorSpec("prev_ego_map_warped", (v, v, 2)))
    outs = (TensorSpec("pose_delta", (3,), kind="vector"),)
    return Network("pose", PoseEstimator(cfg), cfg, ins, outs, uses_dropout=cfg.dropout > 0)
