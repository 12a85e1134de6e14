"""Env frames/s of the full training epoch (rollout + local/mapper/global updates) for a few env counts.

    python -m tvenet_jax.bench.train --config paper --envs 16,64 --epochs 2 [--set key=value ...]

Compiles once per env count, then times `--epochs` epochs (each `local_steps * global_segments` steps per env).
`--pieces` instead times the jitted parts of an epoch separately (env step, agent + env step, one local segment
with its PPO update, one mapper phase with the TMF start count of updates), to show what bounds the epoch.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile
import time

os.environ.setdefault("MUJOCO_GL", "egl")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m tvenet_jax.bench.train")
    p.add_argument("--config", default="paper")
    p.add_argument("--envs", default="16")
    p.add_argument("--epochs", type=int, default=2)
    p.add_argument("--set", dest="overrides", action="append", default=[])
    p.add_argument("--pieces", action="store_true", help="time the parts of an epoch instead of whole epochs")
    args = p.parse_args(argv)

    import jax

    from train.run import load_config
    from tvenet_jax.training.session import TrainingSession

    rows = []
    print(f"devices: {jax.devices()}  jax {jax.__version__}")
    for n in [int(x) for x in args.envs.split(",")]:
        cfg = load_config(args.config, args.overrides + [f"num_envs={n}", "aux.enabled=false"])
        cfg = dataclasses.replace(cfg, total_steps=cfg.epoch_steps * (args.epochs + 1))
        with tempfile.TemporaryDirectory() as tmp:
            s = TrainingSession(cfg, tmp)
            t = time.time()
            s.prepare()
            if args.pieces:
                _time_pieces(s, n)
                continue
            params = s.params_for_epoch(0)
            compiled = s.epoch_fn.lower(s.runner, params).compile()
            compile_s = time.time() - t
            runner, m = compiled(s.runner, params)  # warm-up epoch
            jax.block_until_ready(m)
            t = time.time()
            for _ in range(args.epochs):
                runner, m = compiled(runner, params)
            jax.block_until_ready(m)
            dt = time.time() - t
        fps = args.epochs * cfg.epoch_steps * n / dt
        rows.append((n, cfg.epoch_steps, compile_s, dt / args.epochs, fps))
        print(f"envs={n}: setup+compile {compile_s:.0f} s, epoch {dt / args.epochs:.2f} s, {fps:,.0f} env frames/s")
    if rows:
        print("\n| envs | steps/epoch/env | setup+compile s | s/epoch | env frames/s |\n|---|---|---|---|---|")
    for n, steps, c, e, fps in rows:
        print(f"| {n} | {steps} | {c:.0f} | {e:.2f} | {fps:,.0f} |")
    return 0


def _time_pieces(s, n: int) -> None:
    import jax
    import jax.numpy as jnp

    tr, params, r = s.trainer, s.params_for_epoch(0), s.runner
    key = jax.random.PRNGKey(0)
    actions = jnp.zeros((n,), jnp.int32)
    pieces = [
        ("env step (physics + render)", lambda p, st: jax.vmap(tr.env.step)(p, st, actions), (params, r.env), n),
        ("agent + env step", lambda p, c: tr._step(p, c, key), (params, (r.env, r.agent, r.true_pose, r.variables)), n),
        ("local segment + local PPO", lambda p, rr: tr._segment(p, rr, jnp.int32(0), jnp.bool_(False)), (params, r),
         n * s.cfg.local_steps),
        (f"mapper phase ({s.cfg.mapper.tmf.start_updates} updates)", lambda rr: tr._mapper_phase(rr, key), (r,), 0),
    ]
    for name, fn, fargs, frames in pieces:
        t = time.time()
        compiled = jax.jit(fn).lower(*fargs).compile()
        compile_s = time.time() - t
        jax.block_until_ready(compiled(*fargs))
        t = time.time()
        jax.block_until_ready(compiled(*fargs))
        dt = time.time() - t
        rate = f", {frames / dt:,.0f} env frames/s" if frames else ""
        print(f"envs={n} {name:34s} compile {compile_s:6.1f} s, run {dt * 1000:9.1f} ms{rate}", flush=True)


if __name__ == "__main__":
    raise SystemExit(main())
