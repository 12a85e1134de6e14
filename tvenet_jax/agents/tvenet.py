"""The TVENet agent (paper Fig. 2): Mapper → Global Policy → planner → Local Policy, for one env.

Per step (`agent_step`):
1. Mapper (eq. 7): the visual encoder predicts the ego map from RGB; the pose estimator corrects the odometry pose
   from the current ego map and the previous one warped by odometry; the ego map is registered into the global map
   with the corrected pose.
2. Every `local_steps` steps the Global Policy samples a long-term goal cell from the G x G map view.
3. The planner (geodesic distance field) gives the short-term goal a fixed distance along the path.
4. The Local Policy (RGB, distance and angle to the short-term goal, time, GRU state) samples the action.
Everything is jittable; the caller vmaps over envs. `StepRecord` carries what the three training loops need.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import flax.struct
import jax
import jax.numpy as jnp

from tvenet_jax.agents import base
from tvenet_jax.constants import NUM_ACTIONS, STOP
from tvenet_jax.maps.frames import compose, relative, world_to_cell_index, wrap_angle
from tvenet_jax.maps.registration import register, warp_ego_by_delta
from tvenet_jax.networks.factory import NetworksConfig, make_mapper
from tvenet_jax.networks.global_policy import make_global_policy
from tvenet_jax.networks.local_policy import make_local_policy
from tvenet_jax.networks.pose import make_pose
from tvenet_jax.planning.distance_field import plan_step
from tvenet_jax.sim.env import EnvParams, EnvState


@dataclasses.dataclass(frozen=True)
class AgentConfig:
    """Static agent settings (a view of TrainConfig)."""

    maps: base.MapConfig
    nets: NetworksConfig
    local_steps: int = 25
    planner_downsample: int = 4
    planner_iters: int = 0
    step_m: float = 0.5
    robot_radius: float = 0.12
    allow_stop: bool = False
    register_pose: str = "estimated"
    cam_forward: float = 0.05
    far: float = 10.0
    max_pose_correction: float = 0.1  # metres / radians per step


class Nets:
    """The four networks of the agent, built from a NetworksConfig."""

    def __init__(self, cfg: NetworksConfig):
        self.mapper = make_mapper(cfg.mapper)
        self.pose = make_pose(cfg.pose)
        self.global_policy = make_global_policy(cfg.global_policy)
        self.local_policy = make_local_policy(cfg.local_policy)

    def init(self, key) -> dict:
        k = jax.random.split(key, 4)
        return {
            "mapper": self.mapper.init(k[0]),
            "pose": self.pose.init(k[1]),
            "global_policy": self.global_policy.init(k[2]),
            "local_policy": self.local_policy.init(k[3]),
        }


@flax.struct.dataclass
class TVENetState:
    """One env's agent state. maps base.MapState; prev_ego float32[V, V, 2] last predicted ego map; goal_cell
    int32[2] long-term goal (map cells); goal_index int32 the GP action; stg_xy float32[2] short-term goal (map frame);
    h float32[H] local-policy GRU state; t int32 episode step."""

    maps: base.MapState
    prev_ego: jnp.ndarray
    goal_cell: jnp.ndarray
    goal_index: jnp.ndarray
    stg_xy: jnp.ndarray
    h: jnp.ndarray
    t: jnp.ndarray


@flax.struct.dataclass
class StepRecord:
    """What one agent step gives the training loops (one env).

    Local policy: rgb uint8[S, S, 3], rho, phi float32, t int32, h float32[H] (GRU state before the step), action
    int32, logp float32, value float32. Mapper: ego_gt float32[V, V, 2], prev_warped float32[V, V, 2]
    (previous predicted ego map warped by odometry), pose_target float32[3] (true correction of the odometry pose).
    """

    rgb: jnp.ndarray
    rho: jnp.ndarray
    phi: jnp.ndarray
    t: jnp.ndarray
    h: jnp.ndarray
    action: jnp.ndarray
    logp: jnp.ndarray
    value: jnp.ndarray
    ego_gt: jnp.ndarray
    prev_warped: jnp.ndarray
    pose_target: jnp.ndarray


def init_state(cfg: AgentConfig, params: EnvParams, state: EnvState) -> TVENetState:
    v = cfg.maps.ego_size
    return TVENetState(
        maps=base.init_map_state(cfg.maps, params, state),
        prev_ego=jnp.zeros((v, v, 2), jnp.float32),
        goal_cell=jnp.full((2,), cfg.maps.map_size // 2, jnp.int32),
        goal_index=jnp.int32(0),
        stg_xy=base.to_map_frame(state.odom_pose, params)[:2],
        h=jnp.zeros((cfg.nets.local_policy.hidden,), jnp.float32),
        t=jnp.int32(0),
    )


def global_input(cfg: AgentConfig, maps: base.MapState) -> jnp.ndarray:
    """The G x G x 4 view of the Global Policy: obstacles, explored, current position, visited."""
    m, g = cfg.maps.map_size, cfg.nets.global_policy.map_size
    k = m // g
    occ = maps.global_map[..., 0] * (maps.global_map[..., 1] > 0.5)

    def pool(x, op):
        return op(x.reshape(g, k, g, k), axis=(1, 3))

    ij = jnp.clip(world_to_cell_index(maps.pose[:2], cfg.maps.mapg), 0, m - 1) // k
    here = jnp.zeros((g, g), jnp.float32).at[ij[0], ij[1]].set(1.0)
    return jnp.stack(
        [pool(occ, jnp.max), pool(maps.global_map[..., 1], jnp.mean), here, pool(maps.visited, jnp.max)], axis=-1
    )


def goal_cell_of(cfg: AgentConfig, index) -> jnp.ndarray:
    grid = cfg.nets.global_policy.grid
    cell = cfg.maps.map_size / grid
    return jnp.stack([(index // grid + 0.5) * cell, (index % grid + 0.5) * cell]).astype(jnp.int32)


def goal_polar(pose, goal_xy):
    """Distance rho and bearing phi (relative to the heading) from pose (x, y, yaw) to goal_xy."""
    d = goal_xy - pose[:2]
    return jnp.linalg.norm(d), wrap_angle(jnp.arctan2(d[1], d[0]) - pose[2])


def perceive(cfg: AgentConfig, nets: Nets, variables, params: EnvParams, state: EnvState, ast: TVENetState):
    """Mapper step (eq. 7) and ground-truth bookkeeping. Returns (ast, ego_gt, prev_warped)."""
    rgb = state.obs.rgb.astype(jnp.float32)[None] / 255.0
    ego = nets.mapper.apply(variables["mapper"], rgb).probs[0]
    delta = state.obs.odom_delta
    prev_warped = warp_ego_by_delta(ast.prev_ego, delta, cfg.maps.ego)
    correction = nets.pose.apply(variables["pose"], ego[None], prev_warped[None])[0]
    # A fresh pose estimator outputs noise; bound its correction to what one step's odometry error can be.
    correction = jnp.clip(correction, -cfg.max_pose_correction, cfg.max_pose_correction)
    pose_odom = compose(ast.maps.pose, delta)
    first = ast.t == 0
    pose_est = compose(pose_odom, correction) if cfg.register_pose == "estimated" else pose_odom
    pose_est = jnp.where(first, ast.maps.pose, pose_est)
    gmap = register(ast.maps.global_map, ego, pose_est, cfg.maps.mapg, cfg.maps.ego, mode=cfg.maps.register_mode)
    maps = base.mark_visited(cfg.maps, ast.maps.replace(global_map=gmap, pose=pose_est))
    ego_gt = base.gt_ego_map(cfg.maps, state, cfg.cam_forward, cfg.far)
    maps = base.update_ground_truth(cfg.maps, maps, params, state, ego_gt)
    return ast.replace(maps=maps, prev_ego=ego), ego_gt, prev_warped


@flax.struct.dataclass
class GoalDecision:
    """A Global Policy step for a batch: input float32[B, G, G, 4], action int32[B] (goal cell index), logp and
    value float32[B]."""

    input: jnp.ndarray
    action: jnp.ndarray
    logp: jnp.ndarray
    value: jnp.ndarray


def decide_goals(cfg: AgentConfig, nets: Nets, variables, ast: TVENetState, key) -> tuple[TVENetState, GoalDecision]:
    """Sample long-term goals for a batch of agents (leading axis B) from the Global Policy."""
    gp_in = jax.vmap(lambda m: global_input(cfg, m))(ast.maps)
    logits, value = nets.global_policy.apply(variables["global_policy"], gp_in)
    index = jax.random.categorical(key, logits).astype(jnp.int32)
    logp = jnp.take_along_axis(jax.nn.log_softmax(logits), index[:, None], axis=-1)[:, 0]
    ast = ast.replace(goal_index=index, goal_cell=jax.vmap(lambda i: goal_cell_of(cfg, i))(index))
    return ast, GoalDecision(input=gp_in, action=index, logp=logp, value=value)


def agent_step(
    cfg: AgentConfig, nets: Nets, variables, params: EnvParams, state: EnvState, ast: TVENetState, key, prev_true_pose
) -> tuple[jnp.ndarray, TVENetState, StepRecord]:
    """Mapper, planner and Local Policy for one env (the long-term goal in `ast` is set by `decide_goals` every
    `local_steps` steps). `prev_true_pose` (map frame) is the true pose before the last action, used only for the
    pose estimator's target."""
    ast, ego_gt, prev_warped = perceive(cfg, nets, variables, params, state, ast)
    true_now = base.to_map_frame(state.pose, params)
    # Target correction: true pose expressed in the frame of (true previous pose + odometry reading).
    pose_target = relative(compose(prev_true_pose, state.obs.odom_delta), true_now)
    pose_target = jnp.where(ast.t == 0, jnp.zeros(3), pose_target)

    plan = plan_step(
        ast.maps.global_map,
        ast.maps.pose,
        ast.goal_cell,
        cfg.maps.mapg,
        cfg.robot_radius,
        cfg.step_m,
        cfg.planner_downsample,
        cfg.planner_iters or None,
    )
    rho, phi = goal_polar(ast.maps.pose, plan.stg_xy)
    rgb = state.obs.rgb
    logits, value, h = nets.local_policy.apply(
        variables["local_policy"], rgb.astype(jnp.float32)[None] / 255.0, rho[None], phi[None], ast.t[None], ast.h[None]
    )
    logits = mask_actions(logits[0], cfg.allow_stop)
    action = jax.random.categorical(key, logits).astype(jnp.int32)
    logp = jax.nn.log_softmax(logits)[action]
    record = StepRecord(
        rgb=rgb,
        rho=rho,
        phi=phi,
        t=ast.t,
        h=ast.h,
        action=action,
        logp=logp,
        value=value[0],
        ego_gt=ego_gt,
        prev_warped=prev_warped,
        pose_target=pose_target,
    )
    ast = ast.replace(stg_xy=plan.stg_xy, h=h[0], t=ast.t + 1)
    return action, ast, record


def mask_actions(logits, allow_stop: bool):
    if allow_stop:
        return logits
    return jnp.where(jnp.arange(NUM_ACTIONS) == STOP, -1e9, logits)


# ------------------------------------------------------------------------------------ evaluation wrapper


@dataclasses.dataclass(frozen=True)
class TVENetAgent:
    """The trained agent behind the `Agent` protocol (agents/base.py), for `train.evaluate` and rollouts."""

    cfg: AgentConfig
    nets: Any
    variables: Any
    name: str = "tvenet"

    def init(self, params: EnvParams, state: EnvState, key) -> dict:
        del key
        return {
            "agent": init_state(self.cfg, params, state),
            "prev_true": base.to_map_frame(state.pose, params),
            "maps": base.init_map_state(self.cfg.maps, params, state),
        }

    def act(self, params: EnvParams, state: EnvState, agent_state, key):
        k_goal, k_act = jax.random.split(key)
        ast = agent_state["agent"]
        batched = jax.tree_util.tree_map(lambda x: x[None], ast)
        decided, _ = decide_goals(self.cfg, self.nets, self.variables, batched, k_goal)
        now = (ast.t % self.cfg.local_steps) == 0
        ast = jax.tree_util.tree_map(lambda new, old: jnp.where(now, new[0], old), decided, ast)
        action, ast, _ = agent_step(
            self.cfg, self.nets, self.variables, params, state, ast, k_act, agent_state["prev_true"]
        )
        return action, {"agent": ast, "prev_true": base.to_map_frame(state.pose, params), "maps": ast.maps}


def load_agent(checkpoint, env, map_cfg: base.MapConfig, mapper_kind: str) -> TVENetAgent:
    """The trained agent of a `train.run` workdir (or its checkpoints folder) for evaluation."""
    from tvenet_jax.training.checkpoint import load_variables
    from tvenet_jax.training.config import ConfigError
    from tvenet_jax.training.loop import agent_config

    cfg, variables = load_variables(checkpoint)
    if cfg.nets.mapper.kind != mapper_kind:
        raise ConfigError(
            f"{checkpoint}: checkpoint's mapper is {cfg.nets.mapper.kind!r}, not {mapper_kind!r}; use "
            f"--agent {'occant' if cfg.nets.mapper.kind == 'resnet18' else 'tvenet'} for it"
        )
    if cfg.maps != map_cfg or cfg.env.image_size != env.cfg.image_size:
        raise ConfigError(
            f"{checkpoint}: trained with maps={cfg.maps} and image_size={cfg.env.image_size}; evaluate with the same "
            "sizes (--map-size/--ego-size/--image-size)"
        )
    return TVENetAgent(agent_config(cfg), Nets(cfg.nets), variables, name=f"tvenet[{mapper_kind}]")
