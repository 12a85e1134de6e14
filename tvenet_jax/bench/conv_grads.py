"""A/B of the convolution gradients: autodiff's (`conv_ops.lax_conv2d`, what `conv_ops.conv2d` uses off the CPU)
against the hand-written VJP (`conv_ops.cpu_conv2d`, the CPU backend's), for the Global Policy and the mapper.

    python -m tvenet_jax.bench.conv_grads [--config paper] [--global-batch 640] [--mapper-batch 720]

Prints compile s, ms per gradient (inside a `fori_loop`, as in training) and XLA's temp memory per variant. Each
variant runs in this one process (the hand-written one by swapping `conv2d` in `conv_ops` and `layers` for the
measurement), so the variant compiled second reuses GPU autotuning results: compare run times, not compile times.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

from tvenet_jax.bench import provenance


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m tvenet_jax.bench.conv_grads")
    p.add_argument("--config", default="paper")
    p.add_argument("--global-batch", type=int, default=640)
    p.add_argument("--mapper-batch", type=int, default=720)
    p.add_argument("--dtype", default="bfloat16")
    args = p.parse_args(argv)

    import jax

    from train.run import load_config
    from tvenet_jax.networks import conv_ops, layers
    from tvenet_jax.networks.factory import make_global_policy, make_mapper

    cfg = load_config(args.config, [])
    print(provenance.header("tvenet_jax.bench.conv_grads", sys.argv[1:] if argv is None else argv))
    print(f"compute {args.dtype}")
    default = conv_ops.conv2d
    cases = [("global_policy", make_global_policy(cfg.nets.global_policy), args.global_batch),
             ("mapper", make_mapper(cfg.nets.mapper), args.mapper_batch)]
    try:
        for name, net, batch in cases:
            net = dataclasses.replace(net, compute_dtype=args.dtype)
            variables = net.init(jax.random.key(0))
            inputs = net.example_inputs(jax.random.key(1), batch)
            for variant, fn in (("autodiff", conv_ops.lax_conv2d), ("hand-written", conv_ops.cpu_conv2d)):
                conv_ops.conv2d = layers.conv2d = fn
                print(f"{name:14s} batch {batch:4d} {variant:12s} " + time_grad(net, variables, inputs), flush=True)
    finally:
        conv_ops.conv2d = layers.conv2d = default
    return 0


def time_grad(net, variables, inputs, steps: int = 4) -> str:
    """"compile s, ms / gradient, temp GiB" of `steps` gradient steps of `net` inside a `fori_loop` (also used by
    `bench.lp_grads`)."""
    import jax
    import jax.numpy as jnp

    def loss(params):
        out = net.apply({**variables, "params": params}, *inputs)
        return sum(jnp.mean(x.astype(jnp.float32) ** 2) for x in jax.tree_util.tree_leaves(out))

    grad = jax.grad(loss)

    def run(params):
        step = lambda i, q: jax.tree_util.tree_map(lambda a, g: a - 1e-6 * g, q, grad(q))  # noqa: E731
        return jax.lax.fori_loop(0, steps, step, params)

    t = time.time()
    compiled = jax.jit(run).lower(variables["params"]).compile()
    compile_s = time.time() - t
    jax.block_until_ready(compiled(variables["params"]))
    t = time.time()
    jax.block_until_ready(compiled(variables["params"]))
    ms = (time.time() - t) / steps * 1e3
    temp = compiled.memory_analysis().temp_size_in_bytes / 2**30
    return f"compile {compile_s:5.1f} s, {ms:7.1f} ms / gradient, temp {temp:.2f} GiB"


if __name__ == "__main__":
    raise SystemExit(main())
