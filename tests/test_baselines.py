"""Classical baselines (frontier, random) through the jitted, vmapped rollout; frontier building blocks."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from train.evaluate import env_config
from tvenet_jax.agents import rollout as rollout_mod
from tvenet_jax.agents.base import MapConfig
from tvenet_jax.agents.frontier import frontier_cells, heading_controller
from tvenet_jax.agents.registry import AgentUnavailableError, make_agent
from tvenet_jax.agents.rollout import make_rollout, metric_steps, run_episodes
from tvenet_jax.constants import FORWARD, TURN_LEFT, TURN_RIGHT
from tvenet_jax.maps.frames import compose
from tvenet_jax.maps.ground_truth import FREE, OCCUPIED
from tvenet_jax.sim.actuation import locobot_noise, nominal_delta
from tvenet_jax.sim.batch import make_params, stack_params
from tvenet_jax.sim.env import JetbotEnv
from tvenet_jax.sim.scene_loader import load_scene

SCENE = Path(__file__).resolve().parents[1] / "scenes" / "examples" / "two_rooms.xml"  # 6.5 m x 4 m, 2 rooms
# tests/test_evaluate.py runs the CLI with these settings, so it reuses the random agent's compiled rollout.
IMAGE, STEPS, EVERY, BATCH = 32, 160, 40, 2
MAP = MapConfig(map_size=160, ego_size=64)


@pytest.fixture(scope="module")
def setup():
    """The env, params and episode keys that `train.evaluate --scene two_rooms.xml` builds (small images)."""
    cfg = env_config([load_scene(SCENE, capacity=96)], IMAGE, 96)
    scene = load_scene(SCENE, capacity=cfg.max_geoms, robot=cfg.robot)
    params = stack_params([make_params(scene, cfg, noise=locobot_noise(1.0), seed=0)] * BATCH)
    keys = jnp.stack([jax.random.fold_in(jax.random.PRNGKey(0), e) for e in range(BATCH)])
    return JetbotEnv(cfg), params, keys


@pytest.fixture(scope="module")
def runs(setup):
    env, params, keys = setup
    out = {}
    for name in ("frontier", "random"):
        agent = make_agent(name, env, MAP)
        out[name] = jax.device_get(run_episodes(env, agent, params, keys, STEPS, MAP, EVERY))
    return out


@pytest.mark.parametrize("name", ["frontier", "random"])
def test_rollout_shapes_and_sane_metrics(runs, name):
    out = runs[name]
    rows = STEPS // EVERY
    assert out.metrics.iou_mean.shape == (rows, BATCH)
    assert out.trajectory.shape == (STEPS, BATCH, 3) and out.actions.shape == (STEPS, BATCH)
    assert out.first_rgb.shape == (BATCH, IMAGE, IMAGE, 3) and out.first_rgb.dtype == np.uint8
    assert set(np.unique(out.actions)) <= {FORWARD, TURN_LEFT, TURN_RIGHT}  # STOP is never chosen
    for k in ("iou_mean", "iou_free", "iou_occ", "coverage_ratio"):
        v = np.asarray(getattr(out.metrics, k))
        assert np.all((v >= 0) & (v <= 1)), k
    cov = np.asarray(out.metrics.coverage_m2)
    assert np.all(np.diff(cov, axis=0) >= 0)  # the seen map only grows
    labels = out.labels[0]
    free_m2 = np.sum(labels == FREE) * MAP.res**2
    assert 15.0 < free_m2 < 26.0 and np.any(labels == OCCUPIED)  # rooms 3.5 x 4 and 3 x 4 m minus furniture
    assert np.all(cov <= free_m2 + 1e-6)
    # Poses stay inside the apartment (x in [-3, 3.5], y in [-2, 2]).
    xy = out.trajectory[..., :2]
    assert np.all((xy[..., 0] > -3.0) & (xy[..., 0] < 3.5) & (np.abs(xy[..., 1]) < 2.0))
    np.testing.assert_array_equal(metric_steps(STEPS, EVERY), [40, 80, 120, 160])


def test_frontier_clearly_beats_random_on_coverage(runs):
    front = np.asarray(runs["frontier"].metrics.coverage_m2)[-1].mean()
    rand = np.asarray(runs["random"].metrics.coverage_m2)[-1].mean()
    assert front > 1.3 * rand, (front, rand)
    assert front > 6.0  # a third of the ~21 m² of free floor within 160 steps
    iou = {k: np.asarray(v.metrics.iou_mean)[-1].mean() for k, v in runs.items()}
    assert iou["frontier"] > iou["random"], iou


def test_same_keys_same_episodes_and_one_compiled_program(setup, runs):
    env, params, keys = setup
    size = rollout_mod._run_static._cache_size()
    twin = JetbotEnv(env.cfg)  # built separately, same config
    agent = make_agent("random", twin, MAP)
    again = jax.device_get(run_episodes(twin, agent, params, keys, STEPS, MAP, EVERY))
    np.testing.assert_array_equal(again.actions, runs["random"].actions)
    np.testing.assert_array_equal(again.trajectory, runs["random"].trajectory)
    assert rollout_mod._run_static._cache_size() == size  # equal envs and agents reuse the compiled rollout
    assert not np.array_equal(runs["random"].actions[:, 0], runs["random"].actions[:, 1])


def test_heading_controller_turns_towards_goal_then_drives():
    pose = jnp.array([1.0, 2.0, 0.5])
    turn = np.radians(15.0)

    def act(dx, dy):
        return int(heading_controller(pose, pose[:2] + jnp.array([dx, dy]), turn))

    ahead = np.array([np.cos(0.5), np.sin(0.5)])
    left = np.array([-np.sin(0.5), np.cos(0.5)])
    assert act(*ahead) == FORWARD
    assert act(*(ahead + 0.2 * left)) == FORWARD  # 11 degrees off: within tolerance
    assert act(*(ahead + 0.4 * left)) == TURN_LEFT  # 22 degrees to the left
    assert act(*(ahead - 0.4 * left)) == TURN_RIGHT
    assert act(*left) == TURN_LEFT and act(*-left) == TURN_RIGHT
    assert act(*(-ahead + 0.05 * left)) == TURN_LEFT  # behind, slightly left: the short way round

    # Closed loop with nominal motion: reaches a goal behind and to the right.
    p, goal = jnp.array([0.0, 0.0, 0.0]), jnp.array([-1.0, -1.5])
    actions = []
    for _ in range(40):
        if float(jnp.linalg.norm(p[:2] - goal)) < 0.15:
            break
        a = heading_controller(p, goal, turn)
        actions.append(int(a))
        p = compose(p, nominal_delta(a))
    assert float(jnp.linalg.norm(p[:2] - goal)) < 0.15
    first_forward = actions.index(FORWARD)
    assert set(actions[:first_forward]) == {TURN_RIGHT} and first_forward == 11  # 124 deg -> 11 turns


def _map(explored, occupied):
    return jnp.stack([jnp.asarray(occupied, jnp.float32), jnp.asarray(explored, jnp.float32)], axis=-1)


def test_frontier_cells_on_a_synthetic_map():
    m = 40
    explored = np.zeros((m, m), bool)
    explored[:, :20] = True  # explored free left half, unknown right half
    explored[10, 5] = False  # a one-cell hole left by sparse depth
    explored[25:27, 8:10] = False  # a 2x2 hole
    occupied = np.zeros((m, m), bool)
    f = np.asarray(frontier_cells(_map(explored, occupied), downsample=2, min_unknown=8, min_cluster=3))
    assert f.shape == (20, 20)
    # Free cells of column 19 with >= 8 unknown cells in their 5x5 window (rows 1..38; rows 0 and 39 see only
    # 6), pooled into planning column 9, rows 0..19; the two end cells have only 2 frontier cells in their 3x3
    # window. The holes make no frontier.
    expected = np.zeros((20, 20), bool)
    expected[1:19, 9] = True
    np.testing.assert_array_equal(f, expected)
    # A wall along the boundary: no free cell touches the unknown area, so there is no frontier.
    occupied[:, 18:20] = True
    assert not np.any(np.asarray(frontier_cells(_map(explored, occupied), 2, 8, 3)))


def test_bad_arguments_are_clear_errors(setup):
    env, params, keys = setup
    with pytest.raises(ValueError, match="divisor"):
        make_rollout(env, make_agent("random", env, MAP), MAP, steps=30, every=7)
    with pytest.raises(ValueError, match="unknown agent 'bogus'"):
        make_agent("bogus", env, MAP)
    with pytest.raises(AgentUnavailableError, match=r"python -m train\.run.*--checkpoint"):
        make_agent("tvenet", env, MAP)
    with pytest.raises(AgentUnavailableError, match="missing"):
        make_agent("occant", env, MAP, checkpoint="/nonexistent/ckpt")
    with pytest.raises(ValueError, match="batch of 2"):
        run_episodes(env, make_agent("random", env, MAP), params, keys[:1], STEPS, MAP, EVERY)


def test_frontier_with_map_matching_registers_at_the_matched_pose(setup):
    """`--localize on`: the frontier agent moves its last pose by the step's odometry and corrects it with
    `core.localize.match_pose` before registering (the learned agent does the same in `tvenet.perceive`)."""
    from tvenet_jax.agents import base
    from tvenet_jax.agents.frontier import observe_gt_depth
    from tvenet_jax.core.localize import match_pose

    env, params, keys = setup
    agent = make_agent("frontier", env, MAP, localize=True)
    assert agent.cfg.localize.enabled and not make_agent("frontier", env, MAP).cfg.localize.enabled
    p = jax.tree_util.tree_map(lambda x: x[0], params)
    state = env.reset(p, keys[0])
    maps = base.init_map_state(MAP, p, state)
    maps = observe_gt_depth(MAP, agent.cam_forward, agent.far, p, state, maps, localize=agent.cfg.localize)
    step = jax.jit(env.step)
    for action in (TURN_LEFT, FORWARD, TURN_LEFT):
        state = step(p, state, jnp.int32(action))
        view = base.gt_ego_map(MAP, state, agent.cam_forward, agent.far)
        want = match_pose(maps.global_map, view, compose(maps.pose, state.obs.odom_delta), MAP.mapg, MAP.ego,
                          agent.cfg.localize)
        maps = observe_gt_depth(MAP, agent.cam_forward, agent.far, p, state, maps, localize=agent.cfg.localize)
        np.testing.assert_allclose(maps.pose, want, atol=1e-5)


def test_decision_period_sets_how_long_a_learned_agent_holds_its_goal():
    """`train.evaluate --decision-every N`: the TVENet agents hold a Global Policy goal N steps; agents without a
    Global Policy refuse it."""
    from tvenet_jax.training.config import load_json

    ckpt = Path(__file__).resolve().parents[1] / "weights" / "small"
    cfg = load_json(ckpt / "config.json")
    env = JetbotEnv(cfg.env)
    greedy = make_agent("greedygoal", env, cfg.maps, ckpt, decision_every=5)
    assert greedy.cfg.local_steps == 5 and float(greedy.variables["diagnostics"]["greedy_goal"]) == 1.0
    assert make_agent("tvenet", env, cfg.maps, ckpt).cfg.local_steps == cfg.local_steps == 25
    with pytest.raises(ValueError, match="'frontier-learned' has no learned policies"):
        make_agent("frontier-learned", env, cfg.maps, ckpt, decision_every=5)
    with pytest.raises(ValueError, match="must be >= 1"):
        make_agent("tvenet", env, cfg.maps, ckpt, decision_every=0)
    # `--step-horizon N`: by default the training episodes' length, which the step input is held at
    assert make_agent("tvenet", env, cfg.maps, ckpt).cfg.horizon == cfg.episode_steps == 200
    ga = make_agent("greedyaction", env, cfg.maps, ckpt, horizon=0)
    assert ga.cfg.horizon == 0 and float(ga.variables["diagnostics"]["greedy_action"]) == 1.0
    with pytest.raises(ValueError, match="must be >= 0"):
        make_agent("tvenet", env, cfg.maps, ckpt, horizon=-1)
    # `--planner KEY=VALUE`: the planner's settings (the checkpoint's by default)
    from tvenet_jax.core.config import planner_overrides

    teacher = make_agent("teacher", env, cfg.maps, ckpt, planner=planner_overrides(["downsample=4",
                                                                                    "planner.robot_radius=0.12"]))
    assert (teacher.cfg.planner_downsample, teacher.cfg.robot_radius) == (4, 0.12)
    plain = make_agent("tvenet", env, cfg.maps, ckpt).cfg
    assert (plain.planner_downsample, plain.robot_radius) == (cfg.planner.downsample, 0.1) == (2, 0.1)
    for bad, message in (("downsample=0", "planner_downsample=0: must be a positive int"),
                         ("num_iters=-1", "planner_iters=-1: must be >= 0"),
                         ("step_m=nan", "step_m=nan: must be a finite distance")):
        with pytest.raises(ValueError, match=message):
            make_agent("tvenet", env, cfg.maps, ckpt, planner=planner_overrides([bad]))
    flags = teacher.variables["diagnostics"]
    assert float(flags["teacher_goal"]) == float(flags["teacher_action"]) == 1.0
