"""The TVENet agent (paper Fig. 2): Mapper → Global Policy → planner → Local Policy, for one env.

A step has two halves, so every decision sees the newest frame:
1. `perceive` (Mapper, eq. 7) folds the current observation into the maps: the visual encoder predicts the ego
   map from RGB; the pose estimator's correction of the odometry pose (bounded by the shared rule of
   `core.pose_rule`, applied when the trained gate says it beats odometry) gives the pose; the ego map is
   registered into the global map. It also books the held short-term goal (reached? path length so far).
2. Every `local_steps` steps `decide_goals` samples a long-term goal cell from the Global Policy over the G x G
   map view, masked to frontier cells of the agent's own map (goals outside the apartment are never useful).
3. `plan_and_act`: the planner (geodesic distance field) gives a short-term goal a fixed path length ahead, held
   until reached, a new long-term goal, or a timeout; the Local Policy (RGB, distance and angle to it, time, GRU
   state) samples the action.
Everything is jittable; the caller vmaps over envs. The evaluation's diagnostic variants (ground-truth ego maps
instead of the mapper's, a uniformly random global policy) are traced switches in the variables
(`with_diagnostics`), so every variant runs in one compiled program.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import flax.struct
import jax
import jax.numpy as jnp

from tvenet_jax.agents import base
from tvenet_jax.agents.frontier import frontier_cells, steer
from tvenet_jax.constants import NUM_ACTIONS, STOP
from tvenet_jax.core.config import AgentConfig, ImitationConfig  # noqa: F401  (AgentConfig re-exported)
from tvenet_jax.core.frames import cell_to_world
from tvenet_jax.core.grid import path_nearness
from tvenet_jax.core.localize import match_pose
from tvenet_jax.core.modes import (
    FRONTIER_MIN_GOAL_M,
    GOAL_ARRIVAL_M,
    GOAL_MASKS,  # noqa: F401  (re-exported)
    NEAR_PENALTY_M,
)
from tvenet_jax.core.pose_rule import bounded_correction, correction_weight
from tvenet_jax.maps.frames import compose, world_to_cell_index, wrap_angle
from tvenet_jax.maps.ground_truth import smooth_ego_map
from tvenet_jax.maps.registration import warp_ego_by_delta
from tvenet_jax.networks.factory import Nets  # noqa: F401  (re-exported)
from tvenet_jax.planning.distance_field import PlanStep, geodesic_distance, plan_step, planning_free_cells
from tvenet_jax.sim.env import EnvParams, EnvState


@flax.struct.dataclass
class TVENetState:
    """One env's agent state. maps base.MapState; prev_ego float32[V, V, 2] last predicted ego map; goal_cell
    int32[2] long-term goal (map cells); goal_index int32 the GP action; new_goal bool a long-term goal was just
    chosen; stg_xy float32[2] held short-term goal (map frame); stg_valid bool a short-term goal is held;
    stg_len float32 geodesic path length (m) from where it was set; stg_travelled float32 path driven since then
    (m); stg_age int32 steps held; h float32[H] local-policy GRU state; t int32 episode step."""

    maps: base.MapState
    prev_ego: jnp.ndarray
    goal_cell: jnp.ndarray
    goal_index: jnp.ndarray
    new_goal: jnp.ndarray
    stg_xy: jnp.ndarray
    stg_valid: jnp.ndarray
    stg_len: jnp.ndarray
    stg_travelled: jnp.ndarray
    stg_age: jnp.ndarray
    h: jnp.ndarray
    t: jnp.ndarray


@flax.struct.dataclass
class Percept:
    """What one `perceive` gives the training loops (one env). Mapper: ego_gt float32[V, V, 2] (smoothed
    ground-truth ego map), ego_pred float32[V, V, 2] the mapper's eval-mode prediction (the
    ground truth under the evaluation's `gt_map` switch, which skips the mapper), prev_warped float32[V, V, 2]
    (previous prediction warped by odometry), pose_pred float32[3] the bounded estimator correction. Local reward:
    reached bool (the held short-term goal was reached by this move), spl float32 (its SPL)."""

    ego_gt: jnp.ndarray
    ego_pred: jnp.ndarray
    prev_warped: jnp.ndarray
    pose_pred: jnp.ndarray
    reached: jnp.ndarray
    spl: jnp.ndarray


@flax.struct.dataclass
class ActRecord:
    """What one `plan_and_act` gives the Local Policy update (one env): rgb uint8[S, S, 3], rho, phi float32,
    t int32, h float32[H] (GRU state before the step), action int32, logp float32, value float32."""

    rgb: jnp.ndarray
    rho: jnp.ndarray
    phi: jnp.ndarray
    t: jnp.ndarray
    h: jnp.ndarray
    action: jnp.ndarray
    logp: jnp.ndarray
    value: jnp.ndarray


def init_state(cfg: AgentConfig, params: EnvParams, state: EnvState) -> TVENetState:
    v = cfg.maps.ego_size
    maps = base.init_map_state(cfg.maps, params, state)
    return TVENetState(
        maps=maps,
        prev_ego=jnp.zeros((v, v, 2), jnp.float32),
        goal_cell=jnp.full((2,), cfg.maps.map_size // 2, jnp.int32),
        goal_index=jnp.int32(0),
        new_goal=jnp.bool_(True),
        stg_xy=maps.pose[:2],
        stg_valid=jnp.bool_(False),
        stg_len=jnp.float32(0.0),
        stg_travelled=jnp.float32(0.0),
        stg_age=jnp.int32(0),
        h=jnp.zeros((cfg.nets.local_policy.hidden,), jnp.float32),
        t=jnp.int32(0),
    )


# ------------------------------------------------------------------------------------------ global policy


def global_input(cfg: AgentConfig, maps: base.MapState) -> jnp.ndarray:
    """The G x G x C view of the Global Policy: obstacles, explored, current position (a disk of
    `marker_radius` G cells, so it survives the policy's strided convolutions), visited, and with C = 5 the
    robot's nearness by path on the planner's grid (`core.grid.path_nearness`)."""
    gp = cfg.nets.global_policy
    m, g = cfg.maps.map_size, gp.map_size
    k = m // g
    occ = maps.global_map[..., 0] * (maps.global_map[..., 1] > 0.5)

    def pool(x, op):
        return op(x.reshape(g, k, g, k), axis=(1, 3))

    ij = world_to_cell_index(maps.pose[:2], cfg.maps.mapg).astype(jnp.float32) / k
    c = jnp.arange(g, dtype=jnp.float32) + 0.5
    d2 = (c[:, None] - ij[0] - 0.5) ** 2 + (c[None, :] - ij[1] - 0.5) ** 2
    here = (d2 <= cfg.marker_radius**2).astype(jnp.float32)
    channels = [pool(occ, jnp.max), pool(maps.global_map[..., 1], jnp.mean), here, pool(maps.visited, jnp.max)]
    if gp.distance_channel:
        channels.append(path_nearness(robot_distance_m(cfg, maps), cfg.planner_downsample, m, g, gp.distance_scale_m))
    return jnp.stack(channels, axis=-1)


def robot_distance_m(cfg: AgentConfig, maps: base.MapState) -> jnp.ndarray:
    """float32[P, P] path length (metres) from the robot to every cell of the planner's grid on its own map
    (inf where unreachable), the field the planner and the goal teacher use."""
    k = cfg.planner_downsample
    free, start = planning_free_cells(maps.global_map, maps.pose, cfg.maps.mapg, cfg.robot_radius, k)
    iters = cfg.planner_iters or free.shape[0] * free.shape[1]
    return geodesic_distance(free, start, iters) * (cfg.maps.res * k)


def goal_frontier(cfg: AgentConfig, maps: base.MapState) -> jnp.ndarray:
    """bool[M, M] the map cells that make a goal cell worth choosing: explored free cells next to unexplored space."""
    return frontier_cells(maps.global_map, 1, cfg.frontier_min_unknown, 1)


def goal_cell_span(cfg: AgentConfig) -> jnp.ndarray:
    """int32[M] the goal-grid row (or column) of each map row (or column): goal cell (r, c) spans map rows
    [r * M / grid, (r + 1) * M / grid)."""
    m = cfg.maps.map_size
    return (jnp.arange(m) * cfg.nets.global_policy.grid) // m


def goal_mask(cfg: AgentConfig, maps: base.MapState) -> jnp.ndarray:
    """bool[grid * grid] long-term goal cells the agent may choose: those holding frontier of its map
    (`goal_frontier`), or every cell while there is none or `goal_mask` is 'none'."""
    grid = cfg.nets.global_policy.grid
    if cfg.goal_mask == "none":
        return jnp.ones(grid * grid, bool)
    m = cfg.maps.map_size
    frontier = goal_frontier(cfg, maps)
    idx = goal_cell_span(cfg)  # pool by cell-centre membership
    rows = jnp.zeros((grid, m), bool).at[idx, jnp.arange(m)].set(True)
    pooled = (rows.astype(jnp.float32) @ frontier.astype(jnp.float32) @ rows.T.astype(jnp.float32)) > 0
    mask = pooled.reshape(-1)
    return jnp.where(jnp.any(mask), mask, True)


def goal_cell_of(cfg: AgentConfig, index) -> jnp.ndarray:
    grid = cfg.nets.global_policy.grid
    cell = cfg.maps.map_size / grid
    return jnp.stack([(index // grid + 0.5) * cell, (index % grid + 0.5) * cell]).astype(jnp.int32)


def frontier_cost(cfg: AgentConfig, maps: base.MapState, min_goal_m: float = FRONTIER_MIN_GOAL_M) -> jnp.ndarray:
    """float32[M, M] path length (metres, on the planner's grid) from the robot to every frontier cell of its map
    (`goal_frontier`; inf elsewhere and where unreachable), + NEAR_PENALTY_M for those nearer than `min_goal_m`:
    how the teacher and the 'frontier' goal point rank frontier cells."""
    m, k = cfg.maps.map_size, cfg.planner_downsample
    dist = robot_distance_m(cfg, maps)
    dist = jnp.repeat(jnp.repeat(dist, k, axis=0), k, axis=1)[:m, :m]  # at map resolution
    cost = jnp.where(goal_frontier(cfg, maps), dist, jnp.inf)
    return jnp.where(cost < min_goal_m, cost + NEAR_PENALTY_M, cost)


def frontier_goal_index(cfg: AgentConfig, maps: base.MapState, mask, min_goal_m: float = FRONTIER_MIN_GOAL_M):
    """int32[] the Global Policy's teacher (`ImitationConfig.global_coef`, the `teachergoal` diagnostic) for one
    env: among the goal cells `mask` bool[grid^2] allows, the goal-grid index (row-major, as the logits) of the one
    holding the frontier cell nearest to the robot by path (`frontier_cost`), preferring frontier cells at least
    `min_goal_m` away; -1 where no frontier cell is reachable.

    Classical frontier exploration (`agents.frontier`) drives to the frontier it reaches soonest, so this label
    lets the global PPO loss start from its choices (an imitation term, as the Local Policy's) and hand over to
    eq. 14's coverage reward as its weight decays. `mask` keeps the label among the cells the policy may choose
    (a label outside would cost the masked logit's -1e9 in the cross-entropy)."""
    return nearest_goal_cell(cfg, frontier_cost(cfg, maps, min_goal_m), mask)


def nearest_goal_cell(cfg: AgentConfig, cost, mask):
    """`frontier_goal_index` from a `frontier_cost` float32[M, M] already computed."""
    grid = cfg.nets.global_policy.grid
    idx = goal_cell_span(cfg)
    cell = (idx[:, None] * grid + idx[None, :]).reshape(-1)
    per_cell = jax.ops.segment_min(cost.reshape(-1), cell, num_segments=grid * grid)
    per_cell = jnp.where(mask, per_cell, jnp.inf)
    best = jnp.argmin(per_cell)
    return jnp.where(jnp.isfinite(per_cell[best]), best, -1).astype(jnp.int32)


def frontier_point(cfg: AgentConfig, cost, index) -> jnp.ndarray:
    """int32[2] the map cell a long-term goal `index` drives to with `goal_point` 'frontier': the cheapest frontier
    cell inside goal cell `index` by `cost` float32[M, M] (`frontier_cost`), or the goal cell's centre
    (`goal_cell_of`, the paper's goal) where it holds no reachable frontier."""
    grid, m = cfg.nets.global_policy.grid, cfg.maps.map_size
    span = goal_cell_span(cfg)
    inside = (span[:, None] == index // grid) & (span[None, :] == index % grid)
    c = jnp.where(inside, cost, jnp.inf).reshape(-1)
    best = jnp.argmin(c)
    return jnp.where(jnp.isfinite(c[best]), jnp.stack([best // m, best % m]).astype(jnp.int32),
                     goal_cell_of(cfg, index))


def goal_over(cfg: AgentConfig, agent_state: TVENetState, variables=None) -> jnp.ndarray:
    """bool[] whether the held long-term goal is over before its period (`goal_until` 'arrival', one env): the
    robot is within GOAL_ARRIVAL_M of the goal point, or, under the frontier goal mask, the goal cell holds no
    frontier of its map any more (not with the `any_goal` diagnostic, whose goals need not hold frontier)."""
    xy = cell_to_world(agent_state.goal_cell, cfg.maps.mapg)
    arrived = jnp.linalg.norm(xy - agent_state.maps.pose[:2]) < GOAL_ARRIVAL_M
    gone = ~goal_mask(cfg, agent_state.maps)[agent_state.goal_index] & ~_switch(variables or {}, "any_goal")
    return arrived | gone


def masked_logits(logits, mask):
    return jnp.where(mask, logits, -1e9)


@flax.struct.dataclass
class GoalDecision:
    """A Global Policy step for a batch: input float32[B, G, G, 4], mask bool[B, grid^2] allowed goal cells,
    action int32[B] (goal cell index), logp and value float32[B]."""

    input: jnp.ndarray
    mask: jnp.ndarray
    action: jnp.ndarray
    logp: jnp.ndarray
    value: jnp.ndarray


@jax.named_scope("global_policy")  # names its ops in profiles (bench.trace_top)
def decide_goals(
    cfg: AgentConfig, nets: Nets, variables, agent_state: TVENetState, key
) -> tuple[TVENetState, GoalDecision]:
    """Sample long-term goals for a batch of agents (leading axis B) from the (masked) Global Policy."""
    gp_in = jax.vmap(lambda m: global_input(cfg, m))(agent_state.maps)
    mask = jax.vmap(lambda m: goal_mask(cfg, m))(agent_state.maps)
    logits, value = nets.global_policy.apply(variables["global_policy"], gp_in)
    random = _switch(variables, "random_goal")
    mask = mask | _switch(variables, "any_goal")
    logits = masked_logits(jnp.where(random, 0.0, logits), mask)
    # Its own draw: with the same key, Gumbel-max on near-uniform logits would mostly repeat the policy's choice.
    index = jax.random.categorical(jnp.where(random, jax.random.fold_in(key, 1), key), logits).astype(jnp.int32)
    greedy = _switch(variables, "greedy_goal") & ~random
    index = jnp.where(greedy, jnp.argmax(logits, axis=-1).astype(jnp.int32), index)

    def costs():  # the robot's wavefront: computed once for the frontier point and the teacher
        return jax.vmap(lambda m: frontier_cost(cfg, m, FRONTIER_MIN_GOAL_M))(agent_state.maps)

    cost = costs() if cfg.goal_point == "frontier" else None
    if "teacher_goal" in variables.get("diagnostics", {}):  # a branch: the teacher's wavefront only when switched on
        def teach():
            return jax.vmap(lambda c, a: nearest_goal_cell(cfg, c, a))(costs() if cost is None else cost, mask)

        teacher = jax.lax.cond(_switch(variables, "teacher_goal"), teach, lambda: jnp.full_like(index, -1))
        index = jnp.where(teacher >= 0, teacher, index)
    logp = jnp.take_along_axis(jax.nn.log_softmax(logits), index[:, None], axis=-1)[:, 0]
    if cost is not None:
        cells = jax.vmap(lambda c, i: frontier_point(cfg, c, i))(cost, index)
    else:
        cells = jax.vmap(lambda i: goal_cell_of(cfg, i))(index)
    agent_state = agent_state.replace(goal_index=index, goal_cell=cells, new_goal=jnp.ones_like(agent_state.new_goal))
    return agent_state, GoalDecision(input=gp_in, mask=mask, action=index, logp=logp, value=value)


# ---------------------------------------------------------------------------------------------- mapper


def with_diagnostics(variables, gt_map: bool = False, random_goal: bool = False, any_goal: bool = False,
                     greedy_goal: bool = False, greedy_action: bool = False, teacher_goal: bool = False,
                     teacher_action: bool = False) -> dict:
    """Agent variables with the evaluation switches set: `gt_map` registers the ground-truth ego map instead of
    the mapper's (isolates the policies), `random_goal` draws long-term goals uniformly among the allowed cells
    (isolates the Global Policy), `any_goal` allows every goal cell (lifts the frontier mask; with `random_goal`:
    a random global policy over the whole map), `greedy_goal` takes the Global Policy's most likely allowed goal
    instead of a sample (its mode; ignored with `random_goal`), `greedy_action` the Local Policy's most likely
    action, `teacher_goal` the frontier teacher's goal cell (`frontier_goal_index`; the policy's own choice where
    the teacher has none), `teacher_action` the Local Policy's teacher's action (`teacher_action`: the planner's
    direction to the short-term goal, while one is held). They are traced, so all variants share one compiled
    rollout."""
    flags = {"gt_map": gt_map, "random_goal": random_goal, "any_goal": any_goal, "greedy_goal": greedy_goal,
             "greedy_action": greedy_action, "teacher_goal": teacher_goal, "teacher_action": teacher_action}
    return {**variables, "diagnostics": {k: jnp.float32(v) for k, v in flags.items()}}


def _switch(variables, name: str):
    return variables.get("diagnostics", {}).get(name, jnp.float32(0.0)) > 0.5



@jax.named_scope("mapper")  # names its ops in profiles (bench.trace_top)
def perceive(cfg: AgentConfig, nets: Nets, variables, params: EnvParams, state: EnvState, agent_state: TVENetState):
    """Mapper step (eq. 7), ground-truth bookkeeping and the held short-term goal's arrival. Returns
    (agent_state, Percept)."""
    rgb = state.obs.rgb.astype(jnp.float32)[None] / 255.0
    raw_gt = base.gt_ego_map(cfg.maps, state, cfg.cam_forward, cfg.far)  # one projection: coverage and targets
    ego_gt = smooth_ego_map(raw_gt)
    if "diagnostics" in variables:  # evaluation variants: the gt_map switch skips the mapper (ego_pred = ego_gt)
        # One scalar for the whole batch (weights are not vmapped), so the cond stays a branch under vmap.
        ego_pred = jax.lax.cond(_switch(variables, "gt_map"), lambda: ego_gt,
                                lambda: nets.mapper.apply(variables["mapper"], rgb).probs[0])
        ego = ego_pred
    else:
        ego = ego_pred = nets.mapper.apply(variables["mapper"], rgb).probs[0]
    delta = state.obs.odom_delta
    prev_warped = warp_ego_by_delta(agent_state.prev_ego, delta, cfg.maps.ego)
    correction = bounded_correction(nets.pose.apply(variables["pose"], ego[None], prev_warped[None])[0])
    weight = correction_weight(cfg.register_pose, variables.get("pose_gate", jnp.float32(0.0)))
    first = agent_state.t == 0
    pose_est = compose(compose(agent_state.maps.pose, delta), weight * correction)
    if cfg.localize.enabled:  # map matching against the map so far (the first step keeps the start pose below)
        pose_est = match_pose(agent_state.maps.global_map, ego, pose_est, cfg.maps.mapg, cfg.maps.ego, cfg.localize)
    pose_est = jnp.where(first, agent_state.maps.pose, pose_est)
    gmap = base.register(cfg.maps, agent_state.maps.global_map, ego, pose_est)
    maps = base.mark_visited(cfg.maps, agent_state.maps.replace(global_map=gmap, pose=pose_est))
    maps = base.update_ground_truth(cfg.maps, maps, params, state, raw_gt)
    agent_state, reached, spl = track_short_term_goal(cfg, agent_state, pose_est[:2], first)
    agent_state = agent_state.replace(maps=maps, prev_ego=ego)
    return agent_state, Percept(ego_gt=ego_gt, ego_pred=ego_pred, prev_warped=prev_warped, pose_pred=correction,
                        reached=reached, spl=spl)


def track_short_term_goal(cfg: AgentConfig, agent_state: TVENetState, new_xy, first=False):
    """Book a move of the agent from `agent_state.maps.pose` to new_xy float[2] against its held short-term goal:
    the path driven since the goal was set grows, and the goal counts as reached (once: it is then dropped) when
    the agent ends within `success_radius` of it. Returns (agent_state, reached bool, spl float32 = l / max(l, p),
    eq. 13)."""
    travelled = agent_state.stg_travelled + jnp.linalg.norm(new_xy - agent_state.maps.pose[:2])
    near = jnp.linalg.norm(agent_state.stg_xy - new_xy) < cfg.success_radius
    reached = agent_state.stg_valid & ~jnp.asarray(first, bool) & near
    spl = agent_state.stg_len / jnp.maximum(jnp.maximum(agent_state.stg_len, travelled), 1e-6)
    return agent_state.replace(stg_travelled=travelled, stg_valid=agent_state.stg_valid & ~reached), reached, spl


# -------------------------------------------------------------------------------------- planner + local


def goal_polar(pose, goal_xy):
    """Distance rho and bearing phi (relative to the heading) from pose (x, y, yaw) to goal_xy."""
    d = goal_xy - pose[:2]
    return jnp.linalg.norm(d), wrap_angle(jnp.arctan2(d[1], d[0]) - pose[2])


@jax.named_scope("planner")  # names its ops in profiles (bench.trace_top)
def plan(cfg: AgentConfig, agent_state: TVENetState) -> tuple[TVENetState, PlanStep]:
    """Plan on the agent's map to its long-term goal and update the held short-term goal: a new one when none
    is held, the last was reached, a new long-term goal was chosen, or it has been held `stg_timeout` steps."""
    p = plan_step(
        agent_state.maps.global_map, agent_state.maps.pose, agent_state.goal_cell, cfg.maps.mapg, cfg.robot_radius,
        cfg.step_m, cfg.planner_downsample, cfg.planner_iters or None,
    )
    replan = ~agent_state.stg_valid | agent_state.new_goal | (agent_state.stg_age >= cfg.stg_timeout)
    pick = lambda new, old: jnp.where(replan, new, old)  # noqa: E731
    agent_state = agent_state.replace(
        stg_xy=pick(p.stg_xy, agent_state.stg_xy),
        stg_valid=pick(p.found & (p.stg_dist_m > 0), agent_state.stg_valid),
        stg_len=pick(p.stg_dist_m, agent_state.stg_len),
        stg_travelled=pick(jnp.float32(0.0), agent_state.stg_travelled),
        stg_age=jnp.where(replan, 0, agent_state.stg_age + 1),
        new_goal=jnp.bool_(False),
    )
    return agent_state, p


@jax.named_scope("local_policy")  # names its ops in profiles (bench.trace_top)
def local_policy_step(cfg: AgentConfig, nets: Nets, variables, rgb, agent_state: TVENetState, key):
    """Local Policy on the held short-term goal. Returns (action, agent_state, ActRecord)."""
    rho, phi = goal_polar(agent_state.maps.pose, agent_state.stg_xy)
    t = agent_state.t if cfg.horizon <= 0 else jnp.minimum(agent_state.t, cfg.horizon - 1)  # cfg.policy_step, traced
    logits, value, h = nets.local_policy.apply(
        variables["local_policy"], rgb.astype(jnp.float32)[None] / 255.0, rho[None], phi[None], t[None],
        agent_state.h[None],
    )
    logits = mask_actions(logits[0], cfg.allow_stop)
    action = jax.random.categorical(key, logits).astype(jnp.int32)
    action = jnp.where(_switch(variables, "greedy_action"), jnp.argmax(logits).astype(jnp.int32), action)
    teach = _switch(variables, "teacher_action") & agent_state.stg_valid
    action = jnp.where(teach, teacher_action(phi, cfg.teacher_cone_deg), action)
    logp = jax.nn.log_softmax(logits)[action]
    record = ActRecord(rgb=rgb, rho=rho, phi=phi, t=t, h=agent_state.h, action=action, logp=logp,
                       value=value[0])
    return action, agent_state.replace(h=h[0], t=agent_state.t + 1), record


def teacher_action(phi, cone_deg: float = ImitationConfig.cone_deg) -> jnp.ndarray:
    """int32 of phi's shape: the Local Policy's imitation rule for a short-term goal at bearing phi (rad): turn
    towards it while |phi| exceeds `cone_deg`, else FORWARD (the frontier agent's controller). Its labels in
    `training.imitation`; the teacheraction diagnostic at the checkpoint's cone, `AgentConfig.teacher_cone_deg`."""
    return steer(phi, math.radians(cone_deg))


def plan_and_act(cfg: AgentConfig, nets: Nets, variables, state: EnvState, agent_state: TVENetState, key):
    """Planner and Local Policy for one env whose current observation `perceive` has folded in. Returns
    (action, agent_state, ActRecord, PlanStep)."""
    agent_state, p = plan(cfg, agent_state)
    action, agent_state, record = local_policy_step(cfg, nets, variables, state.obs.rgb, agent_state, key)
    return action, agent_state, record, p


def mask_actions(logits, allow_stop: bool):
    if allow_stop:
        return logits
    return jnp.where(jnp.arange(NUM_ACTIONS) == STOP, -1e9, logits)


# ------------------------------------------------------------------------------------ evaluation wrapper


@dataclasses.dataclass(frozen=True)
class TVENetAgent:
    """The TVENet agent behind the `Agent` protocol (agents/base.py), for `train.evaluate` and rollouts."""

    cfg: AgentConfig
    nets: Nets
    variables: Any
    name: str = dataclasses.field(default="tvenet", compare=False)  # a label: equal agents share programs

    def init(self, params: EnvParams, state: EnvState, key) -> TVENetState:
        del key
        return init_state(self.cfg, params, state)

    def act(self, params: EnvParams, state: EnvState, agent_state: TVENetState, key, step=None):
        k_goal, k_act = jax.random.split(key)
        agent_state, _ = perceive(self.cfg, self.nets, self.variables, params, state, agent_state)

        def decide(ast):
            decided, _ = decide_goals(self.cfg, self.nets, self.variables, jax.tree_util.tree_map(
                lambda x: x[None], ast), k_goal)
            return jax.tree_util.tree_map(lambda x: x[0], decided)

        if step is None or self.cfg.goal_until == "arrival":  # per-env clocks: evaluate and select
            now = (agent_state.t % self.cfg.local_steps) == 0
            if self.cfg.goal_until == "arrival":  # decided every step and selected: the Global Policy (and with
                now = now | goal_over(self.cfg, agent_state, self.variables)  # it any wavefront) runs each step
            agent_state = jax.tree_util.tree_map(lambda new, old: jnp.where(now, new, old), decide(agent_state),
                                                 agent_state)
        else:  # the batch's clock: a branch, so the Global Policy runs on 1 step in local_steps
            agent_state = jax.lax.cond(step % self.cfg.local_steps == 0, decide, lambda ast: ast, agent_state)
        action, agent_state, _, _ = plan_and_act(self.cfg, self.nets, self.variables, state, agent_state, k_act)
        return action, agent_state
