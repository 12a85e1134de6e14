"""The MJX Jetbot environment: motion, collisions, noise, batching, determinism, bad input."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tvenet_jax.constants import FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from tvenet_jax.sim import actuation
from tvenet_jax.sim.batch import make_params, stack_params
from tvenet_jax.sim.env import check_action
from tvenet_jax.sim.scene_loader import SceneError, load_scene


@pytest.fixture(scope="module")
def setup(small_env, parity_room):
    scene = load_scene(parity_room, capacity=small_env.cfg.max_geoms, robot=small_env.cfg.robot)
    p0 = make_params(scene, small_env.cfg, noise=actuation.locobot_noise(0.0))
    params = stack_params([p0, p0])
    reset = jax.jit(jax.vmap(small_env.reset))
    step = jax.jit(jax.vmap(small_env.step))
    return small_env, scene, params, reset, step


def _place(state, poses):
    poses = jnp.asarray(poses, jnp.float32)
    return state.replace(pose=poses, odom_pose=poses, qpos=state.qpos.at[:, :3].set(poses))


def test_actions_move_as_commanded_without_noise(setup):
    env, _, params, reset, step = setup
    s = _place(reset(params, jax.random.split(jax.random.PRNGKey(0), 2)), [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    s1 = step(params, s, jnp.array([FORWARD, TURN_LEFT]))
    np.testing.assert_allclose(s1.pose[0], [0.25, 0.0, 0.0], atol=0.01)
    np.testing.assert_allclose(s1.pose[1], [0.0, 0.0, 1.0 + np.deg2rad(10)], atol=np.deg2rad(0.5))
    s2 = step(params, s1, jnp.array([TURN_RIGHT, STOP]))
    np.testing.assert_allclose(s2.pose[0, 2], -np.deg2rad(10), atol=np.deg2rad(0.5))
    np.testing.assert_allclose(s2.pose[1], s1.pose[1], atol=1e-3)
    # Without noise odometry equals the true motion.
    np.testing.assert_allclose(s2.odom_pose, s2.pose, atol=1e-4)
    assert s2.obs.rgb.shape == (2, 32, 32, 3) and s2.obs.depth.dtype == jnp.float32


def test_robot_cannot_pass_walls_or_thin_legs(setup):
    env, _, params, reset, step = setup
    # env 0 drives at wall_0 (inner face x = 2.5); env 1 at the table leg (cylinder r=0.03 at x=1.2, y=0.6).
    s = _place(reset(params, jax.random.split(jax.random.PRNGKey(1), 2)), [[1.4, -1.6, 0.0], [0.2, 0.6, 0.0]])
    r = env.cfg.robot.radius
    xs, hit = [], []
    for _ in range(10):
        s = step(params, s, jnp.array([FORWARD, FORWARD]))
        xs.append(np.asarray(s.pose[:, 0]))
        hit.append(np.asarray(s.collided))
    xs, hit = np.array(xs), np.array(hit)
    assert xs[:, 0].max() <= 2.5 - r + 0.015  # soft contacts: at most ~1 cm into a 10 cm wall
    assert hit[:, 0].any() and not hit[0, 0]
    # The leg: the robot stops in front of it or slides around it, but never overlaps it.
    assert hit[:, 1].any()


def test_odometry_and_actuation_noise_statistics():
    noise = actuation.locobot_noise(1.0)
    keys = jax.random.split(jax.random.PRNGKey(0), 20000)
    fwd = np.asarray(jax.vmap(lambda k: actuation.noisy_delta(k, jnp.int32(FORWARD), noise))(keys))
    left = np.asarray(jax.vmap(lambda k: actuation.noisy_delta(k, jnp.int32(TURN_LEFT), noise))(keys))
    std_l = np.asarray(noise.linear_std)
    # Forward error: mean along the motion, truncated normal at 3 sigma (std shrinks by ~1.3%).
    np.testing.assert_allclose(fwd[:, 0].mean() - 0.25, noise.linear_mean[0], atol=3e-3)
    np.testing.assert_allclose(fwd[:, 0].std(), std_l[0] * 0.9866, rtol=0.03)
    assert np.abs(fwd[:, 0] - 0.25).max() <= noise.linear_mean[0] + 3 * std_l[0] + 1e-6
    assert abs(fwd[:, 1].mean()) < 3e-3  # sideways: symmetric sign
    np.testing.assert_allclose(left[:, 2].mean() - np.deg2rad(10), noise.rotational_mean[2], atol=3e-3)
    stop = np.asarray(actuation.noisy_delta(keys[0], jnp.int32(STOP), noise))
    assert np.all(stop == 0.0)
    odo = np.asarray(jax.vmap(lambda k: actuation.odometry(k, jnp.zeros(3), noise, jnp.bool_(True)))(keys))
    np.testing.assert_allclose(odo.std(axis=0), np.asarray(noise.odom_std) * 0.9866, rtol=0.03)
    assert np.all(
        np.asarray(actuation.noisy_delta(keys[0], jnp.int32(FORWARD), actuation.locobot_noise(0.0))) == [0.25, 0.0, 0.0]
    )


def test_batch_of_different_scenes_in_one_jit(setup, tmp_path, parity_room):
    env, scene, _, _, _ = setup
    text = parity_room.read_text().replace('pos="2.55 0 1.25"', 'pos="1.55 0 1.25"')  # move wall_0 inwards
    other = tmp_path / "narrow.xml"
    other.write_text(text)
    scene_b = load_scene(other, capacity=env.cfg.max_geoms, robot=env.cfg.robot)
    noise = actuation.locobot_noise(0.0)
    params = stack_params([make_params(scene, env.cfg, noise), make_params(scene_b, env.cfg, noise)])
    step = jax.jit(jax.vmap(env.step))
    reset = jax.jit(jax.vmap(env.reset))
    s = _place(reset(params, jax.random.split(jax.random.PRNGKey(2), 2)), [[0.3, -1.6, 0.0], [0.3, -1.6, 0.0]])
    for _ in range(8):
        s = step(params, s, jnp.array([FORWARD, FORWARD]))
    assert s.pose[0, 0] > 2.0  # open room
    assert s.pose[1, 0] < 1.5 - env.cfg.robot.radius + 0.01  # stopped by the moved wall
    d = np.asarray(s.obs.depth)
    assert not np.allclose(d[0], d[1])
    assert step._cache_size() == 1


def test_same_seed_same_rollout(setup):
    env, _, params, reset, step = setup
    noisy = params.replace(noise=jax.tree_util.tree_map(lambda x: np.stack([x, x]), actuation.locobot_noise(1.0)))

    def rollout(seed):
        s = reset(noisy, jax.random.split(jax.random.PRNGKey(seed), 2))
        for a in [FORWARD, TURN_LEFT, FORWARD]:
            s = step(noisy, s, jnp.array([a, a]))
        return s

    a, b, c = rollout(5), rollout(5), rollout(6)
    np.testing.assert_array_equal(a.pose, b.pose)
    np.testing.assert_array_equal(a.obs.rgb, b.obs.rgb)
    assert not np.array_equal(a.pose, c.pose)


def test_spawns_are_reachable_free_space(setup):
    env, scene, params, reset, _ = setup
    from tvenet_jax.sim.spawn import check_pose

    s = reset(params, jax.random.split(jax.random.PRNGKey(3), 2))
    for p in np.asarray(s.pose):
        check_pose(scene, p, env.cfg.robot.radius)
    with pytest.raises(SceneError, match="collides"):
        check_pose(scene, (1.2, 0.6, 0.0), env.cfg.robot.radius)  # on the table leg
    with pytest.raises(SceneError, match="reachable"):
        check_pose(scene, (9.0, 9.0, 0.0), env.cfg.robot.radius)


def test_invalid_action_is_a_clear_error():
    check_action(np.array([0, 1, 2, 3]))
    with pytest.raises(ValueError, match="FORWARD=0"):
        check_action(np.array([4]))
    with pytest.raises(ValueError, match="integers"):
        check_action(np.array([0.5]))
