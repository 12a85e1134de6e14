"""What every exploration agent shares: the map frame, the map state, ground truth and metrics.

The allocentric map of an env is centred on its apartment (`EnvParams.center`), so one static `MapGeometry`
centred at the origin serves a whole batch of different scenes: poses enter the map frame by subtracting the
centre (`to_map_frame`). Functions here are for one env; vmap them for a batch.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Protocol

import flax.struct
import jax
import jax.numpy as jnp

from tvenet_jax.constants import MAP_RES_M, OBSTACLE_HIGH_M, OBSTACLE_LOW_M
from tvenet_jax.maps.frames import EgoGeometry, MapGeometry, world_to_cell_index
from tvenet_jax.maps.ground_truth import allocentric_gt, ego_map_from_depth, update_seen
from tvenet_jax.maps.metrics import coverage, map_metrics
from tvenet_jax.maps.registration import register
from tvenet_jax.sim.env import EnvParams, EnvState


@dataclasses.dataclass(frozen=True)
class MapConfig:
    """Static map layout: global M x M, ego V x V, cell size; registration: 'avg' (OccAnt's moving average with
    weight `register_beta` on the old value where the new view's explored probability exceeds
    `register_explored`) or 'max' (ANS: one false positive is permanent)."""

    map_size: int = 480
    ego_size: int = 64
    res: float = MAP_RES_M
    register_mode: str = "avg"
    register_beta: float = 0.9
    register_explored: float = 0.6

    def register(self, global_map, ego_map, pose):
        """`maps.registration.register` with this layout's settings."""
        return register(global_map, ego_map, pose, self.mapg, self.ego, mode=self.register_mode,
                        beta=self.register_beta, explored_threshold=self.register_explored)

    @property
    def mapg(self) -> MapGeometry:
        return MapGeometry.centered(self.map_size, self.res, (0.0, 0.0))

    @property
    def ego(self) -> EgoGeometry:
        return EgoGeometry(self.ego_size, self.res)


@flax.struct.dataclass
class MapState:
    """One env's maps. global_map float32[M, M, 2] (occupied, explored) built by the agent; visited float32[M, M]
    cells the agent's estimated pose went through; pose float32[3] the agent's pose estimate in the map frame;
    seen_gt bool[M, M] ground-truth explored cells (depth + true pose; metrics and rewards only)."""

    global_map: jnp.ndarray
    visited: jnp.ndarray
    pose: jnp.ndarray
    seen_gt: jnp.ndarray


def to_map_frame(pose: jnp.ndarray, params: EnvParams) -> jnp.ndarray:
    """World pose (x, y, yaw) → the map frame of that env."""
    return pose.at[..., :2].add(-params.center)


def init_map_state(cfg: MapConfig, params: EnvParams, state: EnvState) -> MapState:
    m = cfg.map_size
    return MapState(
        global_map=jnp.zeros((m, m, 2), jnp.float32),
        visited=jnp.zeros((m, m), jnp.float32),
        pose=to_map_frame(state.odom_pose, params),
        seen_gt=jnp.zeros((m, m), bool),
    )


def gt_labels(cfg: MapConfig, params: EnvParams) -> jnp.ndarray:
    """Ground-truth allocentric labels uint8[M, M] (0 unknown, 1 free, 2 occupied) in the env's map frame."""
    geoms = params.geoms.replace(pos=params.geoms.pos.at[..., :2].add(-params.center))
    return allocentric_gt(geoms, cfg.mapg, OBSTACLE_LOW_M, OBSTACLE_HIGH_M)


def gt_ego_map(cfg: MapConfig, state: EnvState, cam_forward: float, far: float, smooth: bool = False) -> jnp.ndarray:
    """Ground-truth egocentric map float32[V, V, 2] from the depth image (paper IV.C.2); `smooth`: OccAnt's
    target post-processing (3x3 dilation of obstacles, closing), which fills the far-field holes of raw depth."""
    app = state.appearance
    return ego_map_from_depth(
        state.obs.depth, app.hfov, app.cam_height, cam_forward, cfg.ego, OBSTACLE_LOW_M, OBSTACLE_HIGH_M,
        far=far - 1e-3, smooth=smooth,
    )


def update_ground_truth(cfg: MapConfig, ms: MapState, params: EnvParams, state: EnvState, ego_gt) -> MapState:
    """Add the current view to the ground-truth seen map (true pose)."""
    seen = update_seen(ms.seen_gt, ego_gt, to_map_frame(state.pose, params), cfg.mapg, cfg.ego)
    return ms.replace(seen_gt=seen)


def mark_visited(cfg: MapConfig, ms: MapState) -> MapState:
    ij = jnp.clip(world_to_cell_index(ms.pose[:2], cfg.mapg), 0, cfg.map_size - 1)
    return ms.replace(visited=ms.visited.at[ij[0], ij[1]].set(1.0))


@flax.struct.dataclass
class StepMetrics:
    """Per-env map quality: iou_mean/free/occ, acc_m2 (map accuracy), coverage_m2 (GT-seen traversable area),
    coverage_ratio, all float32 scalars."""

    iou_mean: jnp.ndarray
    iou_free: jnp.ndarray
    iou_occ: jnp.ndarray
    acc_m2: jnp.ndarray
    coverage_m2: jnp.ndarray
    coverage_ratio: jnp.ndarray


def measure(cfg: MapConfig, ms: MapState, labels: jnp.ndarray) -> StepMetrics:
    m = map_metrics(ms.global_map, labels, cfg.res)
    area, ratio = coverage(ms.seen_gt, labels, cfg.res)
    return StepMetrics(
        iou_mean=m.iou_mean,
        iou_free=m.iou_free,
        iou_occ=m.iou_occ,
        acc_m2=m.acc_m2,
        coverage_m2=area,
        coverage_ratio=ratio,
    )


class Agent(Protocol):
    """An exploration agent for one env (the caller vmaps and jits).

    Each step the caller does `action, ast = agent.act(params, state, ast, key)` and then
    `state = env.step(params, state, action)`. `act` first folds the current observation `state.obs` into the
    agent's maps (and the ground-truth seen map via `update_ground_truth`), then decides. Agents read
    `state.obs` (rgb, odom_delta; depth only where the agent is defined to use it, e.g. the frontier baseline's
    ground-truth projection) and never `state.pose` except for ground-truth bookkeeping. The agent state is a
    pytree with a `maps: MapState` field.
    """

    name: str

    def init(self, params: EnvParams, state: EnvState, key: jax.Array) -> Any: ...

    def act(self, params: EnvParams, state: EnvState, agent_state: Any, key: jax.Array) -> tuple[jax.Array, Any]: ...
