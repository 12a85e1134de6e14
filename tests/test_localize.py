"""Map matching (core.localize): it pulls a perturbed pose back to the true one on a known room, numpy and jax
agree, and it leaves the pose alone without a map to match or when disabled."""

import jax.numpy as jnp
import numpy as np
import pytest

from tvenet_jax.core.frames import EgoGeometry, MapGeometry, body_to_world, compose, ego_cell_centers, relative
from tvenet_jax.core.localize import LocalizeConfig, match_motion, match_pose
from tvenet_jax.maps.registration import register

MAPG = MapGeometry.centered(240, 0.05, (0.0, 0.0))
EGO = EgoGeometry(64, 0.05)


def room_view(pose):
    """The exact ego map (occupied, explored) of a 4 x 3 m room with a pillar, seen to 2.5 m from `pose`."""
    pts = body_to_world(np.asarray(pose, np.float32), ego_cell_centers(EGO))
    x, y = pts[..., 0], pts[..., 1]
    seen = (np.abs(x) < 2.0) & (np.abs(y) < 1.5) & (np.hypot(*(pts - pose[:2]).transpose(2, 0, 1)) < 2.5)
    pillar = (np.abs(x - 0.5) < 0.15) & (np.abs(y - 0.3) < 0.15)
    wall = seen & ((np.abs(x) > 1.9) | (np.abs(y) > 1.4) | pillar)
    return np.stack([wall, seen], axis=-1).astype(np.float32)


@pytest.fixture(scope="module")
def room_map():
    first = np.array([-0.5, -0.2, 0.3], np.float32)
    gmap = register(jnp.zeros((240, 240, 2)), jnp.asarray(room_view(first)), jnp.asarray(first), MAPG, EGO,
                    mode="avg")
    return np.asarray(gmap), compose(first, np.array([0.25, 0.0, 0.2], np.float32))


def test_matching_pulls_a_drifted_pose_back_to_the_true_one(room_map):
    gmap, true = room_map
    view = room_view(true)
    rng = np.random.default_rng(0)
    before, after = [], []
    for _ in range(20):
        guess = compose(true, rng.normal(0.0, 0.015, 3).astype(np.float32))
        before.append(relative(true, guess))
        after.append(relative(true, match_pose(gmap, view, guess, MAPG, EGO, LocalizeConfig())))
    rms_before = np.sqrt(np.mean(np.square(before), axis=0))
    rms_after = np.sqrt(np.mean(np.square(after), axis=0))
    assert np.all(rms_after < 0.67 * rms_before), (rms_before, rms_after)
    assert np.all(rms_after < 0.008), rms_after


def test_numpy_and_jax_match_alike(room_map):
    gmap, true = room_map
    view = room_view(true)
    guess = compose(true, np.array([0.02, -0.015, 0.02], np.float32))
    a = match_pose(gmap, view, guess, MAPG, EGO, LocalizeConfig())
    b = match_pose(jnp.asarray(gmap), jnp.asarray(view), jnp.asarray(guess), MAPG, EGO, LocalizeConfig())
    assert isinstance(a, np.ndarray) and not np.allclose(a, guess)
    np.testing.assert_allclose(a, np.asarray(b), atol=1e-5)


def test_no_correction_without_a_map_to_match(room_map):
    _, true = room_map
    guess = compose(true, np.array([0.02, 0.0, 0.02], np.float32))
    empty = np.zeros((240, 240, 2), np.float32)
    np.testing.assert_array_equal(match_pose(empty, room_view(true), guess, MAPG, EGO, LocalizeConfig()), guess)
    # a view that explores nothing cannot move the pose either
    gmap, _ = room_map
    blind = np.zeros((64, 64, 2), np.float32)
    np.testing.assert_array_equal(match_pose(gmap, blind, guess, MAPG, EGO, LocalizeConfig()), guess)


@pytest.mark.parametrize("field, value",
                         [("yaw_step", 0.0), ("xy_steps", -1), ("coarse_stride", 0), ("step_cost", -1.0)])
def test_bad_settings_name_the_field(field, value):
    with pytest.raises(ValueError, match=f"LocalizeConfig.{field}"):
        LocalizeConfig(**{field: value})


def test_a_blocked_forward_is_not_registered_as_a_move(room_map):
    """`match_motion` (commanded odometry on the robot): of the full, half or no commanded translation it keeps
    the one the view agrees with; the full command without a map to match."""
    gmap, pose = room_map
    forward = np.array([0.25, 0.0, 0.0], np.float32)
    for frac in (1.0, 0.5, 0.0):
        view = room_view(compose(pose, frac * forward))
        got = match_motion(gmap, view, pose, forward, MAPG, EGO, LocalizeConfig())
        np.testing.assert_allclose(got, frac * forward, atol=1e-6)
        got_jax = match_motion(jnp.asarray(gmap), jnp.asarray(view), jnp.asarray(pose), jnp.asarray(forward), MAPG,
                               EGO, LocalizeConfig())
        np.testing.assert_allclose(np.asarray(got_jax), got, atol=1e-6)
    turn = np.array([0.0, 0.0, 0.17], np.float32)  # turns keep their rotation
    np.testing.assert_allclose(match_motion(gmap, room_view(pose), pose, turn, MAPG, EGO, LocalizeConfig()), turn)
    empty = np.zeros_like(gmap)
    np.testing.assert_allclose(match_motion(empty, room_view(pose), pose, forward, MAPG, EGO, LocalizeConfig()),
                               forward)
    with pytest.raises(ValueError, match="motion_margin"):
        LocalizeConfig(motion_margin=1.0)
