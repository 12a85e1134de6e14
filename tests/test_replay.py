"""The mapper replay (agent steps and seeded views) and the mapper's losses (pose term weights, weighted BCE)."""

import jax
import jax.numpy as jnp
import numpy as np
import optax

from tvenet_jax.agents.tvenet import Nets
from tvenet_jax.core.config import NetworksConfig
from tvenet_jax.training import replay
from tvenet_jax.training.mapper import mapper_loss


def _agent_samples(n, s=64, v=32, seed=0):
    rng = np.random.default_rng(seed)
    return replay.MapperSample(
        rgb=jnp.asarray(rng.integers(0, 255, (n, s, s, 3)), jnp.uint8),
        ego_gt=jnp.asarray(rng.random((n, v, v, 2)) > 0.5, jnp.float32),
        ego_pred=jnp.asarray(rng.random((n, v, v, 2)), jnp.float16),
        prev_warped=jnp.asarray(rng.random((n, v, v, 2)), jnp.float16),
        pose_target=jnp.asarray(rng.normal(size=(n, 3)) * 0.01, jnp.float32),
        pose_weight=jnp.ones((n,), jnp.float32),
    )


def test_seeded_views_train_the_mapper_only_and_age_out_like_any_sample():
    rep = replay.init_replay(6, 64, 32)
    views = _agent_samples(4, seed=1)
    rep = replay.seed_views(rep, views.rgb, views.ego_gt)
    assert int(rep.size) == 4 and int(rep.ptr) == 4
    np.testing.assert_array_equal(rep.data.pose_weight[:4], 0.0)
    np.testing.assert_array_equal(rep.data.ego_gt[:4], views.ego_gt)
    rep = replay.add(rep, _agent_samples(4, seed=2))  # ring: overwrites the two oldest views
    assert int(rep.size) == 6
    np.testing.assert_array_equal(rep.data.pose_weight, [1, 1, 0, 0, 1, 1])


def test_pose_loss_ignores_samples_of_weight_zero_and_is_the_plain_mse_otherwise():
    cfg = NetworksConfig.tiny()
    nets = Nets(cfg)
    variables = nets.init(jax.random.PRNGKey(0))
    batch = _agent_samples(4)
    key = jax.random.PRNGKey(3)

    def pose_mse(b):
        return float(mapper_loss(nets, variables, b, key, pose_coef=1.0)[1][1])

    w = jnp.asarray([1.0, 0.0, 1.0, 0.0])
    far = batch.pose_target.at[jnp.asarray([1, 3])].set(1e3)
    masked = pose_mse(batch.replace(pose_weight=w))
    assert masked == pose_mse(batch.replace(pose_weight=w, pose_target=far))  # weight 0: not in the loss
    assert pose_mse(batch.replace(pose_target=far)) > 1e4 * masked  # weight 1: in the loss


def test_bce_is_plain_at_weight_one_and_weights_occupied_cells_in_both_channels():
    from tvenet_jax.training.mapper import bce_with_logits

    rng = np.random.default_rng(0)
    logits = jnp.asarray(rng.normal(size=(3, 5, 5, 2)), jnp.float32)
    targets = jnp.asarray(rng.random((3, 5, 5, 2)) > 0.5, jnp.float32)
    plain = np.mean(np.asarray(optax.sigmoid_binary_cross_entropy(logits, targets)))
    np.testing.assert_allclose(float(bce_with_logits(logits, targets)), plain, rtol=1e-6)
    # one occupied-and-explored cell and one free-explored cell, by hand: ln 2 per term at logit 0
    z = jnp.zeros((2, 2))
    t = jnp.asarray([[1.0, 1.0], [0.0, 1.0]])
    ln2 = np.log(2.0)
    expect = (8 * ln2 + 8 * ln2 + ln2 + ln2) / 4  # occupied cell: both channels x8; free cell: plain
    np.testing.assert_allclose(float(bce_with_logits(z, t, occupied_pos_weight=8.0)), expect, rtol=1e-6)
