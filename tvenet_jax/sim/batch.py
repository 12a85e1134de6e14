"""Build per-scene `EnvParams`, fit a scene set to shared capacities and stack scenes into one vmappable batch."""

from __future__ import annotations

from collections.abc import Sequence

import jax
import numpy as np

from tvenet_jax.render.shading import LIGHT_SLOT_FIELDS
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



def fit_light_slots(params: Sequence[EnvParams]) -> list[EnvParams]:
    """The scenes of one set with their light slots cut to the most lit scene's count (at least one).

    Every pixel's shading loops over the light slots, valid or not, and the loader keeps `MAX_LIGHTS` of them;
    generated apartments light 1-3, so the empty slots cost up to a fifth of an RGB frame on a CPU. Valid lights fill
    the first slots (`scene_loader.extract_lights`), so the pictures do not change. Apply it to the whole set a
    run stacks its batches from (not to each batch), so that every batch has the same shapes."""
    if not params:
        return []
    k = max(1, max(int(np.asarray(p.lights.valid).sum()) for p in params))
    return [p.replace(lights=p.lights.replace(**{f: np.asarray(getattr(p.lights, f))[:k]
                                                  for f in LIGHT_SLOT_FIELDS})) for p in params]
