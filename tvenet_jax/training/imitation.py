"""The Local Policy's teacher: the planner's direction to the short-term goal (`ImitationConfig`).

Labels are the geometric rule the frontier agent drives by (`agents.tvenet.teacher_action`): turn towards the
short-term goal while its bearing exceeds the cone, else FORWARD. They depend on the bearing only, so the warm start can
teach them on any rendered frames with random goals before the first rollout; during training the same labels
on the policy's own states enter the local PPO loss (`ppo.ppo_loss`'s imitation term).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import optax

from tvenet_jax.agents.tvenet import teacher_action
from tvenet_jax.core.config import ImitationConfig
from tvenet_jax.networks.local_policy import LocalPolicyNetwork


def teacher_actions(cfg: ImitationConfig, phi, found):
    """int32 labels of phi's shape: the planner's action for bearing phi (rad), -1 where no plan was found."""
    return jnp.where(found, teacher_action(phi, cfg.cone_deg), -1)


def warm_start_local(
    net: LocalPolicyNetwork, variables, frames_rgb, key, cfg: ImitationConfig, max_rho: float, max_t: int
):
    """Behaviour cloning of the teacher before any rollout: `cfg.warmup_steps` Adam steps (lr `cfg.warmup_lr`) on
    `cfg.warmup_batch` sequences of `cfg.warmup_seq` steps, each step a frame drawn from frames_rgb
    uint8[N, S, S, 3] with a random goal (rho uniform in (0, max_rho] m, phi uniform on the circle) and episode
    time (below max_t), the GRU run from a zero state through the sequence as in a rollout. The labels do not
    depend on the image, so the encoder is left to RL: its features are computed once and only the embeddings,
    GRU and heads learn. Returns (variables, losses float32[steps], greedy accuracy float32[steps])."""
    opt = optax.adam(cfg.warmup_lr)
    params = variables["params"]
    feats = net.apply(variables, frames_rgb.astype(jnp.float32) / 255.0, method="encode")
    n, b, tt = feats.shape[0], cfg.warmup_batch, cfg.warmup_seq

    def step(carry, k):
        p, o = carry
        k_idx, k_rho, k_phi, k_t = jax.random.split(k, 4)
        f = feats[jax.random.randint(k_idx, (tt, b), 0, n)]
        rho = jax.random.uniform(k_rho, (tt, b), minval=0.02, maxval=max_rho)
        phi = jax.random.uniform(k_phi, (tt, b), minval=-math.pi, maxval=math.pi)
        t = jax.random.randint(k_t, (tt, b), 0, max_t)
        labels = teacher_action(phi, cfg.cone_deg)

        def loss_fn(q):
            v = {**variables, "params": q}

            def gru(h, x):
                logits, _, h = net.module.apply(v, x, h, method="core")
                return h, logits

            x = jax.vmap(lambda *a: net.module.apply(v, *a, method="goal_features"))(f, rho, phi, t)
            _, logits = jax.lax.scan(gru, net.initial_carry(b), x)
            logp = jax.nn.log_softmax(logits)
            loss = -jnp.take_along_axis(logp, labels[..., None], axis=-1).mean()
            return loss, (jnp.argmax(logits, -1) == labels).mean()

        (loss, acc), grads = jax.value_and_grad(loss_fn, has_aux=True)(p)
        upd, o = opt.update(grads, o, p)
        return (optax.apply_updates(p, upd), o), (loss, acc)

    (params, _), (losses, accs) = jax.lax.scan(
        step, (params, opt.init(params)), jax.random.split(key, cfg.warmup_steps)
    )
    return {**variables, "params": params}, losses, accs
