"""PPO as pure functions (paper eq. 15–20): GAE / bootstrapped reward-to-go, clipped surrogate, value loss, entropy.

`ppo_update` runs epochs × minibatches of one optax update each under `lax.scan`, for any policy given as
`evaluate(params, batch) -> (logits [N, A], values [N])` over a flat batch of N samples.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import flax.struct
import jax
import jax.numpy as jnp
import optax


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    lr: float = 2.5e-4
    clip: float = 0.2
    epochs: int = 4
    minibatches: int = 4
    gamma: float = 0.99
    lam: float = 0.95
    value_coef: float = 0.5
    entropy_coef: float = 1e-3
    max_grad_norm: float = 0.5
    # Value head predicts returns standardised by running statistics (`ValueNorm`): with the paper's slack of
    # -0.3 per step local returns sit near -30, and an unscaled value loss would dominate the shared trunk's
    # clipped gradient, leaving the policy almost no update.
    normalize_value: bool = True
    value_norm_decay: float = 0.95  # EMA decay of the return statistics per update


@flax.struct.dataclass
class ValueNorm:
    """Running mean and variance of the value targets (float32 scalars); count = updates seen (0: none yet)."""

    mean: jnp.ndarray
    var: jnp.ndarray
    count: jnp.ndarray


def value_norm_init() -> ValueNorm:
    return ValueNorm(mean=jnp.float32(0.0), var=jnp.float32(1.0), count=jnp.int32(0))


def value_norm_update(vn: ValueNorm, x, decay: float) -> ValueNorm:
    """Fold the moments of the batch `x` (any shape) in: the first batch sets them, later ones by EMA."""
    m, v = jnp.mean(x), jnp.var(x)
    first = vn.count == 0
    mean = jnp.where(first, m, decay * vn.mean + (1.0 - decay) * m)
    # Mixture variance: the batch's spread plus the shift of its mean from the running one.
    var = jnp.where(first, v, decay * vn.var + (1.0 - decay) * (v + decay * (m - vn.mean) ** 2))
    return ValueNorm(mean=mean, var=var, count=vn.count + 1)


def normalize(vn: ValueNorm, x, enabled: bool = True):
    return (x - vn.mean) / jnp.sqrt(vn.var + 1e-6) if enabled else x


def denormalize(vn: ValueNorm, x, enabled: bool = True):
    return x * jnp.sqrt(vn.var + 1e-6) + vn.mean if enabled else x


def value_targets(cfg: PPOConfig, vn: ValueNorm, rewards, values, dones, last_value):
    """GAE with a value head that predicts normalised returns: `values` [T, B] and `last_value` [B] are the head's
    outputs (normalised by `vn` when cfg.normalize_value). Returns (advantages, returns for the value loss in the
    head's units, updated ValueNorm); advantages are in reward units."""
    on = cfg.normalize_value
    adv, ret = gae(rewards, denormalize(vn, values, on), dones, denormalize(vn, last_value, on), cfg.gamma, cfg.lam)
    vn = value_norm_update(vn, ret, cfg.value_norm_decay)
    return adv, normalize(vn, ret, on), vn


def gae(rewards, values, dones, last_value, gamma: float, lam: float):
    """Generalised advantage estimation by a reverse `lax.scan`.

    rewards, values, dones: float32[T, B] (dones[t] = episode ended after step t, so no bootstrap across it);
    last_value float32[B] = V(s_T). Returns (advantages, returns) float32[T, B]; returns = advantages + values is the
    bootstrapped reward-to-go of eq. (15) (lam = 1 gives it exactly).
    """

    def body(carry, x):
        adv_next, v_next = carry
        r, v, d = x
        nonterminal = 1.0 - d
        delta = r + gamma * v_next * nonterminal - v
        adv = delta + gamma * lam * nonterminal * adv_next
        return (adv, v), adv

    init = (jnp.zeros_like(last_value), last_value)
    _, adv = jax.lax.scan(body, init, (rewards, values, dones.astype(jnp.float32)), reverse=True)
    return adv, adv + values


@flax.struct.dataclass
class PPOBatch:
    """N units (samples, or whole sequences for a recurrent policy): inputs any pytree with leading N; actions
    int32[N, ...], old_logp, advantages, returns, mask (1 = sample counts) float32[N, ...] of the same shape;
    expert int32[N, ...] an optional teacher's action per sample (-1: none) for the imitation term.
    Minibatches split the leading axis, so a sequence stays whole."""

    inputs: object
    actions: jnp.ndarray
    old_logp: jnp.ndarray
    advantages: jnp.ndarray
    returns: jnp.ndarray
    mask: jnp.ndarray
    expert: jnp.ndarray | None = None


@flax.struct.dataclass
class PPOStats:
    loss: jnp.ndarray
    policy_loss: jnp.ndarray
    value_loss: jnp.ndarray
    entropy: jnp.ndarray
    approx_kl: jnp.ndarray
    clip_frac: jnp.ndarray
    imitation: jnp.ndarray  # cross-entropy to the expert's actions on the labelled samples (0 without labels)


def ppo_loss(logits, values, batch: PPOBatch, cfg: PPOConfig, normalize_adv: bool = True, imitation_coef=0.0):
    """Eq. (20): L = L_clip + c1 L_VF - c2 H over all samples (any leading shape), plus imitation_coef x the
    cross-entropy to `batch.expert` on the samples it labels (on-policy states, teacher's actions: DAgger-style).
    Returns (loss, PPOStats)."""
    logits = logits.reshape(-1, logits.shape[-1])
    values = values.reshape(-1)
    batch = jax.tree_util.tree_map(lambda x: x.reshape(-1), batch.replace(inputs=None))
    logp_all = jax.nn.log_softmax(logits)
    logp = jnp.take_along_axis(logp_all, batch.actions[:, None], axis=-1)[:, 0]
    w = batch.mask
    n = jnp.maximum(w.sum(), 1.0)
    adv = batch.advantages
    if normalize_adv:
        mean = (adv * w).sum() / n
        std = jnp.sqrt((((adv - mean) ** 2) * w).sum() / n) + 1e-8
        adv = (adv - mean) / std
    ratio = jnp.exp(logp - batch.old_logp)
    surr = jnp.minimum(ratio * adv, jnp.clip(ratio, 1.0 - cfg.clip, 1.0 + cfg.clip) * adv)
    policy_loss = -(surr * w).sum() / n
    value_loss = (((values - batch.returns) ** 2) * w).sum() / n
    probs = jnp.exp(logp_all)
    entropy = (-(probs * logp_all).sum(-1) * w).sum() / n
    loss = policy_loss + cfg.value_coef * value_loss - cfg.entropy_coef * entropy
    kl = ((batch.old_logp - logp) * w).sum() / n
    clip_frac = ((jnp.abs(ratio - 1.0) > cfg.clip) * w).sum() / n
    if batch.expert is None:
        imitation = jnp.float32(0.0)
    else:
        we = w * (batch.expert >= 0)
        logp_expert = jnp.take_along_axis(logp_all, jnp.maximum(batch.expert, 0)[:, None], axis=-1)[:, 0]
        imitation = -(logp_expert * we).sum() / jnp.maximum(we.sum(), 1.0)
        loss = loss + imitation_coef * imitation
    return loss, PPOStats(loss, policy_loss, value_loss, entropy, kl, clip_frac, imitation)


def make_optimizer(cfg: PPOConfig) -> optax.GradientTransformation:
    return optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(cfg.lr, eps=1e-5))


@jax.named_scope("ppo_update")  # names its ops in profiles (bench.trace_top)
def ppo_update(
    params,
    opt_state,
    batch: PPOBatch,
    key,
    evaluate: Callable,
    optimizer: optax.GradientTransformation,
    cfg: PPOConfig,
    imitation_coef=0.0,
):
    """cfg.epochs passes over `batch` in cfg.minibatches shuffled minibatches (`imitation_coef`, traced, weighs
    the cross-entropy to `batch.expert`). Returns (params, opt_state, stats averaged over all minibatch
    updates)."""
    n = batch.actions.shape[0]
    mb = n // cfg.minibatches
    if mb == 0:
        raise ValueError(f"PPO batch of {n} samples cannot be split into {cfg.minibatches} minibatches")

    def loss_fn(p, mbatch):
        logits, values = evaluate(p, mbatch.inputs)
        return ppo_loss(logits, values, mbatch, cfg, imitation_coef=imitation_coef)

    def minibatch_step(carry, idx):
        p, o = carry
        mbatch = jax.tree_util.tree_map(lambda x: x[idx], batch)
        (_, stats), grads = jax.value_and_grad(loss_fn, has_aux=True)(p, mbatch)
        updates, o = optimizer.update(grads, o, p)
        return (optax.apply_updates(p, updates), o), stats

    def epoch(carry, k):
        perm = jax.random.permutation(k, n)[: mb * cfg.minibatches].reshape(cfg.minibatches, mb)
        return jax.lax.scan(minibatch_step, carry, perm)

    (params, opt_state), stats = jax.lax.scan(epoch, (params, opt_state), jax.random.split(key, cfg.epochs))
    return params, opt_state, jax.tree_util.tree_map(jnp.mean, stats)
