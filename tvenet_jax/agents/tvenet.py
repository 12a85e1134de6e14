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
from typing import Any

import flax.struct
import jax
import jax.numpy as jnp

from tvenet_jax.agents import base
from tvenet_jax.agents.frontier import frontier_cells
from tvenet_jax.constants import NUM_ACTIONS, STOP
from tvenet_jax.core.modes import GOAL_MASKS  # noqa: F401  (re-exported for the config)
from tvenet_jax.core.pose_rule import bounded_correction, correction_weight
from tvenet_jax.maps.frames import compose, world_to_cell_index, wrap_angle
from tvenet_jax.maps.ground_truth import smooth_ego_map
from tvenet_jax.maps.registration import warp_ego_by_delta
from tvenet_jax.networks.factory import NetworksConfig, make_mapper
from tvenet_jax.networks.global_policy import make_global_policy
from tvenet_jax.networks.local_policy import make_local_policy
from tvenet_jax.networks.pose import make_pose
from tvenet_jax.planning.distance_field import PlanStep, plan_step
from tvenet_jax.sim.env import EnvParams, EnvState


@dataclasses.dataclass(frozen=True)
class AgentConfig:
    """Static agent settings (a view of TrainConfig). `goal_mask`: 'frontier' restricts long-term goals to goal
    cells holding frontier of the agent's map (all cells while it has none), 'none' allows every cell."""

    maps: base.MapConfig
    nets: NetworksConfig
    local_steps: int = 25
    planner_downsample: int = 4
    planner_iters: int = 0
    step_m: float = 0.5
    robot_radius: float = 0.12
    allow_stop: bool = False
    register_pose: str = "gated"
    cam_forward: float = 0.05
    far: float = 10.0
    success_radius: float = 0.25
    stg_timeout: int = 12
    goal_mask: str = "frontier"
    frontier_min_unknown: int = 8
    marker_radius: float = 2.0  # agent position marker radius in G cells


class Nets:
    """The four networks of the agent, built from a NetworksConfig."""

    def __init__(self, cfg: NetworksConfig):
        self.mapper = make_mapper(cfg.mapper)
        self.pose = make_pose(cfg.pose)
        self.global_policy = make_global_policy(cfg.global_policy)
        self.local_policy = make_local_policy(cfg.local_policy)

    def init(self, key) -> dict:
        """Variables of the agent; `pose_gate` float32 (1 once the pose estimator beats odometry on fresh frames)."""
        k = jax.random.split(key, 4)
        return {
            "mapper": self.mapper.init(k[0]),
            "pose": self.pose.init(k[1]),
            "global_policy": self.global_policy.init(k[2]),
            "local_policy": self.local_policy.init(k[3]),
            "pose_gate": jnp.float32(0.0),
        }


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
    ground-truth ego map), ego_pred float32[V, V, 2] the mapper's eval-mode prediction, prev_warped float32[V, V, 2]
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
    """The G x G x 4 view of the Global Policy: obstacles, explored, current position (a disk of
    `marker_radius` G cells, so it survives the policy's strided convolutions), visited."""
    m, g = cfg.maps.map_size, cfg.nets.global_policy.map_size
    k = m // g
    occ = maps.global_map[..., 0] * (maps.global_map[..., 1] > 0.5)

    def pool(x, op):
        return op(x.reshape(g, k, g, k), axis=(1, 3))

    ij = world_to_cell_index(maps.pose[:2], cfg.maps.mapg).astype(jnp.float32) / k
    c = jnp.arange(g, dtype=jnp.float32) + 0.5
    d2 = (c[:, None] - ij[0] - 0.5) ** 2 + (c[None, :] - ij[1] - 0.5) ** 2
    here = (d2 <= cfg.marker_radius**2).astype(jnp.float32)
    return jnp.stack(
        [pool(occ, jnp.max), pool(maps.global_map[..., 1], jnp.mean), here, pool(maps.visited, jnp.max)], axis=-1
    )


def goal_mask(cfg: AgentConfig, maps: base.MapState) -> jnp.ndarray:
    """bool[grid * grid] long-term goal cells the agent may choose: those holding frontier of its map (explored
    free cells next to unexplored space), or every cell while there is none or `goal_mask` is 'none'."""
    grid = cfg.nets.global_policy.grid
    if cfg.goal_mask == "none":
        return jnp.ones(grid * grid, bool)
    m = cfg.maps.map_size
    frontier = frontier_cells(maps.global_map, 1, cfg.frontier_min_unknown, 1)
    # goal cell (r, c) spans map rows [r * m / grid, (r + 1) * m / grid): pool by cell-centre membership
    idx = (jnp.arange(m) * grid) // m
    rows = jnp.zeros((grid, m), bool).at[idx, jnp.arange(m)].set(True)
    pooled = (rows.astype(jnp.float32) @ frontier.astype(jnp.float32) @ rows.T.astype(jnp.float32)) > 0
    mask = pooled.reshape(-1)
    return jnp.where(jnp.any(mask), mask, True)


def goal_cell_of(cfg: AgentConfig, index) -> jnp.ndarray:
    grid = cfg.nets.global_policy.grid
    cell = cfg.maps.map_size / grid
    return jnp.stack([(index // grid + 0.5) * cell, (index % grid + 0.5) * cell]).astype(jnp.int32)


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


def decide_goals(cfg: AgentConfig, nets: Nets, variables, ast: TVENetState, key) -> tuple[TVENetState, GoalDecision]:
    """Sample long-term goals for a batch of agents (leading axis B) from the (masked) Global Policy."""
    gp_in = jax.vmap(lambda m: global_input(cfg, m))(ast.maps)
    mask = jax.vmap(lambda m: goal_mask(cfg, m))(ast.maps)
    logits, value = nets.global_policy.apply(variables["global_policy"], gp_in)
    random = _switch(variables, "random_goal")
    logits = masked_logits(jnp.where(random, 0.0, logits), mask)
    # Its own draw: with the same key, Gumbel-max on near-uniform logits would mostly repeat the policy's choice.
    index = jax.random.categorical(jnp.where(random, jax.random.fold_in(key, 1), key), logits).astype(jnp.int32)
    logp = jnp.take_along_axis(jax.nn.log_softmax(logits), index[:, None], axis=-1)[:, 0]
    cells = jax.vmap(lambda i: goal_cell_of(cfg, i))(index)
    ast = ast.replace(goal_index=index, goal_cell=cells, new_goal=jnp.ones_like(ast.new_goal))
    return ast, GoalDecision(input=gp_in, mask=mask, action=index, logp=logp, value=value)


# ---------------------------------------------------------------------------------------------- mapper


DIAGNOSTICS = ("gt_map", "random_goal")


def with_diagnostics(variables, gt_map: bool = False, random_goal: bool = False) -> dict:
    """Agent variables with the evaluation switches set: `gt_map` registers the ground-truth ego map instead of
    the mapper's (isolates the policies), `random_goal` draws long-term goals uniformly among the allowed cells
    (isolates the Global Policy). They are traced, so all variants share one compiled rollout."""
    return {**variables, "diagnostics": {"gt_map": jnp.float32(gt_map), "random_goal": jnp.float32(random_goal)}}


def _switch(variables, name: str):
    return variables.get("diagnostics", {}).get(name, jnp.float32(0.0)) > 0.5



def perceive(cfg: AgentConfig, nets: Nets, variables, params: EnvParams, state: EnvState, ast: TVENetState):
    """Mapper step (eq. 7), ground-truth bookkeeping and the held short-term goal's arrival. Returns
    (ast, Percept)."""
    rgb = state.obs.rgb.astype(jnp.float32)[None] / 255.0
    raw_gt = base.gt_ego_map(cfg.maps, state, cfg.cam_forward, cfg.far)  # one projection: coverage and targets
    ego_gt = smooth_ego_map(raw_gt)
    ego_pred = nets.mapper.apply(variables["mapper"], rgb).probs[0]
    ego = jnp.where(_switch(variables, "gt_map"), ego_gt, ego_pred)
    delta = state.obs.odom_delta
    prev_warped = warp_ego_by_delta(ast.prev_ego, delta, cfg.maps.ego)
    correction = bounded_correction(nets.pose.apply(variables["pose"], ego[None], prev_warped[None])[0])
    weight = correction_weight(cfg.register_pose, variables.get("pose_gate", jnp.float32(0.0)))
    first = ast.t == 0
    pose_est = compose(compose(ast.maps.pose, delta), weight * correction)
    pose_est = jnp.where(first, ast.maps.pose, pose_est)
    gmap = cfg.maps.register(ast.maps.global_map, ego, pose_est)
    maps = base.mark_visited(cfg.maps, ast.maps.replace(global_map=gmap, pose=pose_est))
    maps = base.update_ground_truth(cfg.maps, maps, params, state, raw_gt)
    ast, reached, spl = track_short_term_goal(cfg, ast, pose_est[:2], first)
    ast = ast.replace(maps=maps, prev_ego=ego)
    return ast, Percept(ego_gt=ego_gt, ego_pred=ego_pred, prev_warped=prev_warped, pose_pred=correction,
                        reached=reached, spl=spl)


def track_short_term_goal(cfg: AgentConfig, ast: TVENetState, new_xy, first=False):
    """Book a move of the agent from `ast.maps.pose` to new_xy float[2] against its held short-term goal: the
    path driven since the goal was set grows, and the goal counts as reached (once: it is then dropped) when the
    agent ends within `success_radius` of it. Returns (ast, reached bool, spl float32 = l / max(l, p), eq. 13)."""
    travelled = ast.stg_travelled + jnp.linalg.norm(new_xy - ast.maps.pose[:2])
    reached = ast.stg_valid & ~jnp.asarray(first, bool) & (jnp.linalg.norm(ast.stg_xy - new_xy) < cfg.success_radius)
    spl = ast.stg_len / jnp.maximum(jnp.maximum(ast.stg_len, travelled), 1e-6)
    return ast.replace(stg_travelled=travelled, stg_valid=ast.stg_valid & ~reached), reached, spl


# -------------------------------------------------------------------------------------- planner + local


def goal_polar(pose, goal_xy):
    """Distance rho and bearing phi (relative to the heading) from pose (x, y, yaw) to goal_xy."""
    d = goal_xy - pose[:2]
    return jnp.linalg.norm(d), wrap_angle(jnp.arctan2(d[1], d[0]) - pose[2])


def plan(cfg: AgentConfig, ast: TVENetState) -> tuple[TVENetState, PlanStep]:
    """Plan on the agent's map to its long-term goal and update the held short-term goal: a new one when none
    is held, the last was reached, a new long-term goal was chosen, or it has been held `stg_timeout` steps."""
    p = plan_step(
        ast.maps.global_map, ast.maps.pose, ast.goal_cell, cfg.maps.mapg, cfg.robot_radius, cfg.step_m,
        cfg.planner_downsample, cfg.planner_iters or None,
    )
    replan = ~ast.stg_valid | ast.new_goal | (ast.stg_age >= cfg.stg_timeout)
    pick = lambda new, old: jnp.where(replan, new, old)  # noqa: E731
    ast = ast.replace(
        stg_xy=pick(p.stg_xy, ast.stg_xy),
        stg_valid=pick(p.found & (p.stg_dist_m > 0), ast.stg_valid),
        stg_len=pick(p.stg_dist_m, ast.stg_len),
        stg_travelled=pick(jnp.float32(0.0), ast.stg_travelled),
        stg_age=jnp.where(replan, 0, ast.stg_age + 1),
        new_goal=jnp.bool_(False),
    )
    return ast, p


def local_policy_step(cfg: AgentConfig, nets: Nets, variables, rgb, ast: TVENetState, key):
    """Local Policy on the held short-term goal. Returns (action, ast, ActRecord)."""
    rho, phi = goal_polar(ast.maps.pose, ast.stg_xy)
    logits, value, h = nets.local_policy.apply(
        variables["local_policy"], rgb.astype(jnp.float32)[None] / 255.0, rho[None], phi[None], ast.t[None], ast.h[None]
    )
    logits = mask_actions(logits[0], cfg.allow_stop)
    action = jax.random.categorical(key, logits).astype(jnp.int32)
    logp = jax.nn.log_softmax(logits)[action]
    record = ActRecord(rgb=rgb, rho=rho, phi=phi, t=ast.t, h=ast.h, action=action, logp=logp, value=value[0])
    return action, ast.replace(h=h[0], t=ast.t + 1), record


def plan_and_act(cfg: AgentConfig, nets: Nets, variables, state: EnvState, ast: TVENetState, key):
    """Planner and Local Policy for one env whose current observation `perceive` has folded in. Returns
    (action, ast, ActRecord, PlanStep)."""
    ast, p = plan(cfg, ast)
    action, ast, record = local_policy_step(cfg, nets, variables, state.obs.rgb, ast, key)
    return action, ast, record, p


def mask_actions(logits, allow_stop: bool):
    if allow_stop:
        return logits
    return jnp.where(jnp.arange(NUM_ACTIONS) == STOP, -1e9, logits)


# ------------------------------------------------------------------------------------ evaluation wrapper


@dataclasses.dataclass(frozen=True)
class TVENetAgent:
    """The TVENet agent behind the `Agent` protocol (agents/base.py), for `train.evaluate` and rollouts."""

    cfg: AgentConfig
    nets: Any
    variables: Any
    name: str = "tvenet"

    def init(self, params: EnvParams, state: EnvState, key) -> TVENetState:
        del key
        return init_state(self.cfg, params, state)

    def act(self, params: EnvParams, state: EnvState, ast: TVENetState, key):
        k_goal, k_act = jax.random.split(key)
        ast, _ = perceive(self.cfg, self.nets, self.variables, params, state, ast)
        batched = jax.tree_util.tree_map(lambda x: x[None], ast)
        decided, _ = decide_goals(self.cfg, self.nets, self.variables, batched, k_goal)
        now = (ast.t % self.cfg.local_steps) == 0
        ast = jax.tree_util.tree_map(lambda new, old: jnp.where(now, new[0], old), decided, ast)
        action, ast, _, _ = plan_and_act(self.cfg, self.nets, self.variables, state, ast, k_act)
        return action, ast


def load_agent(checkpoint, env, map_cfg: base.MapConfig, mapper_kind: str | None) -> TVENetAgent:
    """The trained agent of a `train.run` workdir (or its checkpoints folder) for evaluation (`mapper_kind`
    None: any mapper)."""
    from tvenet_jax.training.checkpoint import load_variables
    from tvenet_jax.training.config import ConfigError
    from tvenet_jax.training.loop import agent_config

    cfg, variables = load_variables(checkpoint)
    if mapper_kind is not None and cfg.nets.mapper.kind != mapper_kind:
        raise ConfigError(
            f"{checkpoint}: checkpoint's mapper is {cfg.nets.mapper.kind!r}, not {mapper_kind!r}; use "
            f"--agent {'occant' if cfg.nets.mapper.kind == 'resnet18' else 'tvenet'} for it"
        )
    if cfg.maps != map_cfg or cfg.env.image_size != env.cfg.image_size:
        raise ConfigError(
            f"{checkpoint}: trained with maps={cfg.maps} and image_size={cfg.env.image_size}; evaluate with the same "
            "sizes (--map-size/--ego-size/--image-size)"
        )
    return TVENetAgent(agent_config(cfg), Nets(cfg.nets), variables, name=f"tvenet[{cfg.nets.mapper.kind}]")
