"""The agent's map bookkeeping on the robot, in NumPy: registration, the Global Policy's view, the goal mask.

The same formulas as `tvenet_jax.maps.registration`, `tvenet_jax.agents.tvenet.global_input` / `goal_mask` and
`tvenet_jax.agents.frontier.frontier_cells` (docs/CONVENTIONS.md), without jax; poses, frames and the map layout
are the shared `tvenet_jax.core.frames` and `core.config.MapConfig` (the allocentric map is centred on the map
frame's origin, the robot starts at (0, 0, yaw 0)). Registration is a bilinear spatial transformer over a W x W
window around the robot (W = 2 ceil(1.15 V) + 2), so its cost does not grow with M.
"""

from __future__ import annotations

import cv2
import numpy as np

from tvenet_jax.core.astar import robot_distance_m
from tvenet_jax.core.config import AgentConfig, MapConfig
from tvenet_jax.core.frames import (
    body_to_ego_cell,
    body_to_world,
    cell_to_world,
    ego_cell_centers,
    world_to_body,
    world_to_cell,
    world_to_cell_index,
    wrap_angle,
)
from tvenet_jax.core.grid import path_nearness
from tvenet_jax.core.modes import FRONTIER_MIN_GOAL_M, GOAL_MASKS, NEAR_PENALTY_M
from tvenet_jax.core.sampling import sample_bilinear

EXPLORED = 1  # channel of the explored probability


def ego_window(ego_map: np.ndarray, pose: np.ndarray, maps: MapConfig) -> tuple[np.ndarray, tuple[int, int]]:
    """ego_map float[V, V, C] seen from map-frame pose warped into the allocentric W x W window around the
    robot; returns (window float32[W, W, C], (i0, j0)): window cell (a, b) is global cell (i0 + a, j0 + b)."""
    v, w, m = maps.ego_size, maps.ego.window, maps.map_size
    if ego_map.ndim != 3 or ego_map.shape[:2] != (v, v):
        raise ValueError(f"ego_map must be float[V, V, C] with V={v}, got shape {ego_map.shape}")
    if w > m:
        raise ValueError(f"registration window W={w} exceeds map_size M={m}; use a larger map")
    pose = np.asarray(pose, np.float64)
    corner = np.clip(world_to_cell_index(pose[:2], maps.mapg) - w // 2, 0, m - w)
    # Only window cells over the ego map's footprint (the body-frame square where a bilinear tap lands on it) can
    # get a non-zero sample: sample the block that bounds it, the rest of the window stays 0.
    half, res = v / 2 + 0.5, maps.res
    square = np.array([[-0.5, -half], [-0.5, half], [v + 0.5, -half], [v + 0.5, half]]) * res
    span = world_to_cell(body_to_world(pose, square), maps.mapg) - corner
    lo = np.clip(np.floor(span.min(axis=0)).astype(np.int64) - 1, 0, w)
    hi = np.clip(np.ceil(span.max(axis=0)).astype(np.int64) + 2, lo, w)
    ii, jj = np.meshgrid(corner[0] + np.arange(lo[0], hi[0]), corner[1] + np.arange(lo[1], hi[1]), indexing="ij")
    body = world_to_body(pose, cell_to_world(np.stack([ii, jj], axis=-1), maps.mapg))
    window = np.zeros((w, w, ego_map.shape[-1]), np.float32)
    window[lo[0] : hi[0], lo[1] : hi[1]] = sample_bilinear(ego_map.astype(np.float32), body_to_ego_cell(body, maps.ego))
    return window, (int(corner[0]), int(corner[1]))


def register(global_map: np.ndarray, ego_map: np.ndarray, pose: np.ndarray, maps: MapConfig) -> np.ndarray:
    """Aggregate ego_map float[V, V, C] into global_map float32[M, M, C] *in place* (and return it), with the
    registration settings of `maps` (`MapConfig.register_mode`, `register_beta`, `register_explored`).

    'max' (ANS): elementwise max. 'avg' (OccAnt): where the new view observes (explored > register_explored), the
    other channels become beta * old + (1 - beta) * new on cells explored before (> 0.5) and new elsewhere;
    explored = max.
    """
    mode, beta, explored_threshold = maps.register_mode, maps.register_beta, maps.register_explored
    m = maps.map_size
    if global_map.shape != (m, m, ego_map.shape[-1]):
        raise ValueError(
            f"global_map must be float[M, M, C] = {(m, m, ego_map.shape[-1])}, got {global_map.shape}"
        )
    if mode not in ("max", "avg"):
        raise ValueError(f"register mode must be 'max' or 'avg', got {mode!r}")
    win, (i0, j0) = ego_window(ego_map, pose, maps)
    w = win.shape[0]
    old = global_map[i0 : i0 + w, j0 : j0 + w]
    if mode == "max":
        np.maximum(old, win, out=old)
    else:
        observed = win[..., EXPLORED : EXPLORED + 1] > np.float32(explored_threshold)
        seen_before = old[..., EXPLORED : EXPLORED + 1] > 0.5
        explored = np.maximum(old[..., EXPLORED], win[..., EXPLORED])
        avg = np.where(seen_before, np.float32(beta) * old + np.float32(1.0 - beta) * win, win)
        old[...] = np.where(observed, avg, old)
        old[..., EXPLORED] = explored
    return global_map


def warp_ego_by_delta(prev_ego: np.ndarray, delta: np.ndarray, maps: MapConfig) -> np.ndarray:
    """The previous ego map float[V, V, C] in the current ego frame; delta = body-frame motion from the
    previous pose to the current one (zero where nothing maps)."""
    prev_xy = body_to_world(np.asarray(delta, np.float64), ego_cell_centers(maps.ego, np, np.float64))
    return sample_bilinear(prev_ego.astype(np.float32), body_to_ego_cell(prev_xy, maps.ego))


def mark_visited(visited: np.ndarray, pose: np.ndarray, maps: MapConfig) -> None:
    i, j = np.clip(world_to_cell_index(np.asarray(pose, np.float64)[:2], maps.mapg), 0, maps.map_size - 1)
    visited[i, j] = 1.0


def global_input(
    global_map: np.ndarray,
    visited: np.ndarray,
    pose: np.ndarray,
    maps: MapConfig,
    g: int,
    marker_radius: float = 2.0,
    nearness: np.ndarray | None = None,
) -> np.ndarray:
    """The Global Policy's view float32[G, G, C]: obstacles (max-pooled), explored (mean), current position (a
    disk of `marker_radius` G cells around the robot's map cell / k, as `agents.tvenet.global_input`), visited
    (max), from M x M maps pooled by k = M / G; then `nearness` float[G, G] (`core.grid.path_nearness`) as a 5th
    channel where given."""
    m = maps.map_size
    k = m // g
    occ = global_map[..., 0] * (global_map[..., 1] > 0.5)
    # float32 like the JAX agent, so cells on the disk's rim fall on the same side
    ij = world_to_cell_index(np.asarray(pose, np.float64)[:2], maps.mapg).astype(np.float32) / np.float32(k)
    c = np.arange(g, dtype=np.float32) + np.float32(0.5)
    half = np.float32(0.5)
    d2 = (c[:, None] - ij[0] - half) ** 2 + (c[None, :] - ij[1] - half) ** 2
    here = (d2 <= np.float32(marker_radius**2)).astype(np.float32)
    channels = [
        occ.reshape(g, k, g, k).max(axis=(1, 3)),
        global_map[..., 1].reshape(g, k, g, k).mean(axis=(1, 3)),
        here,
        visited.reshape(g, k, g, k).max(axis=(1, 3)),
    ]
    if nearness is not None:
        channels.append(nearness)
    return np.stack(channels, axis=-1).astype(np.float32)


def policy_view(global_map: np.ndarray, visited: np.ndarray, pose: np.ndarray, a: AgentConfig) -> np.ndarray:
    """`global_input` with the agent's settings, the path-nearness channel included where its Global Policy takes
    one (`GlobalPolicyConfig.in_channels` 5; the host A*'s grid, `core.astar.robot_distance_m`)."""
    gp = a.nets.global_policy
    nearness = None
    if gp.distance_channel:
        dist = robot_distance_m(global_map, pose, a.maps.mapg, a.robot_radius, a.planner_downsample)
        nearness = path_nearness(dist, a.planner_downsample, a.maps.map_size, gp.map_size, gp.distance_scale_m)
    return global_input(global_map, visited, pose, a.maps, a.global_map_size, a.marker_radius, nearness)


def box_count(mask: np.ndarray, size: int) -> np.ndarray:
    """uint16[H, W]: True cells of mask bool[H, W] in the size x size window centred on each cell (odd size;
    outside the map counts as False), as `jax.lax.reduce_window(..., 'SAME')` of `agents.frontier`."""
    return cv2.boxFilter(
        np.asarray(mask, np.uint8), cv2.CV_16U, (size, size), normalize=False, borderType=cv2.BORDER_CONSTANT
    )


def frontier_cells(global_map: np.ndarray, min_unknown: int = 8) -> np.ndarray:
    """bool[M, M] frontier of the map: explored free cells with at least `min_unknown` unexplored cells in their
    5 x 5 window (`agents.frontier.frontier_cells(global_map, 1, min_unknown, 1)`)."""
    explored = global_map[..., 1] > 0.5
    free = explored & (global_map[..., 0] <= 0.5)
    return free & (box_count(~explored, 5) >= min_unknown)


def goal_mask(global_map: np.ndarray, grid: int, mode: str = "frontier", min_unknown: int = 8) -> np.ndarray:
    """bool[grid * grid] long-term goal cells the agent may choose (`agents.tvenet.goal_mask`): mode
    'frontier' keeps the goal cells holding frontier of its map (every cell while there is none), 'none' all."""
    if mode == "none":
        return np.ones(grid * grid, bool)
    if mode not in GOAL_MASKS:
        raise ValueError(f"goal_mask must be one of {GOAL_MASKS}, got {mode!r}")
    m = global_map.shape[0]
    if not 1 <= grid <= m:
        raise ValueError(f"goal grid {grid} must be in [1, map_size={m}]")
    frontier = frontier_cells(global_map, min_unknown)
    # goal cell (r, c) spans map rows [r * m / grid, (r + 1) * m / grid): pool by cell-centre membership
    starts = np.flatnonzero(np.diff((np.arange(m) * grid) // m, prepend=-1))  # grid <= m: every cell has rows
    pooled = np.logical_or.reduceat(np.logical_or.reduceat(frontier, starts, axis=0), starts, axis=1)
    mask = pooled.reshape(-1)
    return mask if mask.any() else np.ones_like(mask)


def goal_cell_of(index: int, map_size: int, grid: int) -> tuple[int, int]:
    """Map cell (i, j) at the centre of goal-grid cell `index` (row-major)."""
    cell = map_size / grid
    return int((index // grid + 0.5) * cell), int((index % grid + 0.5) * cell)


def frontier_point(global_map: np.ndarray, pose: np.ndarray, index: int, a: AgentConfig) -> tuple[int, int]:
    """Map cell (i, j) a long-term goal `index` drives to with `goal_point` 'frontier'
    (`agents.tvenet.frontier_point`): the frontier cell inside goal cell `index` nearest to the robot by path on
    the host A*'s grid, preferring those at least FRONTIER_MIN_GOAL_M away; its centre where it holds none."""
    m, k, grid = a.maps.map_size, a.planner_downsample, a.goal_grid
    dist = robot_distance_m(global_map, pose, a.maps.mapg, a.robot_radius, k)
    dist = np.repeat(np.repeat(dist, k, axis=0), k, axis=1)[:m, :m]  # at map resolution
    cost = np.where(frontier_cells(global_map, a.frontier_min_unknown), dist, np.inf)
    cost = np.where(cost < FRONTIER_MIN_GOAL_M, cost + NEAR_PENALTY_M, cost)
    span = (np.arange(m) * grid) // m
    inside = (span[:, None] == index // grid) & (span[None, :] == index % grid)
    c = np.where(inside, cost, np.inf).reshape(-1)
    best = int(np.argmin(c))
    return (best // m, best % m) if np.isfinite(c[best]) else goal_cell_of(index, m, grid)


def goal_polar(pose: np.ndarray, goal_xy: np.ndarray) -> tuple[float, float]:
    """Distance rho and bearing phi (relative to the heading) from pose (x, y, yaw) to goal_xy."""
    d = np.asarray(goal_xy, np.float64) - np.asarray(pose, np.float64)[:2]
    return float(np.hypot(d[0], d[1])), float(wrap_angle(np.arctan2(d[1], d[0]) - pose[2]))
