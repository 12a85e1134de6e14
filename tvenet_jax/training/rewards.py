"""The paper's rewards as pure functions (eq. 13 local, eq. 14 global), so they can be checked on hand-made
trajectories."""

from __future__ import annotations

import jax.numpy as jnp

from tvenet_jax.training.config import RewardConfig


def local_reward(cfg: RewardConfig, dist_before, dist_after, found, reached, spl, collided):
    """Eq. (13) for one step: geodesic progress towards the goal on the agent's own map (the planner's distance
    field, metres, before and after the move; nothing when no plan was found), slack C0, success x SPL paid once
    when the held short-term goal is reached, and C1 for a blocked forward move."""
    ok = found & jnp.isfinite(dist_before) & jnp.isfinite(dist_after)
    # One step moves at most ~0.25 m, so the true geodesic distance changes by at most that; larger changes are
    # jumps of the coarse distance field (a cell crossing into a detour) and would dominate the returns.
    progress = jnp.clip(jnp.where(ok, dist_before - dist_after, 0.0), -cfg.max_progress, cfg.max_progress)
    return progress + cfg.slack + jnp.where(reached, spl, 0.0) + cfg.collision * collided.astype(jnp.float32)


def global_reward(cfg: RewardConfig, covered_before_m2, covered_after_m2):
    """Eq. (14): C2 x the ground-truth area newly covered during the global step (m²)."""
    return cfg.coverage * (covered_after_m2 - covered_before_m2)
