import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tvenet_jax.maps.frames import EgoGeometry, MapGeometry, compose
from tvenet_jax.maps.registration import ego_to_allocentric_window, register, warp_ego_by_delta

V, RES, M = 8, 0.05, 40
EGO = EgoGeometry(V, RES)
MAPG = MapGeometry(M, RES, (0.0, 0.0))


@functools.cache
def _reg(mode="max"):
    return jax.jit(functools.partial(register, mapg=MAPG, ego=EGO, mode=mode))


_warp = jax.jit(functools.partial(warp_ego_by_delta, ego=EGO))


def _corner_pose(a, b, yaw):
    """Robot at the corner of map cells (a columns, b rows from the origin): ego cells align with cells."""
    return jnp.array([a * RES, b * RES, yaw], jnp.float32)


def _marked(i, j, value=1.0):
    e = np.zeros((V, V, 2), np.float32)
    e[i, j] = value
    return jnp.asarray(e)


def test_single_cell_yaw0():
    out = np.asarray(_reg()(jnp.zeros((M, M, 2)), _marked(2, 5), _corner_pose(20, 20, 0.0)))
    # yaw 0: ego (i, j) -> global (b + V/2 - j - 1, a + V - i - 1)
    expect = np.zeros((M, M), np.float32)
    expect[18, 25] = 1.0
    np.testing.assert_allclose(out[..., 0], expect, atol=1e-5)
    np.testing.assert_allclose(out[..., 1], expect, atol=1e-5)


def test_single_cell_yaw90_with_translation():
    out = np.asarray(_reg()(jnp.zeros((M, M, 2)), _marked(2, 5), _corner_pose(10, 25, math.pi / 2)))
    # yaw 90: body x -> world +y, body y (left) -> world -x: ego (i, j) -> (b + V - i - 1, a - V/2 + j)
    expect = np.zeros((M, M), np.float32)
    expect[30, 11] = 1.0
    np.testing.assert_allclose(out[..., 0], expect, atol=1e-5)


def test_subcell_pose_spreads_bilinearly():
    pose = _corner_pose(20, 20, 0.0).at[0].add(0.5 * RES)  # half a cell forward
    out = np.asarray(_reg()(jnp.zeros((M, M, 2)), _marked(2, 5), pose))
    np.testing.assert_allclose(out[18, 25:27, 0], [0.5, 0.5], atol=1e-5)
    assert abs(out[..., 0].sum() - 1.0) < 1e-5


def test_window_partly_outside_the_map():
    pattern = jnp.asarray(np.arange(1, V * V + 1, dtype=np.float32).reshape(V, V) / 100.0)
    ego = jnp.stack([pattern, jnp.ones((V, V))], -1)
    # yaw pi near the left border: ego (i, j) -> global (b - V/2 + j, a - V + i); rows i < V - a fall off
    a, b = 3, 20
    out = np.asarray(_reg()(jnp.zeros((M, M, 2)), ego, _corner_pose(a, b, math.pi)))
    expect = np.zeros((M, M), np.float32)
    for i in range(V - a, V):
        for j in range(V):
            expect[b - V // 2 + j, a - V + i] = pattern[i, j]
    np.testing.assert_allclose(out[..., 0], expect, atol=1e-5)
    # near the top-right corner, yaw 0: ego (i, j) -> (b + V/2 - j - 1, a + V - i - 1), clipped at M
    a, b = M - 3, M - 2
    out = np.asarray(_reg()(jnp.zeros((M, M, 2)), ego, _corner_pose(a, b, 0.0)))
    expect = np.zeros((M, M), np.float32)
    for i in range(V):
        for j in range(V):
            gi, gj = b + V // 2 - j - 1, a + V - i - 1
            if gi < M and gj < M:
                expect[gi, gj] = pattern[i, j]
    np.testing.assert_allclose(out[..., 0], expect, atol=1e-5)
    # robot far outside: map unchanged
    prior = jnp.full((M, M, 2), 0.3)
    out = _reg()(prior, ego, jnp.array([-5.0, -5.0, 0.0]))
    np.testing.assert_allclose(np.asarray(out), 0.3, atol=1e-6)


def test_max_vs_avg_aggregation():
    prior = np.zeros((M, M, 2), np.float32)
    prior[18, 25] = [0.8, 1.0]  # explored, occupied
    prior[18, 24] = [0.0, 0.0]  # unexplored
    prior[17, 25] = [0.6, 1.0]  # explored, but the new map does not observe it
    ego = np.zeros((V, V, 2), np.float32)
    ego[2, 5] = [0.0, 1.0]  # -> global (18, 25): observed free
    ego[2, 6] = [1.0, 1.0]  # -> global (17, 25): observed occupied
    ego[2, 4] = [0.2, 0.4]  # -> global (19, 25): explored 0.4 < 0.5, not an observation for 'avg'
    ego[3, 5] = [0.9, 1.0]  # -> global (18, 24): newly explored
    pose = _corner_pose(20, 20, 0.0)
    mx = np.asarray(_reg("max")(jnp.asarray(prior), jnp.asarray(ego), pose))
    av = np.asarray(_reg("avg")(jnp.asarray(prior), jnp.asarray(ego), pose))
    np.testing.assert_allclose(mx[18, 25], [0.8, 1.0], atol=1e-5)
    np.testing.assert_allclose(mx[17, 25], [1.0, 1.0], atol=1e-5)
    np.testing.assert_allclose(mx[19, 25], [0.2, 0.4], atol=1e-5)
    np.testing.assert_allclose(av[18, 25], [0.9 * 0.8 + 0.1 * 0.0, 1.0], atol=1e-5)
    np.testing.assert_allclose(av[17, 25], [0.9 * 0.6 + 0.1 * 1.0, 1.0], atol=1e-5)
    np.testing.assert_allclose(av[19, 25], [0.0, 0.4], atol=1e-5)  # occupancy untouched, explored = max
    np.testing.assert_allclose(av[18, 24], [0.9, 1.0], atol=1e-5)
    with pytest.raises(ValueError, match="mode"):
        register(jnp.asarray(prior), jnp.asarray(ego), pose, MAPG, EGO, mode="sum")


def test_window_cost_independent_of_map_size():
    big = MapGeometry(400, RES, (0.0, 0.0))
    fn = jax.jit(functools.partial(ego_to_allocentric_window, mapg=big, ego=EGO))
    win, (i0, j0) = fn(_marked(2, 5), jnp.array([10.0, 10.0, 0.3]))
    assert win.shape == (EGO.window, EGO.window, 2)
    assert 0 <= int(i0) <= 400 - EGO.window


def test_warp_by_forward_step_shifts_rows():
    prev = jnp.asarray(np.random.default_rng(0).uniform(size=(V, V, 2)).astype(np.float32))
    out = np.asarray(_warp(prev, jnp.array([RES, 0.0, 0.0])))
    np.testing.assert_allclose(out[1:], np.asarray(prev)[:-1], atol=1e-5)
    np.testing.assert_allclose(out[0], 0.0, atol=1e-6)


def _coverage(pose, ego_map):
    return np.asarray(_reg()(jnp.zeros((M, M, 2)), ego_map, pose))[..., 1]


@pytest.mark.parametrize(
    "delta", [(2 * RES, -RES, 0.0), (0.0, 0.0, math.pi / 2), (3 * RES, RES, -math.pi / 2)]
)
def test_warp_then_register_equals_register_exact(delta):
    """Cell-aligned motions: warping is exact, so both registrations agree exactly where both see."""
    prev = jnp.asarray(np.random.default_rng(1).uniform(size=(V, V, 2)).astype(np.float32))
    prev = prev.at[..., 1].set(1.0)
    p0 = _corner_pose(20, 20, 0.0)
    p1 = compose(p0, jnp.asarray(delta, jnp.float32))
    a = np.asarray(_reg()(jnp.zeros((M, M, 2)), prev, p0))
    b = np.asarray(_reg()(jnp.zeros((M, M, 2)), _warp(prev, jnp.asarray(delta, jnp.float32)), p1))
    both = (a[..., 1] > 1 - 1e-4) & (b[..., 1] > 1 - 1e-4)
    assert both.sum() >= 8
    np.testing.assert_allclose(a[both, 0], b[both, 0], atol=1e-4)
    # and where the warped map is zero, the old map's content left the current view
    assert np.all(b[..., 1] <= a[..., 1] + 1e-4)


def test_warp_then_register_equals_register_smooth():
    v, m = 32, 96
    ego, mapg = EgoGeometry(v, RES), MapGeometry(m, RES, (0.0, 0.0))
    ii, jj = np.meshgrid(np.arange(v), np.arange(v), indexing="ij")
    blob = np.exp(-((ii - 12.0) ** 2 + (jj - 17.0) ** 2) / (2 * 4.0**2)).astype(np.float32)
    prev = jnp.asarray(np.stack([blob, np.ones_like(blob)], -1))
    reg = jax.jit(functools.partial(register, mapg=mapg, ego=ego))
    p0 = jnp.array([2.413, 2.287, 0.37], jnp.float32)
    delta = jnp.array([0.25, 0.013, math.radians(10.0)], jnp.float32)
    p1 = compose(p0, delta)
    a = np.asarray(reg(jnp.zeros((m, m, 2)), prev, p0))
    warp = jax.jit(functools.partial(warp_ego_by_delta, ego=ego))
    b = np.asarray(reg(jnp.zeros((m, m, 2)), warp(prev, delta), p1))
    both = (a[..., 1] > 0.999) & (b[..., 1] > 0.999)
    assert both.sum() > 300
    err = np.abs(a[both, 0] - b[both, 0])
    assert err.max() < 0.03, err.max()  # bilinear resampled twice, blob amplitude 1
    assert a[..., 0].max() > 0.9


def test_register_vmaps_and_is_differentiable():
    egos = jnp.stack([_marked(2, 5), _marked(6, 1, 0.5)])
    poses = jnp.stack([_corner_pose(20, 20, 0.0), _corner_pose(10, 25, math.pi / 2)])
    reg_batch = jax.jit(jax.vmap(functools.partial(register, mapg=MAPG, ego=EGO)))
    batched = reg_batch(jnp.zeros((2, M, M, 2)), egos, poses)
    for k in range(2):
        np.testing.assert_allclose(batched[k], _reg()(jnp.zeros((M, M, 2)), egos[k], poses[k]), atol=1e-6)

    target = np.zeros((M, M), np.float32)
    target[18, 26] = 1.0  # one cell left of where the marked cell lands at this pose

    def loss(ego_map, pose):
        out = register(jnp.zeros((M, M, 2)), ego_map, pose, MAPG, EGO)
        return jnp.sum((out[..., 0] - target) ** 2)

    pose = _corner_pose(20, 20, 0.0).at[0].add(0.3 * RES)
    g_ego, g_pose = jax.jit(jax.grad(loss, argnums=(0, 1)))(_marked(2, 5), pose)
    assert np.all(np.isfinite(np.asarray(g_ego))) and np.abs(np.asarray(g_ego)).sum() > 0
    assert float(g_pose[0]) < 0  # moving forward (+x) brings the mass to column 26: the loss decreases
