"""Differentiable registration of egocentric maps into the allocentric map (bilinear spatial transformer).

Every cell of a static W x W window around the robot is inverse-warped into the ego frame and sampled
bilinearly (zero outside the ego map), so the cost is O(W^2 C), independent of the global map size M.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from tvenet_jax.core.sampling import sample_bilinear
from tvenet_jax.maps.frames import (
    EgoGeometry,
    MapGeometry,
    body_to_ego_cell,
    body_to_world,
    cell_to_world,
    ego_cell_centers,
    world_to_body,
    world_to_cell_index,
)

EXPLORED = 1  # channel index of the explored probability


def _window_corner(pose, mapg: MapGeometry, w: int):
    if w > mapg.size:
        raise ValueError(
            f"registration window W={w} exceeds the map size M={mapg.size}; use a larger MapGeometry.size "
            "or pass a smaller `window`"
        )
    rc = world_to_cell_index(pose[:2], mapg)
    # Clamped so the window lies inside the map; it still covers every in-map cell the ego map can reach.
    return jnp.clip(rc - w // 2, 0, mapg.size - w)


def ego_to_allocentric_window(ego_map, pose, mapg: MapGeometry, ego: EgoGeometry, window: int | None = None):
    """Warp ego_map float[V, V, C] seen from world `pose` (x, y, yaw) into an allocentric window.

    Returns (window float[W, W, C], (i0, j0)): window cell (a, b) is global cell (i0 + a, j0 + b). The corner
    is clamped so the window lies inside the map (ego content falling outside the map is dropped).
    """
    w = ego.window if window is None else int(window)
    if ego_map.ndim != 3 or ego_map.shape[:2] != (ego.size, ego.size):
        raise ValueError(f"ego_map must be float[V, V, C] with V={ego.size}, got shape {ego_map.shape}")
    pose = jnp.asarray(pose, jnp.float32)
    corner = _window_corner(pose, mapg, w)
    a = jnp.arange(w, dtype=jnp.int32)
    ii, jj = jnp.meshgrid(corner[0] + a, corner[1] + a, indexing="ij")
    xy = cell_to_world(jnp.stack([ii, jj], axis=-1), mapg)
    ec = body_to_ego_cell(world_to_body(pose, xy), ego)
    return sample_bilinear(ego_map, ec), (corner[0], corner[1])


def register(
    global_map,
    ego_map,
    pose,
    mapg: MapGeometry,
    ego: EgoGeometry,
    mode: str = "max",
    beta: float = 0.9,
    window: int | None = None,
    explored_threshold: float = 0.5,
):
    """Aggregate ego_map float[V, V, C] (channel 1 = explored) into global_map float[M, M, C].

    mode 'max' (ANS): elementwise max, so one false positive is permanent. mode 'avg' (OccAnt): where the new
    map observes (explored > explored_threshold), non-explored channels become beta * old + (1 - beta) * new on
    previously explored cells (old explored > 0.5) and new on newly explored ones; explored = max(old, new).
    """
    if mode not in ("max", "avg"):
        raise ValueError(f"register mode must be 'max' or 'avg', got {mode!r}")
    if global_map.shape != (mapg.size, mapg.size, ego_map.shape[-1]):
        raise ValueError(
            f"global_map must be float[M, M, C] = {(mapg.size, mapg.size, ego_map.shape[-1])}, "
            f"got {global_map.shape}"
        )
    win, (i0, j0) = ego_to_allocentric_window(ego_map, pose, mapg, ego, window)
    w = win.shape[0]
    c = global_map.shape[-1]
    old = jax.lax.dynamic_slice(global_map, (i0, j0, 0), (w, w, c))
    if mode == "max":
        new = jnp.maximum(old, win)
    else:
        observed = (win[..., EXPLORED] > explored_threshold)[..., None]
        seen_before = (old[..., EXPLORED] > 0.5)[..., None]
        avg = jnp.where(seen_before, beta * old + (1.0 - beta) * win, win)
        new = jnp.where(observed, avg, old)
        new = new.at[..., EXPLORED].set(jnp.maximum(old[..., EXPLORED], win[..., EXPLORED]))
    return jax.lax.dynamic_update_slice(global_map, new.astype(global_map.dtype), (i0, j0, 0))


def warp_ego_by_delta(prev_ego, delta, ego: EgoGeometry):
    """The previous ego map float[V, V, C] expressed in the current ego frame, where delta = (dx, dy, dyaw) is
    the body-frame motion from the previous pose to the current one (zero where nothing maps)."""
    delta = jnp.asarray(delta, jnp.float32)
    prev_xy = body_to_world(delta, ego_cell_centers(ego))  # current-body points in the previous body frame
    return sample_bilinear(prev_ego, body_to_ego_cell(prev_xy, ego))
