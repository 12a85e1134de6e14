"""The frames and map layout of docs/CONVENTIONS.md for the JAX side: `tvenet_jax.core.frames` (array-generic,
numpy-only) re-exported, with the two coordinate grids that take no array argument built in `jax.numpy`."""

from __future__ import annotations

import jax.numpy as jnp

from tvenet_jax.core import frames as _core
from tvenet_jax.core.frames import (  # noqa: F401  (re-exported)
    EgoGeometry,
    MapGeometry,
    array_namespace,
    body_to_ego_cell,
    body_to_world,
    cell_to_world,
    compose,
    relative,
    rotate,
    world_to_body,
    world_to_cell,
    world_to_cell_index,
    wrap_angle,
)


def cell_centers(mapg: MapGeometry):
    """World xy float32[M, M, 2] (jax) of every allocentric cell centre (`core.frames.cell_centers`)."""
    return _core.cell_centers(mapg, jnp)


def ego_cell_centers(ego: EgoGeometry):
    """Body-frame xy float32[V, V, 2] (jax) of every ego-map cell centre (`core.frames.ego_cell_centers`)."""
    return _core.ego_cell_centers(ego, jnp)
