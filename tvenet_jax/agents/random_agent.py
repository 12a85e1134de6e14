"""Uniformly random actions (FORWARD / TURN_LEFT / TURN_RIGHT, never STOP): the lower baseline.

It maps like the frontier agent (ground-truth depth projection registered with the odometry pose), so its map
can be scored with the same metrics.
"""

from __future__ import annotations

import dataclasses

import flax.struct
import jax
import jax.numpy as jnp

from tvenet_jax.agents import base
from tvenet_jax.agents.frontier import observe_gt_depth
from tvenet_jax.constants import TURN_RIGHT
from tvenet_jax.sim.env import EnvParams, EnvState, JetbotEnv


@flax.struct.dataclass
class RandomState:
    """maps: base.MapState of the env."""

    maps: base.MapState


@dataclasses.dataclass(frozen=True)
class RandomAgent:
    """Random walk behind the `Agent` protocol (hashable: static config only)."""

    map_cfg: base.MapConfig
    cam_forward: float
    far: float
    name: str = "random"

    def init(self, params: EnvParams, state: EnvState, key) -> RandomState:
        del key
        return RandomState(maps=base.init_map_state(self.map_cfg, params, state))

    def act(self, params: EnvParams, state: EnvState, ast: RandomState, key, step=None):
        del step
        maps = observe_gt_depth(self.map_cfg, self.cam_forward, self.far, params, state, ast.maps)
        action = jax.random.randint(key, (), 0, TURN_RIGHT + 1).astype(jnp.int32)  # STOP (3) excluded
        return action, RandomState(maps=maps)


def make_random_agent(env: JetbotEnv, map_cfg: base.MapConfig) -> RandomAgent:
    """The random agent for `env`'s camera (forward offset, far plane)."""
    return RandomAgent(map_cfg=map_cfg, cam_forward=float(env.cfg.robot.cam_forward), far=float(env.cfg.far))
