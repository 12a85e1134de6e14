import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tvenet_jax.maps.frames import (
    EgoGeometry,
    MapGeometry,
    body_to_ego_cell,
    body_to_world,
    cell_to_world,
    compose,
    ego_cell_centers,
    relative,
    world_to_body,
    world_to_cell,
    world_to_cell_index,
    wrap_angle,
)


def test_wrap_angle():
    a = np.array([0.0, np.pi / 2, 3 * np.pi / 2, -3 * np.pi / 2, 5 * np.pi, 2 * np.pi + 0.1])
    np.testing.assert_allclose(wrap_angle(a), [0.0, np.pi / 2, -np.pi / 2, np.pi / 2, np.pi, 0.1], atol=1e-9)


def test_compose_known_answer():
    # Facing +y, moving 1 m forward and 0.5 m left lands at (x - 0.5, y + 1).
    pose = np.array([2.0, 3.0, np.pi / 2])
    out = compose(pose, np.array([1.0, 0.5, np.pi]))
    np.testing.assert_allclose(out, [1.5, 4.0, -np.pi / 2], atol=1e-9)


def test_compose_relative_round_trip_numpy_and_jax():
    rng = np.random.default_rng(0)
    for _ in range(20):
        a = np.concatenate([rng.uniform(-5, 5, 2), rng.uniform(-np.pi, np.pi, 1)])
        b = np.concatenate([rng.uniform(-5, 5, 2), rng.uniform(-np.pi, np.pi, 1)])
        d = relative(a, b)
        np.testing.assert_allclose(compose(a, d), b, atol=1e-9)
        dj = jax.jit(relative)(jnp.asarray(a, jnp.float32), jnp.asarray(b, jnp.float32))
        assert isinstance(dj, jax.Array)
        np.testing.assert_allclose(np.asarray(dj), d, atol=1e-5)


def test_body_world_round_trip_and_known_point():
    pose = np.array([1.0, -2.0, np.pi / 2])
    np.testing.assert_allclose(body_to_world(pose, np.array([1.0, 0.0])), [1.0, -1.0], atol=1e-9)
    np.testing.assert_allclose(body_to_world(pose, np.array([0.0, 1.0])), [0.0, -2.0], atol=1e-9)
    pts = np.random.default_rng(1).normal(size=(5, 7, 2))
    np.testing.assert_allclose(world_to_body(pose, body_to_world(pose, pts)), pts, atol=1e-9)


def test_cell_conversions():
    mapg = MapGeometry(100, 0.05, (-2.5, 1.0))
    # Cell (i, j) centre: x = ox + (j + .5) res, y = oy + (i + .5) res.
    np.testing.assert_allclose(cell_to_world(np.array([0, 0]), mapg), [-2.475, 1.025])
    np.testing.assert_allclose(cell_to_world(np.array([10, 3]), mapg), [-2.5 + 3.5 * 0.05, 1.0 + 10.5 * 0.05])
    xy = np.array([[-2.5 + 0.001, 1.0 + 0.049], [0.0, 2.01], [-2.59, 0.91]])
    np.testing.assert_array_equal(world_to_cell_index(xy, mapg), [[0, 0], [20, 50], [-2, -2]])
    ij = np.random.default_rng(2).uniform(0, 100, size=(10, 2))
    np.testing.assert_allclose(world_to_cell(cell_to_world(ij, mapg), mapg), ij, atol=1e-9)
    assert MapGeometry.centered(100, 0.05, (1.0, 2.0)).origin == pytest.approx((-1.5, -0.5))


def test_ego_cell_centers_match_conventions():
    ego = EgoGeometry(8, 0.05)
    c = np.asarray(ego_cell_centers(ego))
    assert c.shape == (8, 8, 2)
    np.testing.assert_allclose(c[0, 0], [7.5 * 0.05, 3.5 * 0.05], atol=1e-7)  # far ahead, far left
    np.testing.assert_allclose(c[7, 7], [0.5 * 0.05, -3.5 * 0.05], atol=1e-7)  # next to robot, right
    ij = np.asarray(body_to_ego_cell(c, ego))
    ii, jj = np.meshgrid(np.arange(8), np.arange(8), indexing="ij")
    np.testing.assert_allclose(ij, np.stack([ii, jj], -1), atol=1e-5)


def test_geometry_validation():
    with pytest.raises(ValueError, match="size"):
        MapGeometry(0)
    with pytest.raises(ValueError, match="res"):
        EgoGeometry(64, -1.0)
    assert EgoGeometry(64).window == 2 * 74 + 2
    assert hash(MapGeometry(10)) == hash(MapGeometry(10, 0.05, (0, 0)))
