"""A/B of the Local Policy's gradient at a PPO minibatch: its embeddings and stem max-pool as they are
(`layers.OneHotEmbed`, `layers.max_pool`: no scatter in the backward) against Flax's `nn.Embed` and
`nn.max_pool` (a scatter-add and XLA's select_and_scatter), which it used before 2026-12-25.

    python -m tvenet_jax.bench.lp_grads [--config paper] [--batch 400] [--dtype bfloat16]

The minibatch is shaped like a training one: `batch // 25` envs × 25 consecutive steps (the step embedding's
indices repeat as in a segment), goal distances and angles spread over their buckets. Prints compile s, ms per
gradient (inside a `fori_loop`) and XLA's temp memory per variant; both run in this one process (the old one by
swapping the layers in `local_policy` and `resnet` for the measurement), so compare run times, not compile times.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

from tvenet_jax.bench import provenance


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m tvenet_jax.bench.lp_grads")
    p.add_argument("--config", default="paper")
    p.add_argument("--batch", type=int, default=400)
    p.add_argument("--dtype", default="bfloat16")
    args = p.parse_args(argv)

    import flax.linen as nn
    import jax
    import jax.numpy as jnp

    from train.run import load_config
    from tvenet_jax.bench.conv_grads import time_grad
    from tvenet_jax.networks import layers, local_policy, resnet
    from tvenet_jax.networks.factory import make_local_policy

    cfg = load_config(args.config, [])
    lp = cfg.nets.local_policy
    print(provenance.header("tvenet_jax.bench.lp_grads", sys.argv[1:] if argv is None else argv))
    print(f"compute {args.dtype}")
    net = dataclasses.replace(make_local_policy(lp), compute_dtype=args.dtype)
    k = jax.random.split(jax.random.key(0), 4)
    b = args.batch
    rgb, _, _, _, h = net.example_inputs(k[0], b)
    log_rho = jnp.log(jnp.array([lp.rho_buckets.low, lp.rho_buckets.high]))
    rho = jnp.exp(jax.random.uniform(k[1], (b,), minval=log_rho[0], maxval=log_rho[1]))
    phi = jax.random.uniform(k[2], (b,), minval=-jnp.pi, maxval=jnp.pi)
    t = jnp.tile(jnp.arange(25, dtype=jnp.int32) + 100, -(-b // 25))[:b]
    inputs = (rgb, rho, phi, t, h)
    variables = net.init(jax.random.key(1))
    flax_pool = lambda x, w, s, pad: nn.max_pool(x, (w, w), (s, s), ((pad, pad), (pad, pad)))  # noqa: E731
    try:
        for variant, embed, pool in (("one-hot + strided pool", layers.OneHotEmbed, layers.max_pool),
                                     ("nn.Embed + nn.max_pool", nn.Embed, flax_pool)):
            local_policy.OneHotEmbed, resnet.max_pool = embed, pool
            print(f"local_policy batch {b:4d} {variant:24s} " + time_grad(net, variables, inputs), flush=True)
    finally:
        local_policy.OneHotEmbed, resnet.max_pool = layers.OneHotEmbed, layers.max_pool
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
