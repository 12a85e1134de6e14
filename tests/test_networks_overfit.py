"""Each mapper (TFPM, ResNet-18) must overfit a small fixed batch of synthetic frames to near-zero BCE.

Frames are rendered procedurally with the project's camera model (docs/CONVENTIONS.md: square image, HFOV
90 deg, camera 0.21 m high, no tilt): a textured floor up to a wall made of two flat segments at random
distances, and the egocentric target derived from the same geometry (free floor in the view frustum before
the wall, the wall's first 10 cm occupied, the rest unexplored).
"""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from tvenet_jax.constants import MAP_RES_M
from tvenet_jax.networks import NetworksConfig, make_mapper

CAM_H = 0.21
WALL_THICK_M = 0.1


def synthetic_batch(n: int, s: int, v: int, seed: int = 0):
    """(rgb float32[n, s, s, 3] in [0, 1], target float32[n, v, v, 2]) from the same random geometry."""
    rng = np.random.default_rng(seed)
    f = (s / 2) / np.tan(np.pi / 4)
    rows, cols = np.mgrid[0:s, 0:s].astype(np.float64) + 0.5
    i, j = np.mgrid[0:v, 0:v].astype(np.float64) + 0.5
    cell_x, cell_y = (v - i) * MAP_RES_M, (v / 2 - j) * MAP_RES_M
    cell_u = s / 2 - cell_y * f / cell_x  # image column through each ego cell centre
    rgbs, targets = [], []
    for _ in range(n):
        split = rng.uniform(0.3, 0.7) * s
        d = rng.uniform(0.4, 1.4, size=2)
        floor_c, wall_c = rng.uniform(0.2, 0.9, 3), rng.uniform(0.2, 0.9, 3)
        wall_d = np.where(cols < split, d[0], d[1])
        with np.errstate(divide="ignore"):
            floor_x = np.where(rows > s / 2, CAM_H * f / (rows - s / 2), 1e3)  # planar depth of floor hit
        is_floor = floor_x < wall_d
        checker = ((np.floor(floor_x / 0.25) + np.floor(floor_x * (cols - s / 2) / f / 0.25)) % 2)[..., None]
        floor = floor_c * (0.75 + 0.15 * checker) * (1.0 - 0.25 * np.clip(floor_x / 3, 0, 1))[..., None]
        wall = wall_c * (0.6 + 0.4 * rows[..., None] / s)
        rgb = np.where(is_floor[..., None], floor, wall)
        rgbs.append(np.clip(rgb + rng.normal(0, 0.01, rgb.shape), 0, 1))

        in_fov = (cell_u >= 0) & (cell_u < s)
        cell_wall = np.where(cell_u < split, d[0], d[1])
        free = in_fov & (cell_x < cell_wall)
        occ = in_fov & (cell_x >= cell_wall) & (cell_x < cell_wall + WALL_THICK_M)
        targets.append(np.stack([occ, free | occ], -1))
    return jnp.asarray(np.stack(rgbs), jnp.float32), jnp.asarray(np.stack(targets), jnp.float32)


def test_synthetic_targets_are_nontrivial():
    rgb, tgt = synthetic_batch(6, 64, 32)
    assert rgb.shape == (6, 64, 64, 3) and tgt.shape == (6, 32, 32, 2)
    occ, exp = tgt[..., 0].mean(), tgt[..., 1].mean()
    assert 0.02 < occ < 0.3 and 0.1 < exp < 0.8
    assert float(jnp.abs(tgt[0] - tgt[1]).sum()) > 10  # frames differ


def _overfit(kind: str, steps: int, lr: float):
    cfg = NetworksConfig.tiny(kind).mapper
    net = make_mapper(cfg)
    rgb, tgt = synthetic_batch(4, cfg.image_size, cfg.map_size)
    variables = net.init(jax.random.key(0), rgb)
    # One flat vector: far fewer XLA fusions to compile. Clipped: batch-norm over 4 frames makes plain Adam spike
    # late in the run (tiny TFPM: BCE 0.01 -> 0.26 at step 180), so whether a fixed step count ended near zero
    # depended on float rounding (XLA's optimisation level flipped this test).
    opt = optax.flatten(optax.chain(optax.clip_by_global_norm(1.0), optax.adam(lr)))

    def loss_fn(params, stats):
        out, upd = net.apply({"params": params, "batch_stats": stats}, rgb, train=True)
        return optax.sigmoid_binary_cross_entropy(out.logits, tgt).mean(), upd["batch_stats"]

    def step(carry, _):
        params, stats, opt_state = carry
        (loss, stats), grads = jax.value_and_grad(loss_fn, has_aux=True)(params, stats)
        updates, opt_state = opt.update(grads, opt_state, params)
        return (optax.apply_updates(params, updates), stats, opt_state), loss

    @jax.jit
    def train(params, stats):
        carry, losses = jax.lax.scan(step, (params, stats, opt.init(params)), None, length=steps)
        return carry[0], carry[1], losses

    params, stats, losses = train(variables["params"], variables["batch_stats"])
    out_eval = jax.jit(net.apply)({"params": params, "batch_stats": stats}, rgb)
    final_eval = optax.sigmoid_binary_cross_entropy(out_eval.logits, tgt).mean()
    return float(losses[0]), float(losses[-5:].mean()), float(final_eval)


# ~30 s (TFPM) and ~15 s (ResNet) on the idle 2-core dev machine, most of it XLA compilation. Measured final
# train BCE: TFPM 0.004-0.010, ResNet 0.014-0.016 (default and the suite's XLA flags), bars 0.063 / 0.069.
@pytest.mark.parametrize("kind, steps", [("tfpm", 150), ("resnet18", 60)])
def test_mapper_overfits_fixed_batch(kind, steps):
    initial, final_train, final_eval = _overfit(kind, steps=steps, lr=5e-3)
    assert initial > 0.4  # untrained: near log(2)
    assert final_train < 0.1 * initial, (initial, final_train)  # mean BCE of the last 5 steps (train mode)
    assert final_eval < 0.3 * initial, (initial, final_eval)  # eval mode, running BN statistics
