"""PPO maths against plain references."""

import jax
import jax.numpy as jnp
import numpy as np
import optax

from tvenet_jax.training import ppo


def _gae_loop(rewards, values, dones, last_value, gamma, lam):
    t_len = rewards.shape[0]
    adv = np.zeros_like(rewards)
    next_adv = np.zeros_like(last_value)
    next_v = last_value
    for t in reversed(range(t_len)):
        nonterminal = 1.0 - dones[t]
        delta = rewards[t] + gamma * next_v * nonterminal - values[t]
        next_adv = delta + gamma * lam * nonterminal * next_adv
        adv[t] = next_adv
        next_v = values[t]
    return adv, adv + values


def test_scanned_gae_equals_plain_loop():
    rng = np.random.default_rng(0)
    r, v = rng.normal(size=(25, 6)).astype(np.float32), rng.normal(size=(25, 6)).astype(np.float32)
    d = (rng.random((25, 6)) < 0.1).astype(np.float32)
    last = rng.normal(size=(6,)).astype(np.float32)
    adv, ret = ppo.gae(jnp.asarray(r), jnp.asarray(v), jnp.asarray(d), jnp.asarray(last), 0.99, 0.95)
    ref_adv, ref_ret = _gae_loop(r, v, d, last, 0.99, 0.95)
    np.testing.assert_allclose(adv, ref_adv, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(ret, ref_ret, rtol=1e-5, atol=1e-5)


def test_lambda_one_gives_bootstrapped_reward_to_go():
    """Eq. (15): R_t = gamma^(T-t) v_T + sum_t' gamma^(t'-t) r_t'."""
    r = np.array([[1.0], [2.0], [3.0]], np.float32)
    v = np.zeros_like(r)
    _, ret = ppo.gae(jnp.asarray(r), jnp.asarray(v), jnp.zeros_like(jnp.asarray(r)), jnp.array([10.0]), 0.5, 1.0)
    np.testing.assert_allclose(ret[:, 0], [1 + 0.5 * 2 + 0.25 * 3 + 0.125 * 10, 2 + 0.5 * 3 + 0.25 * 10, 3 + 5.0])


def test_ppo_loss_matches_hand_computation():
    logits = jnp.log(jnp.array([[0.5, 0.5], [0.2, 0.8]]))
    values = jnp.array([1.0, 0.0])
    batch = ppo.PPOBatch(
        inputs=None,
        actions=jnp.array([0, 1]),
        old_logp=jnp.log(jnp.array([0.25, 0.8])),
        advantages=jnp.array([2.0, -1.0]),
        returns=jnp.array([0.0, 1.0]),
        mask=jnp.ones(2),
    )
    cfg = ppo.PPOConfig(clip=0.2, value_coef=0.5, entropy_coef=0.01)
    loss, stats = ppo.ppo_loss(logits, values, batch, cfg, normalize_adv=False)
    # sample 0: ratio 2 -> clipped 1.2 * 2 = 2.4 (min(4, 2.4)); sample 1: ratio 1 -> -1
    policy = -(2.4 + -1.0) / 2
    value = ((1 - 0) ** 2 + (0 - 1) ** 2) / 2
    ent = (np.log(2) + -(0.2 * np.log(0.2) + 0.8 * np.log(0.8))) / 2
    np.testing.assert_allclose(stats.policy_loss, policy, rtol=1e-5)
    np.testing.assert_allclose(stats.value_loss, value, rtol=1e-5)
    np.testing.assert_allclose(stats.entropy, ent, rtol=1e-5)
    np.testing.assert_allclose(loss, policy + 0.5 * value - 0.01 * ent, rtol=1e-5)
    np.testing.assert_allclose(stats.clip_frac, 0.5)


def test_ppo_update_improves_a_bandit():
    """A 3-armed bandit: PPO moves probability to the arm with positive advantage."""
    params = {"w": jnp.zeros(3)}
    opt = optax.adam(0.1)
    cfg = ppo.PPOConfig(epochs=4, minibatches=2, entropy_coef=0.0, value_coef=0.0)
    actions = jnp.array([0, 1, 2, 0, 1, 2, 0, 1])
    adv = jnp.where(actions == 2, 1.0, -0.5)
    batch = ppo.PPOBatch(
        inputs=jnp.zeros(8),
        actions=actions,
        old_logp=jnp.full(8, -np.log(3.0)),
        advantages=adv,
        returns=jnp.zeros(8),
        mask=jnp.ones(8),
    )
    evaluate = lambda p, x: (jnp.broadcast_to(p["w"], (x.shape[0], 3)), jnp.zeros(x.shape[0]))  # noqa: E731
    new, _, stats = ppo.ppo_update(params, opt.init(params), batch, jax.random.PRNGKey(0), evaluate, opt, cfg)
    probs = jax.nn.softmax(new["w"])
    assert probs[2] > 0.4 and float(stats.approx_kl) >= 0.0
