"""Host A* to the long-term goal and the short-term goal along the path (NumPy + heapq, no jax).

The planning grid is the one of the JAX planner (`tvenet_jax.planning.distance_field.plan_step`):
obstacles (explored > 0.5 and occupied > 0.5; unexplored counts as free) max-pooled by the integer
`downsample`, inflated by the robot radius rounded up to whole planning cells (`inflation_cells`), the robot's
cell always free, a blocked goal moved to the nearest free cell; 8-connected moves with octile costs and no
corner cutting (`tvenet_jax.planning.grid`).
The short-term goal is the farthest path cell at most `step_m` along the path.
"""

from __future__ import annotations

import dataclasses
import heapq
import math

import cv2
import numpy as np

from tvenet_jax.planning.grid import MOVES, SQRT2, clear_around, inflate_np, inflation_cells, nearest_free_np


@dataclasses.dataclass
class PlanResult:
    """stg_xy float64[2]: short-term goal (map frame, centre of its planning cell); stg_cell, goal_cell,
    start_cell: cells of the planning grid; found: the goal is reachable; length_m: path length (inf if not
    found); stg_dist_m: path length to the short-term goal; path: planning cells from start to goal."""

    stg_xy: np.ndarray
    stg_cell: tuple[int, int]
    goal_cell: tuple[int, int]
    start_cell: tuple[int, int]
    found: bool
    length_m: float
    stg_dist_m: float
    path: list[tuple[int, int]]


def astar(
    free: np.ndarray, start: tuple[int, int], goal: tuple[int, int]
) -> tuple[list[tuple[int, int]], float]:
    """Shortest 8-connected path on free bool[H, W] (no corner cutting); ([], inf) if there is none."""
    h, w = free.shape
    ok = free.ravel().tolist()
    s, g = start[0] * w + start[1], goal[0] * w + goal[1]
    if not (ok[s] and ok[g]):
        return [], math.inf
    gi, gj = goal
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
                a, b = abs(vi - gi), abs(vj - gj)
                heapq.heappush(frontier, (cv + max(a, b) + (SQRT2 - 1.0) * min(a, b), cv, v))
    if not math.isfinite(cost[g]):
        return [], math.inf
    path = [g]
    while path[-1] != s:
        path.append(came[path[-1]])
    return [divmod(c, w) for c in reversed(path)], cost[g]


def planning_grid(global_map: np.ndarray, downsample: int, robot_radius: float, res: float) -> np.ndarray:
    """free bool[Md, Md] of the planning grid (before the robot's surroundings are freed)."""
    m = global_map.shape[0]
    k = int(downsample)
    md = -(-m // k)
    obstacle = (global_map[..., 1] > 0.5) & (global_map[..., 0] > 0.5)
    obstacle = np.pad(obstacle, ((0, md * k - m), (0, md * k - m)))
    obstacle = obstacle.reshape(md, k, md, k).any(axis=(1, 3))
    return ~inflate_np(obstacle, inflation_cells(robot_radius, res * k))


def plan_short_term_goal(
    global_map: np.ndarray,
    pose: np.ndarray,
    goal_cell,
    res: float,
    robot_radius: float,
    step_m: float,
    downsample: int = 1,
) -> PlanResult:
    """Plan on global_map float[M, M, 2] from the map-frame pose (x, y, yaw) to map cell goal_cell (i, j)."""
    m = global_map.shape[0]
    if global_map.ndim != 3 or global_map.shape != (m, m, 2):
        raise ValueError(f"global_map must be float[M, M, 2], got shape {global_map.shape}")
    k = int(downsample)
    if k < 1 or k != downsample:
        raise ValueError(f"downsample must be a positive int, got {downsample!r}")
    cell_m = res * k
    free = planning_grid(global_map, k, robot_radius, res)
    half = m * res / 2.0
    xy = np.asarray(pose, np.float64)[:2]
    start_full = np.clip(np.floor([(xy[1] + half) / res, (xy[0] + half) / res]), 0, m - 1).astype(np.int64)
    start = (int(start_full[0] // k), int(start_full[1] // k))
    free = clear_around(free, start, inflation_cells(robot_radius, cell_m))
    goal = nearest_free_np(free, np.clip(np.asarray(goal_cell, np.int64), 0, m - 1) // k)
    # Without corner cutting, every diagonal move has a 4-connected detour, so A* reaches exactly the cells of
    # the start's 4-connected component: an unreachable goal is found in C instead of a full flood in Python.
    _, comp = cv2.connectedComponents(free.astype(np.uint8), connectivity=4)
    reachable = free[goal] and comp[start] == comp[goal]
    path, length = astar(free, start, goal) if reachable else ([], math.inf)
    if not path:
        stg, along = start, 0.0
    else:
        steps = np.abs(np.diff(np.asarray(path), axis=0)).sum(axis=1) if len(path) > 1 else np.zeros(0)
        cum = np.concatenate([[0.0], np.cumsum(np.where(steps == 2, SQRT2, 1.0))])
        n = int(np.searchsorted(cum, step_m / cell_m + 1e-6, side="right")) - 1
        stg, along = path[n], float(cum[n])
    stg_xy = np.array([-half + (stg[1] + 0.5) * cell_m, -half + (stg[0] + 0.5) * cell_m])
    return PlanResult(
        stg_xy=stg_xy,
        stg_cell=(int(stg[0]), int(stg[1])),
        goal_cell=(int(goal[0]), int(goal[1])),
        start_cell=start,
        found=bool(path),
        length_m=length * cell_m,
        stg_dist_m=along * cell_m,
        path=path,
    )
