"""Mixed precision (TrainConfig.precision): bf16 compute, float32 parameters, gradients and optimizer state."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from tvenet_jax.networks import NetworksConfig
from tvenet_jax.networks.base import resolve_compute_dtype
from tvenet_jax.networks.factory import Nets
from tvenet_jax.training.config import ConfigError, MapperTrainConfig, TrainConfig
from tvenet_jax.training.mapper import mapper_update_step
from tvenet_jax.training.replay import MapperSample

TINY = NetworksConfig.tiny()


def test_auto_precision_is_bf16_on_accelerators_and_float32_on_the_cpu():
    assert resolve_compute_dtype("auto", "cpu") is None and resolve_compute_dtype("auto", "gpu") == "bfloat16"
    assert resolve_compute_dtype("float32", "gpu") is None and resolve_compute_dtype("bfloat16", "cpu") == "bfloat16"
    with pytest.raises(ConfigError, match="precision"):
        TrainConfig(precision="fp16").validate()


@pytest.fixture(scope="module")
def nets():
    fp32, bf16 = Nets(TINY), Nets(TINY, "bfloat16")
    v = fp32.init(jax.random.key(0))
    rng = np.random.default_rng(1)  # the pose heads start at zero: give them weights so their outputs compare
    v["pose"] = jax.tree_util.tree_map(
        lambda x: x if np.asarray(x).any() else jnp.asarray(0.1 * rng.standard_normal(x.shape), x.dtype), v["pose"])
    return fp32, bf16, v


def _rel(a, b):
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-12)


def test_bf16_policies_return_float32_close_to_the_float32_ones(nets):
    """(The mapper and the pose estimator are compared through their update below.)"""
    fp32, bf16, v = nets
    for name in ("global_policy", "local_policy"):
        a, b = getattr(fp32, name), getattr(bf16, name)
        inputs = a.example_inputs(jax.random.key(1), 4)
        ref = jax.tree_util.tree_leaves(jax.jit(a.apply)(v[name], *inputs))
        got = jax.tree_util.tree_leaves(jax.jit(b.apply)(v[name], *inputs))
        errors = []
        for r, g in zip(ref, got, strict=True):
            assert g.dtype == r.dtype, (name, g.dtype)
            if jnp.issubdtype(r.dtype, jnp.floating):
                errors.append(_rel(g, r))
        assert errors and max(errors) < 0.05, (name, errors)  # bf16 keeps 8 bits of mantissa
        assert max(errors) > 0, name  # it did compute in bf16


def test_one_mapper_update_in_bf16_and_float32_gives_close_losses(nets):
    """The same update (TFPM + pose estimator, the TMF phase's step) in both precisions: losses within 1 %,
    parameters and optimizer state float32, gradients in the same direction (SGD, so the step is the gradient;
    Adam's first step is its sign)."""
    fp32, bf16, v = nets
    cfg = MapperTrainConfig(batch_size=4)
    rng = np.random.default_rng(0)
    s, m = TINY.mapper.image_size, TINY.mapper.map_size
    batch = MapperSample(
        rgb=jnp.asarray(rng.integers(0, 256, (4, s, s, 3)), jnp.uint8),
        ego_gt=jnp.asarray(rng.random((4, m, m, 2)) > 0.7, jnp.float32),
        ego_pred=jnp.asarray(rng.random((4, m, m, 2)), jnp.float16),
        prev_warped=jnp.asarray(rng.random((4, m, m, 2)), jnp.float16),
        pose_target=jnp.asarray(0.01 * rng.standard_normal((4, 3)), jnp.float32),
        pose_weight=jnp.ones(4, jnp.float32),
    )
    opt = optax.sgd(1e-3)
    trainable = {"mapper": v["mapper"]["params"], "pose": v["pose"]["params"]}
    results = {}
    for label, n in (("fp32", fp32), ("bf16", bf16)):
        step = jax.jit(lambda var, o, b, n=n: mapper_update_step(n, opt, cfg, var, o, b, jax.random.key(2)))
        results[label] = step(v, opt.init(trainable), batch)
    (v32, _, l32), (v16, o16, l16) = results["fp32"], results["bf16"]
    for a, b in zip(jax.tree_util.tree_leaves(step(v, opt.init(trainable), batch)),  # step: the bf16 one
                    jax.tree_util.tree_leaves(results["bf16"]), strict=True):
        np.testing.assert_array_equal(a, b)  # same seed, same result in bf16
    for a, b in zip(l32, l16, strict=True):
        assert abs(float(b) - float(a)) <= 0.01 * abs(float(a)) + 1e-6, (l32, l16)
    for leaf in jax.tree_util.tree_leaves((v16["mapper"], v16["pose"], o16)):
        assert not jnp.issubdtype(leaf.dtype, jnp.floating) or leaf.dtype == jnp.float32, leaf.dtype

    def step_of(new):
        pairs = zip(jax.tree_util.tree_leaves(new["mapper"]["params"]),
                    jax.tree_util.tree_leaves(v["mapper"]["params"]), strict=True)
        return np.concatenate([np.ravel(a - b) for a, b in pairs])

    d32, d16 = step_of(v32), step_of(v16)
    cos = float(d32 @ d16 / (np.linalg.norm(d32) * np.linalg.norm(d16)))
    assert cos > 0.9, cos  # measured 0.95 (bf16 rounding of the small gradients of deep layers)


def test_bf16_local_policy_steps_as_its_sequence_does(nets):
    """Acting (one step) and the PPO update (`apply_sequence`) run the same precision split: bf16 encoder,
    float32 GRU, so the update's log-probabilities are those the rollout sampled with."""
    _, bf16, v = nets
    lp = bf16.local_policy
    rgb, rho, phi, t, h = lp.example_inputs(jax.random.key(4), 3)
    logits, value, h1 = jax.jit(lp.apply)(v["local_policy"], rgb, rho, phi, t, h)
    seq = jax.jit(lp.apply_sequence)(v["local_policy"], rgb[None], rho[None], phi[None], t[None], h)
    np.testing.assert_allclose(seq[0][0], logits, atol=1e-5)
    np.testing.assert_allclose(seq[1][0], value, atol=1e-5)
    np.testing.assert_allclose(seq[2], h1, atol=1e-5)
