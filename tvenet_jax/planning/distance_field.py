"""JAX geodesic distance fields by wavefront relaxation: the jittable, vmappable training-path planner.

Same graph as the host A* (`tvenet_jax.core.astar` on `tvenet_jax.core.grid`), so converged distances equal A* path
lengths up to float32 rounding.
"""

from __future__ import annotations

import math

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from tvenet_jax.core.grid import MOVES, clear_around, disk_offsets, inflation_cells
from tvenet_jax.maps.frames import MapGeometry, world_to_cell_index


@flax.struct.dataclass
class PlanStep:
    """Output of `plan_step` for one env.

    stg_xy:      float32[2] short-term goal, world xy (centre of its planning cell).
    stg_cell:    int32[2] short-term goal cell in the (downsampled) planning grid.
    goal_cell:   int32[2] long-term goal cell used in the planning grid (moved off obstacles).
    goal_dist_m: float32[] geodesic distance from the robot's cell to the long-term goal (inf if unreachable).
    stg_dist_m:  float32[] geodesic distance from the robot's cell to the short-term goal.
    found:       bool[] the long-term goal is reachable.
    converged:   bool[] the wavefront converged within `num_iters`.
    field:       float32[P, P] geodesic distance (planning cells) of every planning cell to the goal (inf where
                 unreachable); `distance_at` reads it at any point (progress rewards).
    """

    stg_xy: jnp.ndarray
    stg_cell: jnp.ndarray
    goal_cell: jnp.ndarray
    goal_dist_m: jnp.ndarray
    stg_dist_m: jnp.ndarray
    found: jnp.ndarray
    converged: jnp.ndarray
    field: jnp.ndarray


def distance_at(field, xy, origin, cell_m: float):
    """Geodesic distance (metres) from world point xy float[2] to the goal of `field` float32[P, P] (planning
    cells of side cell_m, grid origin `origin`): the best of the 3 x 3 planning cells around xy, each reached by a
    straight line from xy. Continuous in xy (a 0.25 m step changes it smoothly), inf if none is reachable."""
    p = field.shape[0]
    ox, oy = origin
    ij = jnp.floor(jnp.stack([(xy[1] - oy) / cell_m, (xy[0] - ox) / cell_m])).astype(jnp.int32)
    off = jnp.array([(di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1)], jnp.int32)
    cells = ij[None] + off
    ok = jnp.all((cells >= 0) & (cells < p), axis=-1)
    cells = jnp.clip(cells, 0, p - 1)
    centres = jnp.stack([ox + (cells[:, 1] + 0.5) * cell_m, oy + (cells[:, 0] + 0.5) * cell_m], axis=-1)
    via = field[cells[:, 0], cells[:, 1]] * cell_m + jnp.linalg.norm(centres - xy[None], axis=-1)
    return jnp.min(jnp.where(ok, via, jnp.inf))


def inflate(obstacle, radius: float):
    """bool[H, W] obstacles dilated by a disk of `radius` cells (static), as `core.grid.inflate_np`."""
    offs = disk_offsets(radius)
    r = int(np.abs(offs).max()) if offs.size else 0
    if r == 0:
        return obstacle.astype(bool)
    k = 2 * r + 1
    kernel = np.zeros((k, k, 1, 1), np.float32)
    kernel[offs[:, 0] + r, offs[:, 1] + r] = 1.0
    x = obstacle.astype(jnp.float32)[None, :, :, None]
    y = jax.lax.conv_general_dilated(
        x, jnp.asarray(kernel), (1, 1), "SAME", dimension_numbers=("NHWC", "HWIO", "NHWC")
    )
    return y[0, :, :, 0] > 0.5


def nearest_free(free, cell):
    """int32[2]: the free cell nearest to `cell` (ties: first in raster order); `cell` itself if free or if
    no cell is free (as `core.grid.nearest_free_np`)."""
    h, w = free.shape
    ii, jj = jnp.meshgrid(jnp.arange(h), jnp.arange(w), indexing="ij")
    d2 = jnp.where(free, (ii - cell[0]) ** 2 + (jj - cell[1]) ** 2, jnp.iinfo(jnp.int32).max)
    k = jnp.argmin(d2.reshape(-1))
    alt = jnp.stack([k // w, k % w]).astype(jnp.int32)
    keep = free[cell[0], cell[1]] | ~jnp.any(free)
    return jnp.where(keep, cell.astype(jnp.int32), alt)


def _move_masks(free):
    """bool[8, H, W]: move k from each cell to its neighbour is allowed (in bounds, neighbour free, no corner
    cutting)."""
    h, w = free.shape
    pf = jnp.pad(free, 1, constant_values=False)
    masks = []
    for di, dj, _ in MOVES:
        ok = pf[1 + di : 1 + di + h, 1 + dj : 1 + dj + w]
        if di and dj:
            ok = ok & pf[1 + di : 1 + di + h, 1 : 1 + w] & pf[1 : 1 + h, 1 + dj : 1 + dj + w]
        masks.append(ok & free)
    return jnp.stack(masks)


SWEEPS_PER_CHECK = 8  # relaxation sweeps between convergence checks (`_wavefront`)


def _wavefront(free, dist0, num_iters: int):
    """Relax dist0 float32[H, W] (0 at sources, inf elsewhere) to convergence or `num_iters` sweeps.
    Returns (dist, converged).

    Convergence is checked after every SWEEPS_PER_CHECK sweeps (the inner ones a fixed-count loop), on the last
    one: under vmap each check also selects every env's field, and on a GPU it reads the predicate back to the
    host; a paper-sized field takes ~120 sweeps. A sweep of a converged field changes nothing, so the extra
    sweeps leave the result bit for bit as a check after every sweep would; the last `num_iters %
    SWEEPS_PER_CHECK` sweeps are checked one by one, so the cap and the flag mean what they did.
    """
    h, w = free.shape
    masks = _move_masks(free)
    costs = [c for _, _, c in MOVES]

    def relax(d):
        pd = jnp.pad(d, 1, constant_values=jnp.inf)
        best = d
        for k, (di, dj, _) in enumerate(MOVES):
            nb = pd[1 + di : 1 + di + h, 1 + dj : 1 + dj + w] + costs[k]
            best = jnp.minimum(best, jnp.where(masks[k], nb, jnp.inf))
        return best

    def sweeps(d, n: int):
        d = jax.lax.fori_loop(0, n - 1, lambda _, x: relax(x), d) if n > 1 else d
        nd = relax(d)
        return nd, jnp.any(nd < d)

    def loop(state, n: int, limit: int):
        def cond(st):
            _, changed, it = st
            return changed & (it < limit)

        def body(st):
            d, _, it = st
            return (*sweeps(d, n), it + 1)

        return jax.lax.while_loop(cond, body, state)

    k, num_iters = SWEEPS_PER_CHECK, max(int(num_iters), 0)  # a negative cap: no sweep, as before
    state = (jnp.where(free, dist0, jnp.inf), jnp.array(True), jnp.array(0, jnp.int32))
    if num_iters >= k:
        state = loop(state, k, num_iters // k)
    if num_iters % k:
        state = loop(state[:2] + (jnp.array(0, jnp.int32),), 1, num_iters % k)
    d, changed, _ = state
    return d, ~changed


def geodesic_distance(free, goal, num_iters: int):
    """float32[H, W] octile geodesic distance (cells) to `goal` (i, j) over free bool[H, W]; inf at obstacles
    and unreachable cells (everywhere if the goal is not free). Stops early once converged."""
    h, w = free.shape
    free = free.astype(bool)
    src = jnp.zeros((h, w), bool).at[goal[0], goal[1]].set(True)
    return _wavefront(free, jnp.where(src, 0.0, jnp.inf).astype(jnp.float32), num_iters)[0]


def short_term_goal(dist, start, radius_cells: float):
    """Short-term goal on a distance field float32[H, W] (cells) from `start` (i, j).

    Among the cells within `radius_cells` *geodesic* distance of start (a local wavefront over the finite
    cells of `dist` in the (2R+1)^2 window around start, R = ceil(radius_cells)), picks the one with the
    smallest `dist` (ties: closest to start): the most progress towards the goal for at most `radius_cells`
    of path. Plain window minima could pick cells behind a thin wall; the local wavefront rules those out.
    Returns (cell int32[2], path distance from start to it float32[], dist[start] = the path-length estimate
    float32[]). If start cannot reach the goal, returns (start, 0, inf).
    """
    r = max(int(math.ceil(radius_cells - 1e-9)), 1)
    k = 2 * r + 1
    start = start.astype(jnp.int32)
    win = jax.lax.dynamic_slice(jnp.pad(dist, r, constant_values=jnp.inf), (start[0], start[1]), (k, k))
    centre = jnp.zeros((k, k), bool).at[r, r].set(True)
    wfree = jnp.isfinite(win) | centre
    local, _ = _wavefront(wfree, jnp.where(centre, 0.0, jnp.inf).astype(jnp.float32), k * k)
    ball = local <= radius_cells + 1e-4
    cand = jnp.where(ball, win, jnp.inf)
    best = jnp.min(cand)
    off = jnp.arange(k) - r
    d2 = off[:, None] ** 2 + off[None, :] ** 2
    tie = ball & (cand <= best + 1e-4 + 1e-6 * jnp.abs(best))
    pick = jnp.argmin(jnp.where(tie, d2, k * k * 4).reshape(-1))
    here = win[r, r]
    reachable = jnp.isfinite(here)
    cell = start + jnp.stack([pick // k - r, pick % k - r]).astype(jnp.int32)
    cell = jnp.where(reachable, cell, start)
    along = jnp.where(reachable, local.reshape(-1)[pick], 0.0)
    return cell, along, here


def planning_free_cells(global_map, pose, mapg: MapGeometry, robot_radius: float, downsample: int = 1):
    """The planning grid of `plan_step`: (free bool[P, P], robot cell int32[2]), P = ceil(M / downsample). Obstacles
    (explored > 0.5 & occupied > 0.5) max-pooled by `downsample` and inflated by robot_radius; the robot's own
    inflation disk is always free."""
    k = int(downsample)
    if k < 1 or k != downsample:
        raise ValueError(f"downsample must be a positive int, got {downsample!r}")
    m = mapg.size
    if global_map.shape != (m, m, 2):
        raise ValueError(f"global_map must be float[M, M, 2] with M={m}, got shape {global_map.shape}")
    md = -(-m // k)
    obstacle = (global_map[..., 1] > 0.5) & (global_map[..., 0] > 0.5)
    obstacle = jnp.pad(obstacle, ((0, md * k - m), (0, md * k - m)))
    obstacle = obstacle.reshape(md, k, md, k).any(axis=(1, 3))
    infl = inflation_cells(robot_radius, mapg.res * k)
    free = ~inflate(obstacle, infl)
    pose = jnp.asarray(pose, jnp.float32)
    start = jnp.clip(world_to_cell_index(pose[:2], mapg), 0, m - 1) // k
    return clear_around(free, start, infl), start


def plan_step(
    global_map,
    pose,
    goal_cell,
    mapg: MapGeometry,
    robot_radius: float,
    step_m: float,
    downsample: int = 1,
    num_iters: int | None = None,
) -> PlanStep:
    """One planning step on global_map float[M, M, 2] (obstacle = explored > 0.5 & occupied > 0.5).

    The obstacle grid is max-pooled by the integer `downsample` factor k and inflated by robot_radius (rounded up
    to whole planning cells, `inflation_cells`); the cells within that radius of the robot are always free
    (`clear_around`) and a blocked goal moves to the nearest free cell. The geodesic field to the goal cell (i, j)
    of the full map (at most `num_iters` relaxation sweeps, default enough for exactness) then gives the
    short-term goal at most `step_m` of path away.
    """
    free, start = planning_free_cells(global_map, pose, mapg, robot_radius, downsample)
    k, m = int(downsample), mapg.size
    md = -(-m // k)
    cell_m = mapg.res * k
    goal = nearest_free(free, jnp.clip(jnp.asarray(goal_cell, jnp.int32), 0, m - 1) // k)
    iters = md * md if num_iters is None else int(num_iters)
    src = jnp.zeros((md, md), bool).at[goal[0], goal[1]].set(True)
    dist, converged = _wavefront(free, jnp.where(src, 0.0, jnp.inf).astype(jnp.float32), iters)
    stg, along, here = short_term_goal(dist, start, step_m / cell_m)
    ox, oy = mapg.origin
    stg_xy = jnp.stack([ox + (stg[1] + 0.5) * cell_m, oy + (stg[0] + 0.5) * cell_m]).astype(jnp.float32)
    return PlanStep(
        stg_xy=stg_xy, stg_cell=stg, goal_cell=goal, goal_dist_m=here * cell_m, stg_dist_m=along * cell_m,
        found=jnp.isfinite(here), converged=converged, field=dist,
    )
