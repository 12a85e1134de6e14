"""What every exploration agent shares: the map state, registration, ground truth and metrics (the map layout,
`MapConfig`, is `tvenet_jax.core.config`'s).

The allocentric map of an env is centred on its apartment (`EnvParams.center`), so one static `MapGeometry`
centred at the origin serves a whole batch of different scenes: poses enter the map frame by subtracting the
centre (`to_map_frame`). Functions here are for one env; vmap them for a batch.
"""

from __future__ import annotations

from typing import Any, Protocol

import flax.struct
import jax
import jax.numpy as jnp

from tvenet_jax.constants import OBSTACLE_HIGH_M, OBSTACLE_LOW_M
from tvenet_jax.core.config import MapConfig  # noqa: F401  (re-exported)
from tvenet_jax.maps import registration
from tvenet_jax.maps.frames import world_to_cell_index
from tvenet_jax.maps.ground_truth import allocentric_gt, ego_map_from_depth, update_seen
from tvenet_jax.maps.metrics import coverage, map_metrics
from tvenet_jax.sim.env import EnvParams, EnvState


def register(cfg: MapConfig, global_map, ego_map, pose):
    """`maps.registration.register` with the layout and registration settings of `cfg`."""
    return registration.register(global_map, ego_map, pose, cfg.mapg, cfg.ego, mode=cfg.register_mode,
                                 beta=cfg.register_beta, explored_threshold=cfg.register_explored)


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
    return depth_ego_map(cfg, state.obs.depth, state.appearance, cam_forward, far, smooth)


def depth_ego_map(cfg: MapConfig, depth, app, cam_forward: float, far: float, smooth: bool = False):
    """`gt_ego_map` of a depth image float32[S, S] taken with appearance `app` (sim.env.Appearance)."""
    return ego_map_from_depth(
        depth, app.hfov, app.cam_height, cam_forward, cfg.ego, OBSTACLE_LOW_M, OBSTACLE_HIGH_M,
        far=far - 1e-3, smooth=smooth, rays=app.ray_table,  # a calibrated camera's rays (EnvConfig.camera)
    )


def update_ground_truth(cfg: MapConfig, ms: MapState, params: EnvParams, state: EnvState, ego_gt) -> MapState:
    """Add the current view to the ground-truth seen map (at the true pose it was taken from)."""
    seen = update_seen(ms.seen_gt, ego_gt, to_map_frame(state.view_pose, params), cfg.mapg, cfg.ego)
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
    pytree with a `maps: MapState` field. `step` (int32 scalar, optional) is the episode's step index when all
    envs of the batch share one clock (rollouts start every episode together), unbatched under the caller's
    vmap: an agent may branch on it (`lax.cond`) to skip work that happens on some steps only, instead of
    computing it per env and selecting. Without it, agents use their own per-env counters.
    """

    name: str

    def init(self, params: EnvParams, state: EnvState, key: jax.Array) -> Any: ...

    def act(self, params: EnvParams, state: EnvState, agent_state: Any, key: jax.Array,
            step: jax.Array | None = None) -> tuple[jax.Array, Any]: ...
