"""The host A* (numpy + heapq, one map): the robot runtime's planner and the tests' reference for the JAX
distance-field planner (`tvenet_jax.planning.distance_field.plan_step`), on the grid of `core.grid`.

`plan_on_map` is the agent's planning step: the planning grid of the global map (obstacles max-pooled by
`downsample`, inflated by the robot radius rounded up to whole planning cells), the cells within that radius of
the robot freed, a blocked goal moved to the nearest free cell, A* (8-connected, octile costs, no corner
cutting), and the short-term goal: the farthest path cell at most `step_m` along the path.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

from tvenet_jax.core.frames import MapGeometry, world_to_cell_index
from tvenet_jax.core.grid import (
    MOVES,
    SQRT2,
    clear_around,
    inflate_np,
    inflation_cells,
    nearest_free_np,
    planning_grid,
)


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


def connected(free: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> bool:
    """Whether `goal` lies in the 4-connected component of `start` on free bool[H, W]. Without corner cutting every
    diagonal move has a 4-connected detour, so these are exactly the cells A* reaches: an unreachable goal is found
    by a vectorised flood instead of a full A* search in Python."""
    if not (free[start] and free[goal]):
        return False
    seen = np.zeros_like(free, dtype=bool)
    seen[start] = True
    while not seen[goal]:
        grown = seen.copy()
        grown[1:] |= seen[:-1]
        grown[:-1] |= seen[1:]
        grown[:, 1:] |= seen[:, :-1]
        grown[:, :-1] |= seen[:, 1:]
        grown &= free
        if np.array_equal(grown, seen):
            return False
        seen = grown
    return True


def _search(free: np.ndarray, s: int, g: int | None) -> tuple[list[float], list[int]]:
    """Best-first search over `astar`'s graph from flat cell `s` on free bool[H, W]: A* (octile heuristic) to
    flat cell `g`, stopping there, or Dijkstra over every reachable cell with `g` None. Returns (cost, came)
    per flat cell (inf / -1 where not reached)."""
    h, w = free.shape
    ok = free.ravel().tolist()
    gi, gj = divmod(g, w) if g is not None else (0, 0)
    cost = [math.inf] * (h * w)
    came = [-1] * (h * w)
    done = bytearray(h * w)
    cost[s] = 0.0
    frontier = [(0.0, 0.0, s)]
    while frontier:
        _, cu, u = heapq.heappop(frontier)
        if done[u]:
            continue
        if u == g:
            break
        done[u] = 1
        ui, uj = divmod(u, w)
        for di, dj, step in MOVES:
            vi, vj = ui + di, uj + dj
            if not (0 <= vi < h and 0 <= vj < w):
                continue
            v = vi * w + vj
            if done[v] or not ok[v] or (di and dj and not (ok[ui * w + vj] and ok[vi * w + uj])):
                continue
            cv = cu + step
            if cv < cost[v]:
                cost[v], came[v] = cv, u
                if g is None:
                    heapq.heappush(frontier, (cv, cv, v))
                else:
                    a, b = abs(vi - gi), abs(vj - gj)
                    heapq.heappush(frontier, (cv + max(a, b) + (SQRT2 - 1.0) * min(a, b), cv, v))
    return cost, came


def astar(free: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> tuple[list[tuple[int, int]], float]:
    """Shortest 8-connected path on free bool[H, W] (octile costs, no corner cutting) from `start` to `goal`; ([], inf)
    if there is none."""
    free = np.asarray(free, bool)
    w = free.shape[1]
    if not connected(free, start, goal):
        return [], math.inf
    s, g = start[0] * w + start[1], goal[0] * w + goal[1]
    cost, came = _search(free, s, g)
    if not math.isfinite(cost[g]):
        return [], math.inf
    path = [g]
    while path[-1] != s:
        path.append(came[path[-1]])
    return [divmod(c, w) for c in reversed(path)], cost[g]


def distance_field(free: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """float64[H, W] path length (cells) from `start` to every cell of free bool[H, W] over `astar`'s graph
    (Dijkstra); inf at obstacles and unreachable cells, everywhere if `start` is not free. The host twin of
    `planning.distance_field.geodesic_distance` (a distance field is symmetric)."""
    free = np.asarray(free, bool)
    h, w = free.shape
    si, sj = _check_cell("start", start, free.shape)
    if not free[si, sj]:
        return np.full((h, w), math.inf)
    return np.asarray(_search(free, si * w + sj, None)[0]).reshape(h, w)


def planning_free_np(global_map, pose, mapg: MapGeometry, robot_radius: float, downsample: int = 1):
    """`plan_on_map`'s planning grid: (free bool[P, P], the robot's cell (i, j), planning cell side in metres), as
    `planning.distance_field.planning_free_cells`; checks the map's shape and `downsample`."""
    gm = np.asarray(global_map)
    m = mapg.size
    if gm.shape != (m, m, 2):
        raise ValueError(f"global_map must be float[M, M, 2] with M={m}, got shape {gm.shape}")
    k = int(downsample)
    if k < 1 or k != downsample:
        raise ValueError(f"downsample must be a positive int, got {downsample!r}")
    cell_m = mapg.res * k
    start_full = np.clip(world_to_cell_index(np.asarray(pose, np.float64)[:2], mapg), 0, m - 1)
    start = (int(start_full[0]) // k, int(start_full[1]) // k)
    free = clear_around(planning_grid(gm, k, robot_radius, mapg.res), start, inflation_cells(robot_radius, cell_m))
    return free, start, cell_m


def robot_distance_m(global_map, pose, mapg: MapGeometry, robot_radius: float, downsample: int = 1) -> np.ndarray:
    """float64[P, P] path length (metres) from the robot to every planning cell of a global map float[M, M, 2], on
    `plan_on_map`'s grid (P = ceil(M / downsample)); inf where unreachable."""
    free, start, cell_m = planning_free_np(global_map, pose, mapg, robot_radius, downsample)
    return distance_field(free, start) * cell_m


def plan(occupancy, start, goal, inflate_cells: float = 0.0) -> AStarResult:
    """Shortest path on occupancy float/bool[H, W] (True or > 0.5 = obstacle), obstacles inflated by a disk of
    `inflate_cells`. The cells within that radius of the start are always allowed (`grid.clear_around`); a goal
    inside an obstacle is moved to the nearest free cell."""
    occ = np.asarray(occupancy)
    if occ.ndim != 2:
        raise ValueError(f"occupancy must be a 2-D grid [H, W], got shape {occ.shape}")
    start = _check_cell("start", start, occ.shape)
    goal = _check_cell("goal", goal, occ.shape)
    free = clear_around(~inflate_np(occ > 0.5, inflate_cells), start, int(math.floor(inflate_cells + 1e-9)))
    goal = nearest_free_np(free, goal)
    path, length = astar(free, start, goal)
    return AStarResult(path, length, bool(path), goal)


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
    k = int(np.searchsorted(cum, dist_cells + 1e-6, side="right")) - 1
    return tuple(int(c) for c in path[k]), float(cum[k])


@dataclass
class MapPlan:
    """Result of `plan_on_map`. Cells are of the planning grid (map cells // downsample); stg_xy float64[2]: the
    short-term goal (world / map frame of `mapg`, centre of its planning cell); found: the goal is reachable;
    length_m: path length (inf if not found); stg_dist_m: path length to the short-term goal; path: planning
    cells from start to goal."""

    found: bool
    path: list[tuple[int, int]]
    length_m: float
    start_cell: tuple[int, int]
    goal_cell: tuple[int, int]
    stg_cell: tuple[int, int]
    stg_xy: np.ndarray
    stg_dist_m: float


def plan_on_map(
    global_map, pose, goal, mapg: MapGeometry, robot_radius: float, step_m: float, downsample: int = 1
) -> MapPlan:
    """Plan on a global map float[M, M, 2] from the robot's `pose` (x, y, yaw) to the map cell `goal` (i, j); start
    and goal are clipped into the map (see the module docstring for the grid)."""
    free, start, cell_m = planning_free_np(global_map, pose, mapg, robot_radius, downsample)
    m, k = mapg.size, int(downsample)
    goal = nearest_free_np(free, np.clip(np.asarray(goal, np.int64), 0, m - 1) // k)
    path, length = astar(free, start, goal)
    stg, along = short_term_goal(path, step_m / cell_m) if path else (start, 0.0)
    ox, oy = mapg.origin
    stg_xy = np.array([ox + (stg[1] + 0.5) * cell_m, oy + (stg[0] + 0.5) * cell_m])
    return MapPlan(
        found=bool(path),
        path=path,
        length_m=length * cell_m,
        start_cell=start,
        goal_cell=(int(goal[0]), int(goal[1])),
        stg_cell=(int(stg[0]), int(stg[1])),
        stg_xy=stg_xy,
        stg_dist_m=along * cell_m,
    )
