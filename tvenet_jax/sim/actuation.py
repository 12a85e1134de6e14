"""Discrete actions → noisy body-frame motions → wheel speeds, and the odometry sensor.

Noise follows the LoCoBot models used by OccAnt and ANS (shared/REFERENCE.md): independent truncated normals cut
at ±3σ with σ = sqrt(cov), one model for linear and one for rotational motion. `scale = 0` makes everything
noise-free; the parameters are traced, so they can differ per env.
"""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from tvenet_jax.constants import FORWARD, FORWARD_STEP_M, STOP, TURN_LEFT, TURN_RIGHT, TURN_STEP_RAD


@flax.struct.dataclass
class NoiseParams:
    """Motion noise (body frame dx, dy, dyaw). float32[3] each; `scale` float32 multiplies all of it."""

    linear_mean: jnp.ndarray
    linear_std: jnp.ndarray
    rotational_mean: jnp.ndarray
    rotational_std: jnp.ndarray
    odom_std: jnp.ndarray
    scale: jnp.ndarray


def locobot_noise(scale: float = 1.0, odom_std=(0.01, 0.01, 0.01)) -> NoiseParams:
    f = lambda *v: np.asarray(v, np.float32)  # noqa: E731
    return NoiseParams(
        linear_mean=f(0.014, 0.009, 0.008),
        linear_std=np.sqrt(f(0.006, 0.005, 0.004)),
        rotational_mean=f(0.003, 0.003, 0.023),
        rotational_std=np.sqrt(f(0.002, 0.003, 0.012)),
        odom_std=np.asarray(odom_std, np.float32),
        scale=np.float32(scale),
    )


def nominal_delta(action: jnp.ndarray) -> jnp.ndarray:
    """Noise-free body-frame motion float32[3] of an action id."""
    table = np.zeros((4, 3), np.float32)
    table[FORWARD, 0] = FORWARD_STEP_M
    table[TURN_LEFT, 2] = TURN_STEP_RAD
    table[TURN_RIGHT, 2] = -TURN_STEP_RAD
    return jnp.asarray(table)[action]


def _tn(key, mean, std):
    return mean + std * jax.random.truncated_normal(key, -3.0, 3.0, mean.shape)


def noisy_delta(key: jnp.ndarray, action: jnp.ndarray, noise: NoiseParams) -> jnp.ndarray:
    """Commanded body-frame motion of an action with actuation noise. The noise's mean pushes along the motion
    (forward overshoots forward, a turn over-turns), and the other components get symmetric random signs."""
    k1, k2 = jax.random.split(key)
    base = nominal_delta(action)
    is_turn = (action == TURN_LEFT) | (action == TURN_RIGHT)
    mean = jnp.where(is_turn, noise.rotational_mean, noise.linear_mean)
    std = jnp.where(is_turn, noise.rotational_std, noise.linear_std)
    err = _tn(k1, mean, std)
    along = jnp.where(is_turn, jnp.array([0.0, 0.0, 1.0]), jnp.array([1.0, 0.0, 0.0]))
    motion_sign = jnp.where(action == TURN_RIGHT, -1.0, 1.0)
    random_sign = jnp.where(jax.random.bernoulli(k2, 0.5, (3,)), 1.0, -1.0)
    signed = jnp.where(along > 0, err * motion_sign, err * random_sign)
    moving = action != STOP
    return base + jnp.where(moving, noise.scale * signed, 0.0)


def wheel_speeds(delta: jnp.ndarray, duration: float, wheel_radius: float, wheel_base: float) -> jnp.ndarray:
    """Left/right wheel angular speeds (rad/s) of a diff drive realising the forward and yaw parts of `delta`."""
    v = delta[0] / duration
    w = delta[2] / duration
    return jnp.stack([(v - 0.5 * w * wheel_base) / wheel_radius, (v + 0.5 * w * wheel_base) / wheel_radius])


def chassis_twist(wheels: jnp.ndarray, lateral_slip: jnp.ndarray, wheel_radius: float, wheel_base: float):
    """Body-frame chassis velocity (vx, vy, wz) from wheel speeds plus the sideways slip of the noise model."""
    v = 0.5 * wheel_radius * (wheels[0] + wheels[1])
    w = wheel_radius * (wheels[1] - wheels[0]) / wheel_base
    return jnp.stack([v, lateral_slip, w])


def odometry(key: jnp.ndarray, true_delta: jnp.ndarray, noise: NoiseParams, moved: jnp.ndarray) -> jnp.ndarray:
    """Noisy odometry reading of one step's body-frame motion (no noise when the robot was told to stay)."""
    err = noise.odom_std * jax.random.truncated_normal(key, -3.0, 3.0, (3,))
    return true_delta + jnp.where(moved, noise.scale * err, 0.0)
