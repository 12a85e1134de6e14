"""PPO maths against plain references."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optax

from tvenet_jax.agents.frontier import steer
from tvenet_jax.constants import FORWARD, TURN_LEFT, TURN_RIGHT
from tvenet_jax.core.config import ImitationConfig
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


def test_value_norm_is_the_weighted_mixture_of_batch_moments():
    rng = np.random.default_rng(0)
    a, b = rng.normal(-30.0, 2.0, 500), rng.normal(-20.0, 5.0, 300)
    d = 0.9
    vn = ppo.value_norm_update(ppo.value_norm_init(), jnp.asarray(a), d)
    np.testing.assert_allclose([vn.mean, vn.var], [a.mean(), a.var()], rtol=1e-5)
    vn = ppo.value_norm_update(vn, jnp.asarray(b), d)
    # Reference: moments of the two samples weighted d and 1 - d.
    x = np.concatenate([a, b])
    w = np.concatenate([np.full(a.size, d / a.size), np.full(b.size, (1 - d) / b.size)])
    mean = (w * x).sum()
    np.testing.assert_allclose([vn.mean, vn.var], [mean, (w * (x - mean) ** 2).sum()], rtol=1e-5)


def test_value_targets_match_plain_gae_in_reward_units():
    rng = np.random.default_rng(1)
    r = rng.normal(-0.3, 0.2, (25, 4)).astype(np.float32)
    v_head = rng.normal(0.0, 1.0, (25, 4)).astype(np.float32)
    last = rng.normal(0.0, 1.0, 4).astype(np.float32)
    dones = np.zeros((25, 4), np.float32)
    vn = ppo.ValueNorm(mean=jnp.float32(-28.0), var=jnp.float32(9.0), count=jnp.int32(3))
    cfg = ppo.PPOConfig()
    adv, ret_head, vn2 = ppo.value_targets(cfg, vn, r, v_head, dones, last)
    v_raw, last_raw = v_head * 3.0 - 28.0, last * 3.0 - 28.0
    adv_ref, ret_ref = ppo.gae(r, v_raw, dones, last_raw, cfg.gamma, cfg.lam)
    np.testing.assert_allclose(adv, adv_ref, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(ppo.denormalize(vn2, ret_head), ret_ref, rtol=1e-4, atol=1e-3)
    off = dataclasses.replace(cfg, normalize_value=False)
    adv_off, ret_off, _ = ppo.value_targets(off, vn, r, v_raw, dones, last_raw)
    np.testing.assert_allclose(ret_off, ret_ref, rtol=1e-5)


def test_normalised_value_lets_a_shared_trunk_learn_under_slack_dominated_returns():
    """Returns near -30 (the paper's slack over ~100 steps) with a 25-point difference between actions: with the
    value head on normalised targets the shared trunk's clipped gradient goes to the policy and it picks the right
    action; the value loss stays O(1)."""
    cfg = ppo.PPOConfig(epochs=4, minibatches=2, lr=1e-3, entropy_coef=0.0)
    n, d = 256, 8
    x = jax.random.normal(jax.random.PRNGKey(0), (n, d))
    good = (x[:, 0] > 0).astype(jnp.int32)
    params = {
        "w": jax.random.normal(jax.random.PRNGKey(1), (d, 32)) * 0.3,
        "pi": jnp.zeros((32, 3)),
        "v": jnp.zeros((32,)),
    }

    def evaluate(p, inp):
        h = jnp.tanh(inp @ p["w"])
        return h @ p["pi"], h @ p["v"]

    opt = ppo.make_optimizer(cfg)

    @jax.jit
    def iteration(carry, key):
        params, st, vn = carry
        ka, kr, ku = jax.random.split(key, 3)
        logits, v = evaluate(params, x)
        a = jax.random.categorical(ka, logits)
        logp = jax.nn.log_softmax(logits)[jnp.arange(n), a]
        ret = (-0.3 + 0.25 * (a == good) + 0.1 * jax.random.normal(kr, (n,))) / (1 - cfg.gamma)
        adv, target, vn = ppo.value_targets(cfg, vn, ret[None], v[None], jnp.ones((1, n)), jnp.zeros(n))
        batch = ppo.PPOBatch(inputs=x, actions=a, old_logp=logp, advantages=adv[0], returns=target[0], mask=jnp.ones(n))
        params, st, stats = ppo.ppo_update(params, st, batch, ku, evaluate, opt, cfg)
        return (params, st, vn), stats.value_loss

    carry = (params, opt.init(params), ppo.value_norm_init())
    carry, value_loss = jax.lax.scan(iteration, carry, jax.random.split(jax.random.PRNGKey(2), 60))
    logits, _ = evaluate(carry[0], x)
    p_good = float(jnp.mean(jax.nn.softmax(logits)[jnp.arange(n), good]))
    assert p_good > 0.85, p_good  # unnormalised (normalize_value=False): ~0.80, value loss ~300
    assert float(value_loss[-1]) < 2.0


def test_imitation_term_is_the_cross_entropy_on_labelled_samples():
    logits = jnp.log(jnp.array([[0.5, 0.3, 0.2], [0.1, 0.6, 0.3], [0.2, 0.2, 0.6]]))
    base = dict(inputs=None, actions=jnp.array([0, 1, 2]), old_logp=jnp.log(jnp.array([0.5, 0.6, 0.6])),
                advantages=jnp.zeros(3), returns=jnp.zeros(3), mask=jnp.array([1.0, 1.0, 0.0]))
    cfg = ppo.PPOConfig(entropy_coef=0.0, value_coef=0.0)
    plain, _ = ppo.ppo_loss(logits, jnp.zeros(3), ppo.PPOBatch(**base), cfg, normalize_adv=False)
    # sample 0 labelled 2, sample 1 unlabelled (-1), sample 2 labelled but masked out
    batch = ppo.PPOBatch(**base, expert=jnp.array([2, -1, 0]))
    loss, stats = ppo.ppo_loss(logits, jnp.zeros(3), batch, cfg, normalize_adv=False, imitation_coef=0.5)
    np.testing.assert_allclose(stats.imitation, -np.log(0.2), rtol=1e-5)
    np.testing.assert_allclose(loss, plain + 0.5 * -np.log(0.2), rtol=1e-5)


def test_imitation_teaches_a_conditional_policy_that_rl_on_flat_advantages_does_not():
    """A policy over 4 contexts with zero advantages: only the imitation term moves it, to the teacher's action."""
    ctx = jnp.arange(64) % 4
    teacher = jnp.array([0, 1, 2, 1])[ctx]
    params = {"w": jnp.zeros((4, 4))}
    opt = optax.adam(0.05)
    cfg = ppo.PPOConfig(epochs=4, minibatches=2, entropy_coef=0.0, value_coef=0.0)
    batch = ppo.PPOBatch(inputs=ctx, actions=jnp.zeros(64, jnp.int32), old_logp=jnp.full(64, -np.log(4.0)),
                         advantages=jnp.zeros(64), returns=jnp.zeros(64), mask=jnp.ones(64), expert=teacher)
    evaluate = lambda p, x: (p["w"][x], jnp.zeros(x.shape[0]))  # noqa: E731
    update = jax.jit(lambda p, o, k, c: ppo.ppo_update(p, o, batch, k, evaluate, opt, cfg, imitation_coef=c))
    probs = {}
    for coef in (0.0, 1.0):
        p, o = params, opt.init(params)
        for i in range(10):
            p, o, stats = update(p, o, jax.random.PRNGKey(i), coef)
        probs[coef] = jax.nn.softmax(p["w"])[jnp.arange(4), jnp.array([0, 1, 2, 1])]
    np.testing.assert_allclose(probs[0.0], 0.25, atol=1e-3)
    assert float(probs[1.0].min()) > 0.9 and float(stats.imitation) < 0.2


def test_imitation_weight_decays_linearly_and_constant_without_decay():
    c = ImitationConfig(coef=2.0, decay_steps=100)
    np.testing.assert_allclose([c.weight(np.float32(s)) for s in (0, 50, 100, 400)], [2.0, 1.0, 0.0, 0.0])
    assert ImitationConfig(coef=0.5, decay_steps=0).weight(np.float32(1e6)) == 0.5


def test_steer_turns_towards_the_target_outside_the_cone():
    bearings = jnp.array([0.0, 0.2, -0.2, 1.0, -3.0, 0.3])
    np.testing.assert_array_equal(
        steer(bearings, 0.25), [FORWARD, FORWARD, FORWARD, TURN_LEFT, TURN_RIGHT, TURN_LEFT]
    )
