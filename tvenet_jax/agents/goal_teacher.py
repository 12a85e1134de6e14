"""The Global Policy's teacher: the goal cell of the nearest frontier (`ImitationConfig.global_coef`).

Classical frontier exploration (`agents.frontier`) drives to the frontier it reaches soonest, and on the learned
mapper's map it explores faster than the learned Global Policy (docs/RESULTS.md). The teacher labels each Global
Policy decision with the allowed goal cell holding the frontier cell nearest to the robot by path on the agent's
own map, so the global PPO loss can start from frontier exploration's choices (an imitation term, as the Local
Policy's) and hand over to eq. 14's coverage reward as its weight decays.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from tvenet_jax.agents import base
from tvenet_jax.agents.tvenet import goal_cell_span, goal_frontier, robot_distance_m
from tvenet_jax.core.config import AgentConfig

NEAR_PENALTY_M = 1e3  # added to frontiers closer than min_goal_m: chosen only when no farther one is reachable


def frontier_goal_index(cfg: AgentConfig, maps: base.MapState, mask, min_goal_m: float = 1.0):
    """int32[] the teacher's goal-grid index (row-major, as the Global Policy's logits) for one env: among the
    goal cells `mask` bool[grid^2] allows, the one holding the frontier cell (`tvenet.goal_frontier`, as the goal
    mask) nearest to the robot by path on the planner's grid, preferring frontier cells at least `min_goal_m`
    away; -1 where no frontier cell is reachable. `mask` keeps the label among the cells the policy may choose (a
    label outside would cost the masked logit's -1e9 in the cross-entropy)."""
    m, k = cfg.maps.map_size, cfg.planner_downsample
    grid = cfg.nets.global_policy.grid
    dist = robot_distance_m(cfg, maps)
    dist = jnp.repeat(jnp.repeat(dist, k, axis=0), k, axis=1)[:m, :m]  # at map resolution
    cost = jnp.where(goal_frontier(cfg, maps), dist, jnp.inf)
    cost = jnp.where(cost < min_goal_m, cost + NEAR_PENALTY_M, cost)
    idx = goal_cell_span(cfg)
    cell = (idx[:, None] * grid + idx[None, :]).reshape(-1)
    per_cell = jax.ops.segment_min(cost.reshape(-1), cell, num_segments=grid * grid)
    per_cell = jnp.where(mask, per_cell, jnp.inf)
    best = jnp.argmin(per_cell)
    return jnp.where(jnp.isfinite(per_cell[best]), best, -1).astype(jnp.int32)
