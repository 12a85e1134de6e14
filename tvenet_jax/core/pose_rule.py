"""How the pose estimator's correction enters the pose: one rule for the JAX agent and the robot runtime.

Array-generic (numpy or jax arrays, through their `.clip` method): imports only numpy.
"""

from __future__ import annotations

import numpy as np

# Odometry noise per step is a normal with sigma 0.01 (m, m, rad) cut at 3 sigma (sim/actuation.py): a correction
# larger than that cannot be right, so the estimator's output is bounded to 3 sigma per component.
ODOM_SIGMA = (0.01, 0.01, 0.01)
CORRECTION_LIMIT = tuple(3.0 * s for s in ODOM_SIGMA)

REGISTER_POSE_MODES = ("gated", "estimated", "odometry")


def bounded_correction(correction, limit=CORRECTION_LIMIT):
    """The estimator's correction (dx, dy, dyaw)[..., 3] clipped to +-limit per component."""
    hi = np.asarray(limit, np.float32)
    return correction.clip(-hi, hi)


def correction_weight(mode: str, gate) -> float:
    """How much of the correction to apply: 'estimated' 1, 'odometry' 0, 'gated' the trained gate (0 or 1: the
    estimator's measured error on fresh frames is below odometry's)."""
    if mode == "estimated":
        return 1.0
    if mode == "odometry":
        return 0.0
    if mode == "gated":
        return gate
    raise ValueError(f"register_pose must be one of {REGISTER_POSE_MODES}, got {mode!r}")
