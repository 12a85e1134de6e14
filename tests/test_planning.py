import functools
import math

import jax
import jax.numpy as jnp
import networkx as nx
import numpy as np
import pytest

from tvenet_jax.core.astar import path_lengths, plan, plan_on_map, short_term_goal
from tvenet_jax.core.grid import disk_offsets, inflate_np
from tvenet_jax.maps.frames import MapGeometry, cell_to_world
from tvenet_jax.planning import distance_field as df

SQ2 = math.sqrt(2.0)


def _nx_graph(free):
    """Reference graph: 8-connected, octile weights, diagonal only if both side cells are free."""
    g = nx.Graph()
    h, w = free.shape
    for i, j in np.argwhere(free):
        g.add_node((i, j))
        for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1)):
            a, b = i + di, j + dj
            if not (0 <= a < h and 0 <= b < w) or not free[a, b]:
                continue
            if di and dj and not (free[i + di, j] and free[i, j + dj]):
                continue
            g.add_edge((i, j), (a, b), weight=SQ2 if di and dj else 1.0)
    return g


def _check_path(path, free):
    for (a, b), (c, d) in zip(path[:-1], path[1:], strict=True):
        assert max(abs(a - c), abs(b - d)) == 1
        assert free[c, d]
        if a != c and b != d:
            assert free[a, d] and free[c, b]  # no corner cutting


# ------------------------------------------------------------------------------------------ A* known


def test_straight_corridor():
    occ = np.ones((5, 20), bool)
    occ[2, :] = False
    r = plan(occ, (2, 1), (2, 18))
    assert r.found and r.length_cells == pytest.approx(17.0)
    assert r.path == [(2, j) for j in range(1, 19)]


def test_l_shape_no_corner_cutting():
    occ = np.ones((10, 10), bool)
    occ[1, 1:9] = False
    occ[1:9, 8] = False
    r = plan(occ, (1, 1), (8, 8))
    assert r.found and r.length_cells == pytest.approx(14.0)  # the diagonal at the corner would cut (2, 7)
    assert (1, 8) in r.path
    _check_path(r.path, ~occ)


def test_open_grid_octile():
    r = plan(np.zeros((10, 10)), (0, 0), (9, 5))
    assert r.length_cells == pytest.approx(4 + 5 * SQ2)
    assert r.path[0] == (0, 0) and r.path[-1] == (9, 5)
    assert path_lengths(r.path)[-1] == pytest.approx(r.length_cells)
    assert plan(np.zeros((3, 3)), (1, 1), (1, 1)).path == [(1, 1)]


def test_blocked_returns_not_found():
    occ = np.zeros((8, 8), bool)
    occ[:, 4] = True
    r = plan(occ, (3, 1), (3, 6))
    assert not r.found and r.path == [] and math.isinf(r.length_cells)


def test_inflation_start_and_goal_rules():
    assert len(disk_offsets(1.0)) == 5 and len(disk_offsets(1.5)) == 9 and len(disk_offsets(2.0)) == 13
    occ = np.zeros((11, 11), bool)
    occ[5, 5] = True
    infl = inflate_np(occ, 1.0)
    assert infl.sum() == 5 and infl[4, 5] and infl[5, 6] and not infl[4, 4]
    r = plan(occ, (5, 0), (5, 10), inflate_cells=1.0)
    ref = nx.dijkstra_path_length(_nx_graph(~infl), (5, 0), (5, 10))
    assert r.found and r.length_cells == pytest.approx(ref) and ref > 10
    # start inside an (inflated) obstacle is allowed
    r = plan(occ, (5, 4), (5, 0), inflate_cells=1.0)
    assert r.found and r.length_cells == pytest.approx(4.0)
    # a goal inside an obstacle moves to the nearest free cell (ties: first in raster order)
    occ = np.zeros((9, 9), bool)
    occ[3:6, 3:6] = True
    r = plan(occ, (0, 0), (4, 4))
    assert r.goal == (2, 4) and r.found
    with pytest.raises(ValueError, match="start"):
        plan(occ, (9, 0), (1, 1))


def test_short_term_goal_along_path():
    path = [(0, j) for j in range(10)]
    assert short_term_goal(path, 3.0) == ((0, 3), 3.0)
    assert short_term_goal(path, 30.0) == ((0, 9), 9.0)
    diag = [(k, k) for k in range(4)]
    cell, along = short_term_goal(diag, 3.0)
    assert cell == (2, 2) and along == pytest.approx(2 * SQ2)
    with pytest.raises(ValueError):
        short_term_goal([], 1.0)


# ---------------------------------------------------------------------------------- random grids


def _random_cases(n=20, shape=(24, 32), seed=0):
    rng = np.random.default_rng(seed)
    cases = []
    for k in range(n):
        density = 0.05 + 0.4 * k / (n - 1)
        occ = rng.uniform(size=shape) < density
        free_cells = np.argwhere(~occ)
        s, g = free_cells[rng.choice(len(free_cells), 2, replace=False)]
        cases.append((occ, tuple(s), tuple(g)))
    return cases


_geo = jax.jit(jax.vmap(df.geodesic_distance, in_axes=(0, 0, None)), static_argnums=2)


def test_astar_and_wavefront_match_networkx_on_random_grids():
    cases = _random_cases()
    free = np.stack([~c[0] for c in cases])
    goals = np.array([c[2] for c in cases], np.int32)
    fields = np.asarray(_geo(jnp.asarray(free), jnp.asarray(goals), 24 * 32))
    n_found = 0
    for (occ, s, g), field in zip(cases, fields, strict=True):
        graph = _nx_graph(~occ)
        ref = nx.single_source_dijkstra_path_length(graph, g)
        r = plan(occ, s, g)
        if s in ref:
            n_found += 1
            assert r.found and r.length_cells == pytest.approx(ref[s], abs=1e-9)
            _check_path(r.path, ~occ)
            assert path_lengths(r.path)[-1] == pytest.approx(ref[s])
        else:
            assert not r.found
        expect = np.full(occ.shape, np.inf)
        for (i, j), d in ref.items():
            expect[i, j] = d
        np.testing.assert_allclose(field, expect, rtol=1e-5)
    assert 5 <= n_found < 20  # both reachable and unreachable goals were exercised


def _plan_step_batch(mapg, radius, step, downsample):
    fn = functools.partial(df.plan_step, mapg=mapg, robot_radius=radius, step_m=step, downsample=downsample)
    return jax.jit(jax.vmap(fn))


def test_plan_step_matches_plan_on_map():
    mapg = MapGeometry(32, 0.05, (-1.0, -0.5))
    rng = np.random.default_rng(3)
    maps, poses, goals, cases = [], [], [], []
    for k in range(8):
        occ = rng.uniform(size=(32, 32)) < 0.01 + 0.01 * k
        explored = rng.uniform(size=(32, 32)) < 0.8  # unexplored obstacles count as free
        gm = np.stack([occ.astype(np.float32), explored.astype(np.float32)], -1)
        s, g = rng.integers(0, 32, size=(2, 2))
        maps.append(gm)
        poses.append(np.append(cell_to_world(s, mapg), 0.3))
        goals.append(g)
        cases.append((gm, s, g))
    out = _plan_step_batch(mapg, 0.05, 0.4, 1)(
        jnp.asarray(np.stack(maps)), jnp.asarray(np.stack(poses), jnp.float32), jnp.asarray(np.stack(goals))
    )
    n_found = 0
    for k, (gm, s, g) in enumerate(cases):
        ref = plan_on_map(gm, poses[k], g, mapg, robot_radius=0.05, step_m=0.4)
        assert bool(out.found[k]) == ref.found
        assert tuple(np.asarray(out.goal_cell[k])) == ref.goal_cell
        if not ref.found:
            assert np.isinf(float(out.goal_dist_m[k]))
            continue
        n_found += 1
        assert float(out.goal_dist_m[k]) == pytest.approx(ref.length_m, rel=1e-5)
        # the short-term goal is at most 0.4 m (8 cells) of path away and makes at least the progress of A*'s
        # short-term goal (the farthest cell of A*'s path within 8 cells along it)
        assert float(out.stg_dist_m[k]) <= 0.4 + 1e-5
        stg = tuple(int(c) for c in np.asarray(out.stg_cell[k]))
        grid = inflate_np((gm[..., 1] > 0.5) & (gm[..., 0] > 0.5), 1.0)
        grid[tuple(s)] = False  # the planners' graph: the robot's cell is free
        rest_m = plan(grid, stg, ref.goal_cell).length_cells * 0.05
        assert ref.length_m - rest_m >= ref.stg_dist_m - 1e-5
        assert ref.length_m - rest_m <= float(out.stg_dist_m[k]) + 1e-5  # triangle inequality
        np.testing.assert_allclose(np.asarray(out.stg_xy[k]), cell_to_world(np.array(stg), mapg), atol=1e-5)
    assert n_found >= 4


def test_plan_step_downsampled_equals_astar_on_pooled_grid():
    mapg = MapGeometry(30, 0.05, (0.0, 0.0))
    occ = np.zeros((30, 30), bool)
    occ[10, 0:22] = True  # a wall with a gap on the right
    occ[20, 8:30] = True
    gm = np.stack([occ, np.ones_like(occ)], -1).astype(np.float32)
    start, goal = np.array([2, 2]), np.array([28, 28])
    out = _plan_step_batch(mapg, 0.0, 0.5, 2)(
        jnp.asarray(gm[None]), jnp.asarray(np.append(cell_to_world(start, mapg), 0.0)[None], jnp.float32),
        jnp.asarray(goal[None]),
    )
    pooled = occ.reshape(15, 2, 15, 2).any(axis=(1, 3))
    ref = plan(pooled, tuple(start // 2), tuple(goal // 2))
    assert bool(out.found[0]) and float(out.goal_dist_m[0]) == pytest.approx(ref.length_cells * 0.1, rel=1e-5)
    np.testing.assert_array_equal(np.asarray(out.goal_cell[0]), goal // 2)
    assert ref.length_cells > 14 * SQ2  # the walls force a detour


def test_distance_field_short_term_goal_and_convergence_flag():
    free = np.ones((20, 20), bool)
    free[8, 2:20] = False
    dist = df.geodesic_distance(jnp.asarray(free), jnp.array([15, 15]), 400)
    cell, along, here = jax.jit(df.short_term_goal, static_argnums=2)(dist, jnp.array([5, 15]), 5.0)
    d = np.asarray(dist)
    assert float(here) == pytest.approx(d[5, 15])
    assert float(along) == pytest.approx(5.0)
    assert d[tuple(np.asarray(cell))] == pytest.approx(d[5, 15] - 5.0, abs=1e-4)  # on a shortest path
    # the radius window crosses the wall, and cells behind it are geodesically close to the goal, but they are
    # far from the start along any path: not picked
    assert np.asarray(cell)[0] < 8
    # too few iterations: not converged, and the start looks unreachable
    fn = jax.jit(functools.partial(df.plan_step, mapg=MapGeometry(20, 0.05), robot_radius=0.0, step_m=0.25,
                                   num_iters=3))
    gm = jnp.stack([jnp.asarray(~free, jnp.float32), jnp.ones((20, 20))], -1)
    out = fn(gm, jnp.asarray(np.append(cell_to_world(np.array([2, 15]), MapGeometry(20, 0.05)), 0.0)),
             jnp.array([15, 15]))
    assert not bool(out.converged) and not bool(out.found)
    np.testing.assert_array_equal(np.asarray(out.stg_cell), [2, 15])


def test_inflate_jax_matches_numpy():
    rng = np.random.default_rng(5)
    occ = rng.uniform(size=(17, 23)) < 0.05
    for r in (0.0, 1.0, 1.5, 2.3):
        np.testing.assert_array_equal(np.asarray(df.inflate(jnp.asarray(occ), r)), inflate_np(occ, r))


def _wavefront_one_check_per_sweep(free, goal, num_iters):
    """Reference for `df._wavefront`: numpy float32 sweeps, convergence checked after every one."""
    from tvenet_jax.core.grid import MOVES

    h, w = free.shape
    masks = np.asarray(df._move_masks(jnp.asarray(free)))
    d = np.full((h, w), np.inf, np.float32)
    if free[goal]:
        d[goal] = 0.0
    changed, it = True, 0
    while changed and it < num_iters:
        pd = np.pad(d, 1, constant_values=np.inf)
        nd = d.copy()
        for k, (di, dj, c) in enumerate(MOVES):
            nb = pd[1 + di : 1 + di + h, 1 + dj : 1 + dj + w] + np.float32(c)
            nd = np.minimum(nd, np.where(masks[k], nb, np.inf)).astype(np.float32)
        changed, d, it = bool((nd < d).any()), nd, it + 1
    return d, not changed


@pytest.mark.parametrize("num_iters", [-3, 0, 1, 5, 8, 13, 16, 17, 24 * 32])
def test_wavefront_checks_every_few_sweeps_but_gives_the_plain_loops_field(num_iters):
    """Checking convergence every SWEEPS_PER_CHECK sweeps changes neither the field (bit for bit), nor the cap,
    nor the converged flag: capped runs (1–17 sweeps) and converged ones."""
    assert df.SWEEPS_PER_CHECK > 1
    def field(f, g):
        src = jnp.zeros(f.shape, bool).at[g[0], g[1]].set(True)
        return df._wavefront(f, jnp.where(src, 0.0, jnp.inf).astype(jnp.float32), num_iters)

    fn = jax.jit(jax.vmap(field))
    cases = _random_cases()[:12]
    free = np.stack([~c[0] for c in cases])
    goals = np.array([c[2] for c in cases], np.int32)
    fields, converged = jax.device_get(fn(jnp.asarray(free), jnp.asarray(goals)))
    flags = []
    for f, g, field, conv in zip(free, goals, fields, converged, strict=True):
        ref, ref_conv = _wavefront_one_check_per_sweep(f, tuple(g), num_iters)
        np.testing.assert_array_equal(field, ref)
        assert bool(conv) == ref_conv
        flags.append(ref_conv)
    if num_iters <= 5:  # the random grids need more sweeps than that: the cap must be what stopped them
        if num_iters <= 0:
            np.testing.assert_array_equal(fields, np.where(free & (np.arange(24)[:, None] == goals[:, :1, None])
                                                           & (np.arange(32) == goals[:, 1:, None]), 0.0, np.inf))
        assert not any(flags)
    if num_iters == 24 * 32:
        assert all(flags)
