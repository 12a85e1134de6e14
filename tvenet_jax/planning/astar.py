"""Host A* planner (numpy + heapq, one env) on the grid of `tvenet_jax.planning.grid`."""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

from tvenet_jax.maps.frames import MapGeometry, cell_to_world, world_to_cell_index
from tvenet_jax.planning.grid import MOVES, SQRT2, clear_around, inflate_np, inflation_cells, nearest_free_np


@dataclass
class AStarResult:
    """path: cells (i, j) from start to goal (empty if not found); length_cells: octile path length (inf if
    not found); found: a path exists; goal: the goal actually used (moved to the nearest free cell if it was
    blocked)."""

    path: list[tuple[int, int]]
    length_cells: float
    found: bool
    goal: tuple[int, int]


def _check_cell(name: str, cell, shape) -> tuple[int, int]:
    i, j = int(cell[0]), int(cell[1])
    if not (0 <= i < shape[0] and 0 <= j < shape[1]):
        raise ValueError(f"{name} cell {(i, j)} lies outside the grid of shape {shape}; clip it into the map")
    return i, j


def plan(occupancy, start, goal, inflate_cells: float = 0.0) -> AStarResult:
    """Shortest 8-connected path (octile costs, no corner cutting) on occupancy float/bool[H, W]
    (True or > 0.5 = obstacle), obstacles inflated by a disk of `inflate_cells`. The cells within that radius of
    the start are always allowed (`grid.clear_around`); a goal inside an obstacle is moved to the nearest free cell."""
    occ = np.asarray(occupancy)
    if occ.ndim != 2:
        raise ValueError(f"occupancy must be a 2-D grid [H, W], got shape {occ.shape}")
    h, w = occ.shape
    start = _check_cell("start", start, occ.shape)
    goal = _check_cell("goal", goal, occ.shape)
    free = clear_around(~inflate_np(occ > 0.5, inflate_cells), start, int(math.floor(inflate_cells + 1e-9)))
    goal = nearest_free_np(free, goal)
    if not free[goal]:
        return AStarResult([], math.inf, False, goal)

    flat = free.ravel().tolist()
    n = h * w
    s, g = start[0] * w + start[1], goal[0] * w + goal[1]
    gi, gj = goal
    best = [math.inf] * n
    parent = [-1] * n
    closed = bytearray(n)
    best[s] = 0.0

    def heuristic(i, j):
        a, b = abs(i - gi), abs(j - gj)
        return (a + b) + (SQRT2 - 2.0) * min(a, b)

    heap = [(heuristic(*start), 0.0, s)]
    while heap:
        _, gs, u = heapq.heappop(heap)
        if closed[u]:
            continue
        if u == g:
            break
        closed[u] = 1
        ui, uj = divmod(u, w)
        for di, dj, cost in MOVES:
            vi, vj = ui + di, uj + dj
            if vi < 0 or vi >= h or vj < 0 or vj >= w:
                continue
            v = vi * w + vj
            if closed[v] or not flat[v]:
                continue
            if di and dj and not (flat[ui * w + vj] and flat[vi * w + uj]):
                continue
            ng = gs + cost
            if ng < best[v]:
                best[v] = ng
                parent[v] = u
                heapq.heappush(heap, (ng + heuristic(vi, vj), ng, v))
    if not math.isfinite(best[g]):
        return AStarResult([], math.inf, False, goal)
    path = [g]
    while path[-1] != s:
        path.append(parent[path[-1]])
    return AStarResult([divmod(c, w) for c in reversed(path)], best[g], True, goal)


def path_lengths(path) -> np.ndarray:
    """float64[len(path)]: cumulative octile length from the first cell to each cell of the path."""
    if len(path) == 0:
        return np.zeros(0)
    p = np.asarray(path, np.int64)
    steps = np.abs(np.diff(p, axis=0))
    if np.any(steps > 1):
        raise ValueError("path must be a sequence of 8-connected neighbouring cells")
    cost = np.where(steps.sum(axis=1) == 2, SQRT2, 1.0)
    return np.concatenate([[0.0], np.cumsum(cost)])


def short_term_goal(path, dist_cells: float) -> tuple[tuple[int, int], float]:
    """The farthest path cell at most `dist_cells` along the path from its start, and its distance along it
    (the path's end if it is shorter). Raises on an empty path."""
    if len(path) == 0:
        raise ValueError("short_term_goal needs a non-empty path (check AStarResult.found first)")
    cum = path_lengths(path)
    k = int(np.searchsorted(cum, dist_cells + 1e-9, side="right")) - 1
    return tuple(int(c) for c in path[k]), float(cum[k])


@dataclass
class MapPlan:
    """Result of `plan_on_map` (lengths in metres, cells in the map's grid)."""

    found: bool
    path: list[tuple[int, int]]
    length_m: float
    start_cell: tuple[int, int]
    goal_cell: tuple[int, int]
    stg_cell: tuple[int, int]
    stg_xy: np.ndarray
    stg_dist_m: float


def plan_on_map(global_map, pose, goal, mapg: MapGeometry, robot_radius: float, step_m: float) -> MapPlan:
    """A* on a global map float[M, M, 2] (obstacle = explored > 0.5 & occupied > 0.5; unexplored is free) from
    the robot's world `pose` (x, y, yaw) to the map cell `goal` (i, j), obstacles inflated by `robot_radius`
    metres, then the short-term goal `step_m` along the path. Start and goal are clipped into the map."""
    gm = np.asarray(global_map)
    if gm.shape != (mapg.size, mapg.size, 2):
        raise ValueError(f"global_map must be float[M, M, 2] with M={mapg.size}, got shape {gm.shape}")
    obstacle = (gm[..., 1] > 0.5) & (gm[..., 0] > 0.5)
    m = mapg.size
    start = np.clip(world_to_cell_index(np.asarray(pose, np.float64)[:2], mapg), 0, m - 1)
    goal = np.clip(np.asarray(goal, np.int64), 0, m - 1)
    res = plan(obstacle, start, goal, inflation_cells(robot_radius, mapg.res))
    start_t = (int(start[0]), int(start[1]))
    if not res.found:
        return MapPlan(False, [], math.inf, start_t, res.goal, start_t,
                       cell_to_world(np.asarray(start_t), mapg), 0.0)
    stg, along = short_term_goal(res.path, step_m / mapg.res)
    return MapPlan(True, res.path, res.length_cells * mapg.res, start_t, res.goal, stg,
                   cell_to_world(np.asarray(stg), mapg), along * mapg.res)
