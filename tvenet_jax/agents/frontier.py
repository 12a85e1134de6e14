"""Frontier-based exploration: the classical upper baseline (fully jittable, one env; vmap for a batch).

Mapping: the ground-truth egocentric map projected from depth (`base.gt_ego_map`), or a learned mapper's
prediction from RGB (`FrontierAgent.mapper`: the classical peer of a learned agent), registered with the
odometry pose. Each step:
1. frontier = explored free cells next to a sizeable unexplored area (holes of a few cells, left by sparse
   depth far away, are not frontiers), pooled onto the planning grid; clusters of fewer than `min_cluster`
   planning cells are dropped;
2. the long-term goal is kept until it stops being a frontier, is reached, becomes unreachable, times out or
   the robot keeps colliding; then the cheapest reachable frontier is picked (geodesic path length plus the
   turn towards it, in steps; at least `min_goal_m` away when there is one), and goals given up on are
   excluded for the rest of the episode;
3. `plan_step` (unexplored = free) gives a short-term goal `step_m` along the path, and a deterministic
   controller turns towards it when the heading error exceeds `turn_deg`, else moves forward.
Collisions after FORWARD mark the cells ahead as blocked for planning (they never enter the scored map).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import flax.struct
import jax
import jax.numpy as jnp

from tvenet_jax.agents import base
from tvenet_jax.constants import FORWARD, FORWARD_STEP_M, TURN_LEFT, TURN_RIGHT, TURN_STEP_RAD
from tvenet_jax.core.grid import clear_around, inflation_cells
from tvenet_jax.core.localize import LocalizeConfig, match_pose
from tvenet_jax.maps.frames import body_to_world, compose, world_to_cell_index, wrap_angle
from tvenet_jax.planning.distance_field import geodesic_distance, inflate, plan_step
from tvenet_jax.sim.env import EnvParams, EnvState, JetbotEnv

_SPIN_STEPS = 36  # a full turn in 10 degree steps
_WANDER_STEPS = 12


def observe_gt_depth(cfg: base.MapConfig, cam_forward: float, far: float, params: EnvParams, state: EnvState,
                     maps: base.MapState, ego=None, localize: LocalizeConfig | None = None) -> base.MapState:
    """Fold the current view into the maps: an ego map (by default the ground-truth projection of the depth
    image; else `ego` float[V, V, 2], e.g. a learned mapper's prediction) registered with the odometry pose (the
    agent's map) — with `localize` enabled, the last pose moved by this step's odometry and corrected by map
    matching (`core.localize`) — and the depth projection with the true pose into the ground-truth seen map
    (metrics)."""
    ego_gt = base.gt_ego_map(cfg, state, cam_forward, far)
    view = ego_gt if ego is None else ego
    if localize is not None and localize.enabled:  # (the first step's delta is zero and its map empty: no change)
        pose = match_pose(maps.global_map, view, compose(maps.pose, state.obs.odom_delta), cfg.mapg, cfg.ego,
                          localize)
    else:
        pose = base.to_map_frame(state.odom_pose, params)
    gmap = base.register(cfg, maps.global_map, view, pose)
    maps = base.mark_visited(cfg, maps.replace(global_map=gmap, pose=pose))
    return base.update_ground_truth(cfg, maps, params, state, ego_gt)


def steer(bearing, turn_rad: float):
    """TURN_LEFT / TURN_RIGHT towards a target at `bearing` (rad, relative to the heading, any shape) while
    |bearing| exceeds turn_rad, else FORWARD. Returns int32 of bearing's shape."""
    turn = jnp.where(bearing > 0, TURN_LEFT, TURN_RIGHT)
    return jnp.where(jnp.abs(bearing) > turn_rad, turn, FORWARD).astype(jnp.int32)


def heading_controller(pose, target_xy, turn_rad: float):
    """Deterministic local controller: `steer` towards target_xy float[2] from pose (x, y, yaw). Returns int32[]."""
    d = target_xy - pose[:2]
    return steer(wrap_angle(jnp.arctan2(d[1], d[0]) - pose[2]), turn_rad)


@dataclasses.dataclass(frozen=True)
class FrontierConfig:
    """Static frontier-agent settings (metres, steps)."""

    downsample: int = 2  # planning grid cell = downsample * map res
    inflate_m: float = 0.1  # obstacle inflation for planning, rounded up to whole planning cells (here 1 cell)
    step_m: float = 0.5  # short-term goal distance along the path
    turn_deg: float = 15.0  # heading error above which the controller turns
    min_goal_m: float = 1.0  # prefer frontiers at least this far (geodesic)
    turn_weight: float = 1.0  # weight of the turning steps in a frontier's cost (0: nearest by distance)
    min_unknown: int = 8  # unexplored cells in the 5x5 window for a free cell to be a frontier
    min_cluster: int = 3  # frontier planning cells in the 3x3 window for a frontier to count
    arrive_m: float = 0.3  # goal reached within this distance
    goal_timeout: int = 80  # steps before giving up a goal
    max_collisions: int = 3  # consecutive collisions before giving up a goal
    exclude_m: float = 0.4  # radius excluded around a goal given up on
    num_iters: int = 0  # wavefront sweeps (0: enough for an exact field)
    localize: LocalizeConfig = LocalizeConfig()  # map matching of the odometry pose (as the learned agent)

    def __post_init__(self):
        if int(self.downsample) != self.downsample or self.downsample < 1:
            raise ValueError(f"FrontierConfig.downsample must be a positive int, got {self.downsample!r}")
        for name in ("inflate_m", "step_m", "arrive_m", "exclude_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"FrontierConfig.{name} must be > 0 metres, got {getattr(self, name)!r}")
        if self.goal_timeout < 1 or self.max_collisions < 1:
            raise ValueError("FrontierConfig.goal_timeout and max_collisions must be >= 1")


@flax.struct.dataclass
class FrontierState:
    """One env's frontier-agent state (P = planning grid side = ceil(M / downsample)).

    maps base.MapState; bumps bool[M, M] cells blocked after collisions (planning only); excluded bool[P, P]
    planning cells around goals given up on; goal int32[2] long-term goal (planning cell); has_goal bool;
    steps_on_goal int32; collisions int32 consecutive collisions; idle int32 consecutive steps without a goal;
    stg_xy float32[2] short-term goal (map frame); last_action int32.
    """

    maps: base.MapState
    bumps: jnp.ndarray
    excluded: jnp.ndarray
    goal: jnp.ndarray
    has_goal: jnp.ndarray
    steps_on_goal: jnp.ndarray
    collisions: jnp.ndarray
    idle: jnp.ndarray
    stg_xy: jnp.ndarray
    last_action: jnp.ndarray


def _box_count(mask, k: int):
    return jax.lax.reduce_window(mask.astype(jnp.int32), 0, jax.lax.add, (k, k), (1, 1), "SAME")


def _pool_any(mask, k: int):
    m = mask.shape[0]
    p = -(-m // k)
    mask = jnp.pad(mask, ((0, p * k - m), (0, p * k - m)))
    return mask.reshape(p, k, p, k).any(axis=(1, 3))


def frontier_cells(global_map, downsample: int, min_unknown: int, min_cluster: int):
    """bool[P, P] planning cells holding frontier: explored free map cells with at least `min_unknown`
    unexplored cells in their 5x5 window, pooled by `downsample`, keeping cells with at least `min_cluster`
    frontier cells in their 3x3 planning window."""
    explored = global_map[..., 1] > 0.5
    free = explored & (global_map[..., 0] <= 0.5)
    frontier = free & (_box_count(~explored, 5) >= min_unknown)
    pooled = _pool_any(frontier, downsample)
    return pooled & (_box_count(pooled, 3) >= min_cluster)


def planning_map(global_map, bumps):
    """The map the planner sees: collision marks count as explored obstacles."""
    b = bumps.astype(global_map.dtype)
    return jnp.stack([jnp.maximum(global_map[..., 0], b), jnp.maximum(global_map[..., 1], b)], axis=-1)


def planning_free(pmap, start, downsample: int, inflate_cells: int):
    """bool[P, P] free planning cells, built exactly as `plan_step` builds them (the robot's surroundings free)."""
    obstacle = (pmap[..., 1] > 0.5) & (pmap[..., 0] > 0.5)
    free = ~inflate(_pool_any(obstacle, downsample), inflate_cells)
    return clear_around(free, start, inflate_cells)


@dataclasses.dataclass(frozen=True)
class FrontierAgent:
    """Frontier exploration behind the `Agent` protocol (hashable: static config only; the name is a label and
    does not split compiled programs)."""

    map_cfg: base.MapConfig
    cam_forward: float
    far: float
    cfg: FrontierConfig = FrontierConfig()
    name: str = dataclasses.field(default="frontier", compare=False)
    mapper: Any = None  # a mapper Network: map from its RGB predictions instead of ground-truth depth
    # With a mapper: {"mapper": its weights, "gt_depth": float32 switch} (traced through rollouts; see
    # `mapper_variables`); the switch on maps from ground-truth depth, as without a mapper, in the same program.
    variables: Any = None

    @property
    def plan_size(self) -> int:
        return -(-self.map_cfg.map_size // self.cfg.downsample)

    def init(self, params: EnvParams, state: EnvState, key) -> FrontierState:
        del key
        m, p = self.map_cfg.map_size, self.plan_size
        maps = base.init_map_state(self.map_cfg, params, state)
        return FrontierState(
            maps=maps, bumps=jnp.zeros((m, m), bool), excluded=jnp.zeros((p, p), bool),
            goal=jnp.zeros(2, jnp.int32), has_goal=jnp.bool_(False), steps_on_goal=jnp.int32(0),
            collisions=jnp.int32(0), idle=jnp.int32(0), stg_xy=maps.pose[:2], last_action=jnp.int32(FORWARD),
        )

    def ego_map(self, state: EnvState):
        """The ego map float32[V, V, 2] this agent registers: its mapper's prediction from RGB, or the ground-truth
        projection of depth when its `gt_depth` switch is on; None without a mapper (`observe_gt_depth` then
        projects depth itself)."""
        if self.mapper is None:
            return None
        rgb = state.obs.rgb.astype(jnp.float32)[None] / 255.0
        gt = base.gt_ego_map(self.map_cfg, state, self.cam_forward, self.far)  # observe_gt_depth's projection
        # The switch is one scalar for the whole batch (weights are not vmapped), so the cond stays a branch: the
        # baseline on depth does not run the mapper.
        return jax.lax.cond(self.variables["gt_depth"] > 0.5, lambda: gt,
                            lambda: self.mapper.apply(self.variables["mapper"], rgb).probs[0])

    def _mark_bumps(self, bumps, pose, hit):
        """Block the cells just ahead of the robot (odometry pose, map frame) after a FORWARD collision."""
        mapg = self.map_cfg.mapg
        ahead = jnp.float32(0.17)  # just beyond the 0.09 m robot radius
        lateral = jnp.linspace(-0.08, 0.08, 5, dtype=jnp.float32)
        pts = body_to_world(pose, jnp.stack([jnp.full_like(lateral, ahead), lateral], axis=-1))
        ij = world_to_cell_index(pts, mapg)
        ok = hit & jnp.all((ij >= 0) & (ij < mapg.size), axis=-1)
        ij = jnp.clip(ij, 0, mapg.size - 1)
        return bumps.at[ij[:, 0], ij[:, 1]].max(ok)

    def act(self, params: EnvParams, state: EnvState, agent_state: FrontierState, key, step=None):
        del step  # plans every step
        c, mc = self.cfg, self.map_cfg
        k = c.downsample
        cell_m = mc.res * k
        p = self.plan_size
        maps = observe_gt_depth(mc, self.cam_forward, self.far, params, state, agent_state.maps, self.ego_map(state),
                                c.localize)
        pose = maps.pose
        hit = state.collided & (agent_state.last_action == FORWARD)
        bumps = self._mark_bumps(agent_state.bumps, pose, hit)
        collisions = jnp.where(state.collided, agent_state.collisions + 1, 0)

        pmap = planning_map(maps.global_map, bumps)
        start = jnp.clip(world_to_cell_index(pose[:2], mc.mapg), 0, mc.map_size - 1) // k  # as plan_step
        free = planning_free(pmap, start, k, inflation_cells(c.inflate_m, cell_m))
        iters = c.num_iters or p * p
        dist = geodesic_distance(free, start, iters)  # planning cells from the robot
        frontier = frontier_cells(maps.global_map, k, c.min_unknown, c.min_cluster)

        # Is the current goal still worth pursuing?
        gi = jnp.clip(agent_state.goal, 0, p - 1)
        near_goal = jax.lax.dynamic_slice(jnp.pad(frontier, 1), (gi[0], gi[1]), (3, 3))
        still_frontier = jnp.any(near_goal)
        origin = jnp.asarray(mc.mapg.origin, jnp.float32)
        goal_xy = (gi[::-1].astype(jnp.float32) + 0.5) * cell_m + origin
        arrived = jnp.linalg.norm(goal_xy - pose[:2]) < c.arrive_m
        unreachable = ~jnp.isfinite(dist[gi[0], gi[1]])
        stuck = (agent_state.steps_on_goal >= c.goal_timeout) | (collisions >= c.max_collisions)
        give_up = arrived | unreachable | stuck
        keep = agent_state.has_goal & still_frontier & ~give_up
        drop = agent_state.has_goal & still_frontier & give_up
        ii, jj = jnp.meshgrid(jnp.arange(p), jnp.arange(p), indexing="ij")
        r2 = (c.exclude_m / cell_m) ** 2
        excluded = agent_state.excluded | (drop & ((ii - gi[0]) ** 2 + (jj - gi[1]) ** 2 <= r2))

        # Cheapest reachable frontier in steps (path length plus the turn towards it), preferring those at
        # least min_goal_m away: turning 180 degrees costs as many steps as 4.5 m of driving.
        centres = (jnp.stack([jj, ii], axis=-1).astype(jnp.float32) + 0.5) * cell_m + origin
        rel = centres - pose[:2]
        cand = frontier & jnp.isfinite(dist) & ~excluded & (jnp.linalg.norm(rel, axis=-1) >= c.arrive_m)
        far_enough = dist * cell_m >= c.min_goal_m
        bearing = jnp.abs(wrap_angle(jnp.arctan2(rel[..., 1], rel[..., 0]) - pose[2]))
        cost = dist * cell_m / FORWARD_STEP_M + c.turn_weight * bearing / TURN_STEP_RAD
        big = jnp.float32(1e6)
        score = jnp.where(cand, jnp.where(far_enough, cost, cost + big), jnp.inf)
        best = jnp.argmin(score.reshape(-1))
        found_new = jnp.isfinite(score.reshape(-1)[best])
        new_goal = jnp.stack([best // p, best % p]).astype(jnp.int32)
        goal = jnp.where(keep, gi, new_goal)
        has_goal = keep | found_new

        goal_full = goal * k + k // 2
        plan = plan_step(pmap, pose, goal_full, mc.mapg, c.inflate_m, c.step_m, k, c.num_iters or None)
        steer = heading_controller(pose, plan.stg_xy, math.radians(c.turn_deg))
        # Without a goal: spin in place to look around; after a full turn without one, a few random moves
        # (they free a robot boxed in by inflated obstacles).
        moving = has_goal & plan.found & (plan.stg_dist_m > 0)
        idle = jnp.where(moving, 0, agent_state.idle + 1)
        spin = (idle - 1) % (_SPIN_STEPS + _WANDER_STEPS) < _SPIN_STEPS
        wander = jax.random.randint(key, (), 0, 3).astype(jnp.int32)
        action = jnp.where(moving, steer, jnp.where(spin, TURN_LEFT, wander))
        return action, FrontierState(
            maps=maps, bumps=bumps, excluded=excluded, goal=goal, has_goal=has_goal,
            steps_on_goal=jnp.where(keep, agent_state.steps_on_goal + 1, 0),
            collisions=jnp.where(keep, collisions, 0), idle=idle, stg_xy=plan.stg_xy, last_action=action,
        )


def mapper_variables(mapper_weights, gt_depth: bool = False) -> dict:
    """`FrontierAgent.variables` for a mapper-driven agent: `gt_depth` maps from ground-truth depth instead (the
    frontier baseline), so that the baseline and its learned-map peer share one compiled rollout."""
    return {"mapper": mapper_weights, "gt_depth": jnp.float32(gt_depth)}


def make_frontier_agent(env: JetbotEnv, map_cfg: base.MapConfig, cfg: FrontierConfig = FrontierConfig()):
    """The frontier agent for `env`'s camera (forward offset, far plane)."""
    cam_forward = float(env.cfg.robot.cam_forward)
    return FrontierAgent(map_cfg=map_cfg, cam_forward=cam_forward, far=float(env.cfg.far), cfg=cfg)
