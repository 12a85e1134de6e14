"""The planning grid shared by the JAX distance-field planner, the host A*, the frontier agent and the robot runtime.

Graph: 8-connected cells; straight moves cost 1, diagonal moves sqrt(2) and are allowed only if both cells
they cut past are free (no corner cutting). Obstacles (explored > 0.5 and occupied > 0.5; unexplored counts as
free) are max-pooled by the integer `downsample` and inflated by a disk of `radius` cells: a cell is blocked if
its centre is within `radius` of an obstacle cell centre. Numpy only; `clear_around` and `path_nearness` also take
jax arrays.
"""

from __future__ import annotations

import math

import numpy as np

SQRT2 = math.sqrt(2.0)
# (di, dj, cost) of the 8 moves
MOVES = tuple((di, dj, SQRT2 if di and dj else 1.0) for di in (-1, 0, 1) for dj in (-1, 0, 1) if (di, dj) != (0, 0))


def disk_offsets(radius: float) -> np.ndarray:
    """int32[K, 2] offsets (di, dj) with di^2 + dj^2 <= radius^2 (always includes (0, 0))."""
    if radius < 0:
        raise ValueError(f"inflation radius must be >= 0 cells, got {radius}")
    r = int(math.floor(radius + 1e-9))
    d = np.arange(-r, r + 1)
    di, dj = np.meshgrid(d, d, indexing="ij")
    keep = di**2 + dj**2 <= radius**2 + 1e-9
    return np.stack([di[keep], dj[keep]], axis=-1).astype(np.int32)


def inflation_cells(radius_m: float, cell_m: float) -> int:
    """Obstacle inflation in whole planning cells, rounded up: an obstacle anywhere in a coarse cell may lie at
    its edge, so rounding down (to 0 cells at 0.2 m cells for a 0.12 m robot) would plan paths through walls."""
    return int(math.ceil(radius_m / cell_m - 1e-6))


def clear_around(free, start, radius: int):
    """free bool[H, W] with every cell within `radius` cells of `start` (i, j) set free. The robot stands there, so
    obstacles inflated over it are map errors or walls it touches; without this, a robot next to a wall (or under
    a phantom obstacle) is boxed in by the inflation and no goal is reachable. Works on numpy and jax arrays."""
    h, w = free.shape
    ii = np.arange(h)[:, None] - start[0]
    jj = np.arange(w)[None, :] - start[1]
    return free | (ii * ii + jj * jj <= radius * radius)


def inflate_np(obstacle: np.ndarray, radius: float) -> np.ndarray:
    """bool[H, W] obstacles dilated by a disk of `radius` cells."""
    obstacle = np.asarray(obstacle).astype(bool)
    h, w = obstacle.shape
    r = int(math.floor(radius + 1e-9))
    padded = np.pad(obstacle, r)
    out = np.zeros_like(obstacle)
    for di, dj in disk_offsets(radius):
        out |= padded[r + di : r + di + h, r + dj : r + dj + w]
    return out


def map_obstacles(global_map: np.ndarray) -> np.ndarray:
    """bool[M, M] obstacle cells of a map float[M, M, 2] (explored > 0.5 and occupied > 0.5)."""
    return (global_map[..., 1] > 0.5) & (global_map[..., 0] > 0.5)


def pool_obstacles(obstacle: np.ndarray, downsample: int) -> np.ndarray:
    """bool[P, P] (P = ceil(M / downsample)): a planning cell is an obstacle if any of its map cells is."""
    m, k = obstacle.shape[0], int(downsample)
    p = -(-m // k)
    padded = np.pad(obstacle, ((0, p * k - m), (0, p * k - m)))
    return padded.reshape(p, k, p, k).any(axis=(1, 3))


def planning_grid(global_map: np.ndarray, downsample: int, robot_radius: float, res: float) -> np.ndarray:
    """free bool[P, P] of the planning grid of a map float[M, M, 2] (before the robot's surroundings are freed)."""
    k = int(downsample)
    obstacle = pool_obstacles(map_obstacles(np.asarray(global_map)), k)
    return ~inflate_np(obstacle, inflation_cells(robot_radius, res * k))


def nearest_free_np(free: np.ndarray, cell) -> tuple[int, int]:
    """The free cell nearest (Euclidean) to `cell`, ties to the first in raster order; `cell` itself if it is
    free or if no cell is."""
    i, j = int(cell[0]), int(cell[1])
    if free[i, j] or not free.any():
        return i, j
    ii, jj = np.indices(free.shape)
    d2 = np.where(free, (ii - i) ** 2 + (jj - j) ** 2, np.iinfo(np.int64).max)
    k = int(np.argmin(d2))
    return k // free.shape[1], k % free.shape[1]


def path_nearness(dist_m, downsample: int, map_size: int, view_size: int, scale_m: float):
    """float[G, G] the Global Policy view's nearness channel (`GlobalPolicyConfig.in_channels` 5) from the
    robot's path lengths dist_m float[P, P] (metres, inf where unreachable) on the planning grid: max(0, 1 - d /
    scale_m) per planning cell, spread to its map cells and max-pooled to G x G (a view cell is as near as its
    nearest map cell). Works on numpy and jax arrays."""
    k, m = int(downsample), int(map_size)
    kg = m // view_size
    near = (1.0 - dist_m / scale_m).clip(0.0, 1.0)
    near = near.repeat(k, axis=0).repeat(k, axis=1)[:m, :m]
    return near.reshape(view_size, kg, view_size, kg).max(axis=(1, 3))
