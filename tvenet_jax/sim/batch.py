"""Build per-scene `EnvParams` and stack different scenes into one vmappable batch."""

from __future__ import annotations

from collections.abc import Sequence

import jax
import numpy as np

from tvenet_jax.sim import actuation
from tvenet_jax.sim.env import EnvConfig, EnvParams, RandomizationParams, no_randomization
from tvenet_jax.sim.physics import slot_params
from tvenet_jax.sim.scene_loader import LoadedScene
from tvenet_jax.sim.spawn import spawn_points


def make_params(
    scene: LoadedScene,
    cfg: EnvConfig,
    noise: actuation.NoiseParams | None = None,
    randomization: RandomizationParams | None = None,
    seed: int = 0,
) -> EnvParams:
    """EnvParams (numpy leaves) of one loaded scene."""
    xy, n = spawn_points(scene, cfg.robot.radius, cfg.spawn_points, seed)
    return EnvParams(
        geoms=scene.geoms,
        lights=scene.lights,
        slots=slot_params(scene.geoms, cfg.physics, scene.path, scene.mesh_colliders),
        spawn_xy=xy,
        spawn_count=np.int32(n),
        noise=actuation.locobot_noise() if noise is None else noise,
        randomization=no_randomization() if randomization is None else randomization,
        center=np.asarray(scene.center, np.float32),
    )


def stack_params(params: Sequence[EnvParams]) -> EnvParams:
    """Stack per-scene params along a new leading axis (all scenes must share the config's capacities)."""
    return jax.tree_util.tree_map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *params)
