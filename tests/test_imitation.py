"""The Local Policy's teacher and warm start (training/imitation.py)."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from tvenet_jax.agents.frontier import steer
from tvenet_jax.core.config import ImitationConfig
from tvenet_jax.networks.factory import Nets, NetworksConfig
from tvenet_jax.training.imitation import teacher_actions, warm_start_local


def test_teacher_labels_only_steps_with_a_plan():
    phi = jnp.array([0.0, 1.0, -1.0, 0.1])
    found = jnp.array([True, True, True, False])
    np.testing.assert_array_equal(teacher_actions(ImitationConfig(cone_deg=15.0), phi, found), [0, 1, 2, -1])


def test_warm_start_teaches_the_planner_direction_to_the_rollout_policy():
    """After the warm start, the policy as the agent runs it (one step at a time, GRU state carried) drives the
    teacher's action on fresh goals and frames; the untrained one does not. The encoder is left to RL."""
    nets = Nets(NetworksConfig.small(ego_size=64))
    lp = nets.local_policy
    variables = lp.init(jax.random.PRNGKey(0))
    frames = jax.random.randint(jax.random.PRNGKey(1), (64, 64, 64, 3), 0, 256).astype(jnp.uint8)
    cfg = dataclasses.replace(ImitationConfig(), warmup_steps=200)
    trained, losses, _ = jax.jit(lambda v, f, k: warm_start_local(lp, v, f, k, cfg, 1.0, 200))(
        variables, frames, jax.random.PRNGKey(2)
    )
    assert float(losses[-20:].mean()) < 0.3 * float(losses[:5].mean())

    k_rgb, k_phi = jax.random.split(jax.random.PRNGKey(3))
    rgb = jax.random.uniform(k_rgb, (10, 32, 64, 64, 3))
    phi = jax.random.uniform(k_phi, (10, 32), minval=-math.pi, maxval=math.pi)
    labels = steer(phi, math.radians(cfg.cone_deg))

    apply = jax.jit(lp.apply)

    def agreement(v):
        h, hits = lp.initial_carry(32), []
        for t in range(10):
            logits, _, h = apply(v, rgb[t], jnp.full(32, 0.5), phi[t], jnp.full(32, t, jnp.int32), h)
            hits.append(jnp.argmax(logits[:, :3], -1) == labels[t])
        return float(jnp.mean(jnp.stack(hits)))

    assert agreement(trained) > 0.9 and agreement(variables) < 0.6
    enc = lambda v: jax.tree_util.tree_leaves(v["params"]["encoder"])  # noqa: E731
    for a, b in zip(enc(trained), enc(variables), strict=True):
        np.testing.assert_array_equal(a, b)
