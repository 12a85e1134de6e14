"""The rules that decide whether the agent can learn: the local reward on hand-made trajectories, the global
policy's goal mask and frontier teacher, the pose-estimator gate and bound, map aggregation, and what counts as a
collision."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tvenet_jax.agents import base
from tvenet_jax.agents.tvenet import (
    AgentConfig,
    Nets,
    TVENetState,
    decide_goals,
    frontier_goal_index,
    global_input,
    goal_cell_of,
    goal_mask,
    goal_over,
    local_policy_step,
    plan,
    track_short_term_goal,
    with_diagnostics,
)
from tvenet_jax.constants import FORWARD, TURN_LEFT, TURN_RIGHT
from tvenet_jax.core.config import agent_config
from tvenet_jax.core.pose_rule import CORRECTION_LIMIT, bounded_correction, correction_weight
from tvenet_jax.networks.factory import NetworksConfig
from tvenet_jax.planning.distance_field import distance_at
from tvenet_jax.training.config import ImitationConfig, RewardConfig, TrainConfig
from tvenet_jax.training.imitation import teacher_actions
from tvenet_jax.training.rewards import global_reward, local_reward

M, V = 96, 32
CFG = AgentConfig(maps=base.MapConfig(map_size=M, ego_size=V), nets=NetworksConfig.tiny(), planner_downsample=2,
                  step_m=0.5)
R = RewardConfig()


def _state(global_map=None, pose=(0.0, 0.0, 0.0), goal_cell=(M // 2, M // 2 + 45)) -> TVENetState:
    """An agent at `pose` (map frame) on `global_map` (default: nothing explored) driving to `goal_cell`."""
    gm = jnp.zeros((M, M, 2), jnp.float32) if global_map is None else jnp.asarray(global_map)
    maps = base.MapState(global_map=gm, visited=jnp.zeros((M, M)), pose=jnp.asarray(pose, jnp.float32),
                         seen_gt=jnp.zeros((M, M), bool))
    return TVENetState(
        maps=maps, prev_ego=jnp.zeros((V, V, 2)), goal_cell=jnp.asarray(goal_cell, jnp.int32), goal_index=jnp.int32(0),
        new_goal=jnp.bool_(True), stg_xy=maps.pose[:2], stg_valid=jnp.bool_(False), stg_len=jnp.float32(0.0),
        stg_travelled=jnp.float32(0.0), stg_age=jnp.int32(0), h=jnp.zeros(8), t=jnp.int32(1),
    )


def _rollout(moves):
    """Step an agent by hand-made pose increments (body frame dx, dyaw), replanning as the agent does, and
    return the per-step eq. (13) rewards and arrivals."""
    ast = _state()
    cell_m = CFG.maps.res * CFG.planner_downsample
    rewards, arrivals = [], []
    for dx, dyaw in moves:
        ast, p = plan(CFG, ast)
        pose = ast.maps.pose
        new = jnp.stack([pose[0] + dx * jnp.cos(pose[2]), pose[1] + dx * jnp.sin(pose[2]), pose[2] + dyaw])
        d0 = distance_at(p.field, pose[:2], CFG.maps.mapg.origin, cell_m)
        d1 = distance_at(p.field, new[:2], CFG.maps.mapg.origin, cell_m)
        ast, reached, spl = track_short_term_goal(CFG, ast, new[:2])
        ast = ast.replace(maps=ast.maps.replace(pose=new), t=ast.t + 1)
        rewards.append(float(local_reward(R, d0, d1, p.found, reached, spl, jnp.bool_(False))))
        arrivals.append(bool(reached))
    return np.array(rewards), np.array(arrivals)


def test_turning_in_place_pays_only_the_slack():
    rewards, arrivals = _rollout([(0.0, np.deg2rad(10))] * 12)
    assert not arrivals.any()
    np.testing.assert_allclose(rewards, R.slack, atol=1e-4)


def test_driving_to_the_goal_pays_progress_and_each_arrival_once():
    rewards, arrivals = _rollout([(0.25, 0.0)] * 8)
    # 0.5 m short-term goals, 0.25 m steps, 0.25 m radius: reached every other step, each paid once with SPL 1.
    assert arrivals.sum() == 4 and not (arrivals[1:] & arrivals[:-1]).any()
    progress = rewards - R.slack - arrivals * 1.0
    np.testing.assert_allclose(progress, 0.25, atol=0.02)  # geodesic progress on an empty map = distance driven


def test_standing_at_a_reached_goal_pays_nothing_more():
    ast = _state()
    ast, _ = plan(CFG, ast)
    ast = ast.replace(stg_xy=ast.maps.pose[:2] + jnp.array([0.1, 0.0]))
    ast, reached, _ = track_short_term_goal(CFG, ast, ast.maps.pose[:2])
    assert bool(reached)
    _, again, _ = track_short_term_goal(CFG, ast, ast.maps.pose[:2])
    assert not bool(again)


def test_no_plan_no_progress_and_collision_costs():
    r = local_reward(R, jnp.float32(jnp.inf), jnp.float32(1.0), jnp.bool_(False), jnp.bool_(False),
                     jnp.float32(1.0), jnp.bool_(True))
    assert float(r) == pytest.approx(R.slack + R.collision)
    assert float(global_reward(R, jnp.float32(3.0), jnp.float32(5.0))) == pytest.approx(2.0 * R.coverage)


def test_goal_mask_keeps_frontier_cells_only():
    gm = np.zeros((M, M, 2), np.float32)
    gm[:, : M // 2, 1] = 1.0  # the left half is explored free; the right half unknown
    mask = np.asarray(goal_mask(CFG, _state(gm).maps)).reshape(CFG.nets.global_policy.grid, -1)
    g = mask.shape[1]
    cols = np.where(mask.any(0))[0]
    assert mask[:, cols].all() and len(cols) in (1, 2) and abs(cols.mean() - (g - 1) / 2) <= 0.5
    # Nothing explored: every cell is allowed.
    assert np.asarray(goal_mask(CFG, _state().maps)).all()
    # Sampled goals respect the mask, whatever the policy's logits.
    nets = Nets(CFG.nets)
    variables = nets.init(jax.random.PRNGKey(0))
    batch = jax.tree_util.tree_map(lambda x: jnp.stack([x] * 64), _state(gm))
    _, goal = decide_goals(CFG, nets, variables, batch, jax.random.PRNGKey(1))
    assert mask.reshape(-1)[np.asarray(goal.action)].all()
    # The randomgoal-any diagnostic lifts the mask: uniform goals over all 9 cells, 6 of them off the frontier.
    _, goal = decide_goals(CFG, nets, with_diagnostics(variables, random_goal=True, any_goal=True), batch,
                           jax.random.PRNGKey(1))
    assert np.asarray(goal.mask).all() and (~mask.reshape(-1)[np.asarray(goal.action)]).mean() > 0.5
    # The greedygoal diagnostic takes the most likely allowed goal: the same cell for every agent and key.
    _, goal = decide_goals(CFG, nets, with_diagnostics(variables, greedy_goal=True), batch, jax.random.PRNGKey(1))
    gp_in = global_input(CFG, _state(gm).maps)
    logits, _ = nets.global_policy.apply(variables["global_policy"], gp_in[None])
    best = int(np.argmax(np.where(mask.reshape(-1), np.asarray(logits[0]), -np.inf)))
    assert (np.asarray(goal.action) == best).all()


def _corridor(wall_col=None):
    """A 1.25 m wide east-west corridor (map rows 36-60, columns 4-91) explored free between explored walls, unknown
    beyond its open ends: frontier only at the ends, in goal cells 3 (west) and 5 (east) of the 3 x 3 goal grid;
    `wall_col` closes it with a wall there."""
    gm = np.zeros((M, M, 2), np.float32)
    gm[33:64, 2:94, 1] = 1.0
    gm[33:36, 2:94, 0] = gm[61:64, 2:94, 0] = 1.0
    gm[36:61, 2:4, 1] = gm[36:61, 92:94, 1] = 0.0  # open ends
    if wall_col is not None:
        gm[36:61, wall_col:wall_col + 2, 0] = 1.0
    return gm


def test_frontier_teacher_picks_the_goal_cell_of_the_nearest_frontier_by_path():
    def teach(gm, x, min_goal_m=1.0):
        maps = _state(gm, pose=(x, 0.0, 0.0)).maps  # map row 48, column 48 + x / 0.05
        return int(frontier_goal_index(CFG, maps, goal_mask(CFG, maps), min_goal_m))

    assert teach(_corridor(), 0.6) == 5  # column 60: the east end is 1.5 m away, the west end 2.8 m
    assert teach(_corridor(wall_col=70), 0.6) == 3  # east end walled off: nearest by path, not by line of sight
    assert teach(_corridor(), 1.8) == 3  # column 84: the east end is closer than 1 m, so the west one
    assert teach(_corridor(), 1.8, min_goal_m=0.0) == 5
    everything = np.zeros((M, M, 2), np.float32)
    everything[..., 1] = 1.0
    assert teach(everything, 0.0) == -1  # no frontier: no label
    boxed = _corridor(wall_col=70)
    boxed[36:61, 20:22, 0] = 1.0
    assert teach(boxed, 0.6) == -1  # both ends walled off: no reachable frontier
    # The teachergoal diagnostic decides by the teacher, whatever the policy's logits (this policy's own choices
    # differ in envs 1 and 2); without a label, the policy.
    nets = Nets(CFG.nets)
    variables = with_diagnostics(nets.init(jax.random.PRNGKey(0)), teacher_goal=True)
    states = [_state(_corridor(), pose=(0.6, 0.0, 0.0)), _state(_corridor(), pose=(1.8, 0.0, 0.0)),
              _state(_corridor(wall_col=70), pose=(0.6, 0.0, 0.0)), _state(everything)]
    batch = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *states)
    _, goal = decide_goals(CFG, nets, variables, batch, jax.random.PRNGKey(1))
    _, own = decide_goals(CFG, nets, with_diagnostics(variables), batch, jax.random.PRNGKey(1))
    assert np.asarray(goal.action)[:3].tolist() == [5, 3, 3] and int(goal.action[3]) == int(own.action[3])
    # With goal_point 'frontier' the chosen cell sends the planner to its frontier cell nearest by path (row 48 at
    # the open ends' first explored column), and to its centre where it holds no frontier.
    snap = dataclasses.replace(CFG, goal_point="frontier")
    decided, goal = decide_goals(snap, nets, variables, batch, jax.random.PRNGKey(1))
    np.testing.assert_array_equal(np.asarray(decided.goal_cell)[:3], [[48, 91], [48, 4], [48, 4]])
    assert np.asarray(decided.goal_cell)[3].tolist() == [int(x) for x in goal_cell_of(CFG, goal.action[3])]


def test_a_goal_held_until_arrival_ends_when_reached_or_its_frontier_is_gone():
    """`goal_until` 'arrival': the held goal is over once the robot is within GOAL_ARRIVAL_M of its goal point or
    its goal cell holds no frontier (not under the any_goal diagnostic, whose goals need hold none); the runtime's
    re-decision is tested in tests/test_deploy.py."""
    east = dict(goal_index=jnp.int32(5), goal_cell=jnp.asarray([48, 91], jnp.int32))  # the east end's frontier
    far = _state(_corridor(), pose=(0.6, 0.0, 0.0)).replace(**east)  # 1.6 m from it
    near = _state(_corridor(), pose=(2.0, 0.0, 0.0)).replace(**east)  # 0.18 m from it
    gone = _state(_corridor(), pose=(0.6, 0.0, 0.0)).replace(goal_index=jnp.int32(4),
                                                            goal_cell=jnp.asarray([48, 48], jnp.int32))
    assert not bool(goal_over(CFG, far)) and bool(goal_over(CFG, near)) and bool(goal_over(CFG, gone))
    any_goal = with_diagnostics({}, random_goal=True, any_goal=True)
    assert not bool(goal_over(CFG, gone, any_goal)) and bool(goal_over(CFG, near, any_goal))


def _policy_inputs(seed):
    """Tiny agent networks, a random camera image and an agent state with a short-term goal."""
    nets = Nets(CFG.nets)
    variables = nets.init(jax.random.key(seed))
    s = CFG.nets.local_policy.image_size
    rgb = jnp.asarray(np.random.default_rng(seed).integers(0, 255, (s, s, 3)), jnp.uint8)
    ast = _state().replace(h=jnp.zeros(CFG.nets.local_policy.hidden), stg_xy=jnp.asarray([0.7, 0.3], jnp.float32))
    return nets, variables, rgb, ast


def test_local_policy_step_input_is_held_at_the_training_horizon():
    """Past the training episodes' length the Local Policy sees the last trained step (its step embedding never saw
    later ones); the JAX agent and the robot runtime's rule agree."""
    nets, variables, rgb, ast = _policy_inputs(0)
    capped = dataclasses.replace(CFG, horizon=200)

    def record(cfg, t):
        _, new, rec = local_policy_step(cfg, nets, variables, rgb, ast.replace(t=jnp.int32(t)), jax.random.key(1))
        assert int(new.t) == t + 1  # the episode clock itself runs on
        return rec

    late, last, free = record(capped, 450), record(capped, 199), record(CFG, 450)
    assert int(late.t) == 199 and int(free.t) == 450
    np.testing.assert_array_equal(np.asarray(late.value), np.asarray(last.value))
    assert float(late.value) != float(free.value)  # the held step input is what changed the output
    assert [capped.policy_step(t) for t in (0, 199, 200, 450)] == [0, 199, 199, 199]
    assert CFG.policy_step(450) == 450


def test_greedy_action_takes_the_local_policys_mode():
    nets, variables, rgb, ast = _policy_inputs(1)

    def records(v):
        return [local_policy_step(CFG, nets, v, rgb, ast, jax.random.key(k))[2] for k in range(24)]

    greedy, sampled = records(with_diagnostics(variables, greedy_action=True)), records(with_diagnostics(variables))
    greedy_actions = {int(r.action) for r in greedy}
    assert len({int(r.action) for r in sampled}) > 1 and len(greedy_actions) == 1
    best = max(sampled, key=lambda r: float(r.logp))  # the mode: the action with the highest log-probability
    assert greedy_actions == {int(best.action)} and float(greedy[0].logp) == pytest.approx(float(best.logp), abs=1e-6)


def test_teacher_action_drives_by_the_planners_direction():
    """The teacheraction diagnostic takes the Local Policy's imitation label for the held short-term goal (turn
    towards it while it is more than the cone off, else forward) and the policy's own action while none is held."""
    nets, variables, rgb, ast = _policy_inputs(2)
    teach = with_diagnostics(variables, teacher_action=True)
    cone = np.radians(ImitationConfig().cone_deg)

    def act(v, bearing, valid=True, key=0):
        goal = jnp.asarray([np.cos(bearing), np.sin(bearing)], jnp.float32)  # 1 m away at `bearing` (heading 0)
        a = ast.replace(stg_xy=goal, stg_valid=jnp.bool_(valid))
        return int(local_policy_step(CFG, nets, v, rgb, a, jax.random.key(key))[0])

    bearings = [0.0, 0.8 * cone, 1.2 * cone, -1.2 * cone, 2.5, -2.5]
    assert [act(teach, b) for b in bearings] == [FORWARD, FORWARD, TURN_LEFT, TURN_RIGHT, TURN_LEFT, TURN_RIGHT]
    labels = teacher_actions(ImitationConfig(), jnp.asarray(bearings), jnp.ones(len(bearings), bool))
    assert np.asarray(labels).tolist() == [act(teach, b) for b in bearings]  # the training label, the same rule
    own = [act(with_diagnostics(variables), 1.2 * cone, key=k) for k in range(16)]
    assert [act(teach, 1.2 * cone, valid=False, key=k) for k in range(16)] == own and len(set(own)) > 1
    # The checkpoint's cone (`imitation.cone_deg` -> AgentConfig.teacher_cone_deg), not the default, sets the rule.
    wide = dataclasses.replace(CFG, teacher_cone_deg=2.0 * ImitationConfig().cone_deg)
    assert int(local_policy_step(wide, nets, teach, rgb, ast.replace(
        stg_xy=jnp.asarray([np.cos(1.2 * cone), np.sin(1.2 * cone)], jnp.float32), stg_valid=jnp.bool_(True)),
        jax.random.key(0))[0]) == FORWARD
    train_cfg = TrainConfig(imitation=ImitationConfig(cone_deg=25.0))
    assert agent_config(train_cfg).teacher_cone_deg == 25.0
    with pytest.raises(ValueError, match="teacher_cone_deg=0.0: must be in"):
        dataclasses.replace(CFG, teacher_cone_deg=0.0)


def test_pose_correction_is_bounded_and_gated():
    big = np.array([0.5, -0.5, 0.2], np.float32)
    np.testing.assert_allclose(bounded_correction(big), [CORRECTION_LIMIT[0], -CORRECTION_LIMIT[1],
                                                         CORRECTION_LIMIT[2]])
    np.testing.assert_allclose(np.asarray(bounded_correction(jnp.asarray(big))), bounded_correction(big))
    assert correction_weight("odometry", 1.0) == 0.0 and correction_weight("estimated", 0.0) == 1.0
    assert correction_weight("gated", 0.0) == 0.0 and correction_weight("gated", 1.0) == 1.0
    # An untrained estimator predicts no correction, and the gate starts closed.
    nets = Nets(CFG.nets)
    variables = nets.init(jax.random.PRNGKey(3))
    x = jax.random.uniform(jax.random.PRNGKey(4), (2, V, V, 2))
    np.testing.assert_array_equal(np.asarray(nets.pose.apply(variables["pose"], x, x[::-1])), 0.0)
    assert float(variables["pose_gate"]) == 0.0


def test_moving_average_forgets_a_false_obstacle():
    cfg = base.MapConfig(map_size=M, ego_size=V)
    assert cfg.register_mode == "avg"
    ego_fp = jnp.zeros((V, V, 2)).at[V // 2, :, :].set(1.0)  # a false wall seen once
    ego_free = jnp.zeros((V, V, 2)).at[..., 1].set(1.0)
    pose = jnp.zeros(3)
    cfg_max = dataclasses.replace(cfg, register_mode="max")
    avg = base.register(cfg, jnp.zeros((M, M, 2)), ego_fp, pose)
    mx = base.register(cfg_max, jnp.zeros((M, M, 2)), ego_fp, pose)
    for _ in range(8):
        avg = base.register(cfg, avg, ego_free, pose)
        mx = base.register(cfg_max, mx, ego_free, pose)
    assert float(jnp.max(avg[..., 0])) < 0.5 < float(jnp.max(mx[..., 0]))


def test_only_a_blocked_forward_move_is_a_collision(small_env, parity_room):
    from tvenet_jax.sim import actuation
    from tvenet_jax.sim.batch import make_params
    from tvenet_jax.sim.scene_loader import load_scene

    scene = load_scene(parity_room, capacity=small_env.cfg.max_geoms, robot=small_env.cfg.robot)
    params = make_params(scene, small_env.cfg, noise=actuation.locobot_noise(0.0))
    step = jax.jit(small_env.step)
    s = small_env.reset(params, jax.random.PRNGKey(0))
    pose = jnp.array([2.5 - small_env.cfg.robot.radius - 0.02, -1.6, 0.0], jnp.float32)  # touching wall_0
    s = s.replace(pose=pose, odom_pose=pose, qpos=s.qpos.at[:3].set(pose))
    assert bool(step(params, s, jnp.int32(FORWARD)).collided)
    assert not bool(step(params, s, jnp.int32(TURN_LEFT)).collided)


def test_goal_probe_maps_are_partial_views_labelled_by_the_teacher():
    """`train.probe_goals`: a sampled map is explored only near its start (the far room stays unknown), the robot
    stands on explored free floor, and every kept label is an allowed goal cell; a few probe steps lower the loss."""
    from train import probe_goals
    from tvenet_jax.maps.ground_truth import FREE, OCCUPIED, UNKNOWN

    gt = np.full((M, M), UNKNOWN, np.uint8)
    gt[10:-10, 10:-10] = OCCUPIED
    gt[12:-12, 12:-12] = FREE
    wall = gt[:, M // 2 - 1 : M // 2 + 1]
    wall[wall == FREE] = OCCUPIED
    gt[M // 2 - 4 : M // 2 + 4, M // 2 - 1 : M // 2 + 1] = FREE  # a door between two rooms
    ms = probe_goals.sample_maps(CFG, jnp.asarray(gt), jax.random.key(0), min_r=0.5, max_r=0.8)
    explored = np.asarray(ms.global_map[..., 1]) > 0.5
    assert 0 < explored.sum() < (gt == FREE).sum()
    i, j = np.asarray(base.world_to_cell_index(ms.pose[:2], CFG.maps.mapg))
    assert explored[i, j] and gt[i, j] == FREE
    assert not (np.asarray(ms.global_map[..., 0]) > 0.5)[~explored].any()  # obstacles only where explored
    views, mask, label = probe_goals.make_dataset(CFG, [jnp.asarray(gt)], jax.random.key(1), 16)
    assert views["4"].shape[-1] == 4 and views["5"].shape[-1] == 5 and len(label) >= 8
    assert mask[np.arange(len(label)), label].all()
    gp = dataclasses.replace(CFG.nets.global_policy, in_channels=5)
    r = probe_goals.train_probe(gp, views["5"], mask, label, (views["5"], mask, label), 60, 8, 3e-3, 0)
    assert r["loss_last"] < r["loss_first"]
