"""The Gymnasium wrapper: API compliance, determinism, motion, reward wiring, episode ends, bad input."""

import functools
import math
import warnings

import gymnasium
import jax
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from tvenet_jax.constants import FORWARD, STOP, TURN_LEFT
from tvenet_jax.maps.ground_truth import FREE, ego_map_from_depth, update_seen
from tvenet_jax.sim import actuation
from tvenet_jax.sim.gym_wrapper import ENV_ID, JetbotGymEnv, register_envs
from tvenet_jax.sim.scene_loader import SceneError


@pytest.fixture(scope="module")
def make(small_env, parity_room):
    # Equal configs share compiled programs, so the MJX step compiles once for the whole module.
    return functools.partial(JetbotGymEnv, parity_room, cfg=small_env.cfg)


def test_passes_gymnasium_checkers(small_env, parity_room):
    env_id = register_envs()
    assert env_id == ENV_ID and register_envs() == ENV_ID  # idempotent
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = gymnasium.make(ENV_ID, scene=str(parity_room), cfg=small_env.cfg, render_mode="rgb_array")
        check_env(env.unwrapped)
        obs, _ = env.reset(seed=3)  # through PassiveEnvChecker + OrderEnforcing
        obs2, reward, terminated, truncated, info = env.step(env.action_space.sample())
        frame = env.render()
    # odom_delta is Box(-inf, inf) by design (odometry has no hard bound); every other checker warning fails.
    gym_warnings = [
        str(w.message) for w in caught if "gymnasium" in w.filename and "infinity" not in str(w.message)
    ]
    assert not gym_warnings, gym_warnings
    assert env.observation_space.contains(obs) and env.observation_space.contains(obs2)
    assert isinstance(reward, float) and not truncated and isinstance(info["collided"], bool)
    np.testing.assert_array_equal(frame, obs2["rgb"])
    assert frame.shape == (32, 32, 3) and frame.dtype == np.uint8


def test_same_seed_same_episode(make):
    env = make()  # LoCoBot noise on: determinism must come from the seed
    actions = [FORWARD, TURN_LEFT, FORWARD, FORWARD]

    def rollout(seed):
        obs, info = env.reset(seed=seed)
        out = [(obs, info["pose"])]
        for a in actions:
            obs, _, _, _, info = env.step(a)
            out.append((obs, info["pose"]))
        return out

    a, b, c = rollout(7), rollout(7), rollout(8)
    for (oa, pa), (ob, pb) in zip(a, b, strict=True):
        np.testing.assert_array_equal(pa, pb)
        for k in oa:
            np.testing.assert_array_equal(oa[k], ob[k])
    assert not np.array_equal(a[0][1], c[0][1])


def test_forward_moves_and_reward_is_new_ground_truth_area(make, small_env):
    env = make(noise=actuation.locobot_noise(0.0))
    obs, info = env.reset(seed=0, options={"pose": (0.0, 0.0, 0.0)})
    np.testing.assert_allclose(info["pose"], [0.0, 0.0, 0.0], atol=1e-6)
    assert info["coverage_m2"] > 0 and info["t"] == 0
    obs, reward, terminated, truncated, info = env.step(FORWARD)
    np.testing.assert_allclose(info["pose"], [0.25, 0.0, 0.0], atol=0.01)
    np.testing.assert_allclose(obs["odom_delta"], [0.25, 0.0, 0.0], atol=0.01)
    assert not (terminated or truncated or info["collided"])

    # Re-derive every reward from the observations and the TRUE pose, independently of the wrapper's state.
    cfg, ego, mapg, gt = small_env.cfg, env.ego, env.mapg, np.asarray(env._gt)
    upd = jax.jit(functools.partial(update_seen, mapg=mapg, ego=ego))
    egom = jax.jit(
        functools.partial(
            ego_map_from_depth,
            hfov=math.radians(cfg.robot.hfov_deg),
            cam_height=cfg.robot.cam_height,
            cam_forward=cfg.robot.cam_forward,
            ego=ego,
            far=cfg.far,
        )
    )
    obs, info = env.reset(seed=0, options={"pose": (0.0, 0.0, 0.0)})
    seen = np.zeros((mapg.size, mapg.size), bool)
    seen = np.asarray(upd(seen, egom(obs["depth"]), info["pose"]))
    area = float(np.sum(seen & (gt == FREE))) * mapg.res**2
    np.testing.assert_allclose(info["coverage_m2"], area, atol=1e-5)
    rewards = []
    for _ in range(10):
        obs, reward, _, _, info = env.step(TURN_LEFT)
        seen = np.asarray(upd(seen, egom(obs["depth"]), info["pose"]))
        new_area = float(np.sum(seen & (gt == FREE))) * mapg.res**2
        np.testing.assert_allclose(reward, new_area - area, atol=1e-5)
        area = new_area
        rewards.append(reward)
    assert min(rewards) >= 0 and sum(rewards) > 0.2  # turning on the spot reveals new floor
    assert area <= np.sum(gt == FREE) * mapg.res**2
    np.testing.assert_allclose(info["pose"][2], math.radians(100), atol=math.radians(1))

    _, reward, terminated, truncated, info = env.step(STOP)
    assert terminated and not truncated and abs(reward) < 0.02
    with pytest.raises(RuntimeError, match="reset"):
        env.step(FORWARD)


def test_collision_penalty_and_truncation(make):
    env = make(noise=actuation.locobot_noise(0.0), max_episode_steps=6, collision_penalty=0.5)
    env.reset(seed=1, options={"pose": (1.4, -1.6, 0.0)})  # facing wall_0 (inner face x = 2.5), 1.1 m away
    hits = []
    for t in range(1, 7):
        _, reward, terminated, truncated, info = env.step(FORWARD)
        hits.append(info["collided"])
        penalty = 0.5 if info["collided"] else 0.0
        np.testing.assert_allclose(reward, info["new_area_m2"] - penalty, atol=1e-6)
        assert not terminated and truncated == (t == 6)
    assert any(hits) and not hits[0]
    assert info["pose"][0] <= 2.5 - env.sim.cfg.robot.radius + 0.015
    with pytest.raises(RuntimeError, match="episode is over"):
        env.step(FORWARD)


def test_bad_input_is_a_clear_error(make, parity_room):
    env = make()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(FORWARD)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="FORWARD=0"):
        env.step(4)
    with pytest.raises(ValueError, match="integers"):
        env.step(0.5)
    with pytest.raises(ValueError, match="one integer"):
        env.step(np.array([0, 1]))
    with pytest.raises(SceneError, match="collides"):
        env.reset(options={"pose": (1.2, 0.6, 0.0)})  # on the table leg
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"goal": (0, 0)})
    with pytest.raises(ValueError, match="exactly one"):
        JetbotGymEnv(parity_room, scene_index=0)
    with pytest.raises(ValueError, match="render_mode"):
        make(render_mode="human")
