"""Env frames/s of the full training epoch (rollout + local/mapper/global updates) for a few env counts.

    python -m tvenet_jax.bench.train --config paper --envs 16,64 --epochs 2 [--set key=value ...]

Compiles once per env count, then times `--epochs` epochs (each `local_steps * global_segments` steps per env).
`--pieces` instead times the jitted parts of an epoch separately (env step, agent + env step, one local segment
with its PPO update, one mapper phase with the TMF start count of updates, the global PPO update of an epoch's
decisions), to show what bounds the epoch; `--only agent,mapper` keeps the pieces whose name holds a word, and
`--profile DIR` traces one more call of each (with the compiled program's text, for
`python -m tvenet_jax.bench.trace_top DIR`).
`--plot FILE.png` draws env frames/s against the env count for the rows measured, plus any `--known ENVS:FPS`
rows measured in earlier calls (one GPU call rarely fits more than one paper-sized env count):

    python -m tvenet_jax.bench.train --envs 0 --known 64:1216 --known 256:2620 --plot docs/img/train_scaling.png

Each timed count also prints XLA's memory analysis of its compiled epoch. `--memory` runs nothing: it compiles the
epoch for each env count from abstract shapes (`jax.eval_shape`, so no env is stepped and no buffer allocated) and
prints XLA's memory analysis of it: the runner it carries (replay, agent and env states, networks) and the temp
working set. On the machine that will train, that says which env count fits before trying; on the CPU (`--set
precision=bfloat16` for a GPU run's dtypes) it is a proxy, since XLA:CPU assigns buffers differently.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import sys
import tempfile
import time
from pathlib import Path

# Before jax starts a backend: importing train.run sets its defaults (MUJOCO_GL, XLA's share of the GPU).
from train.run import load_config
from tvenet_jax.bench import provenance
from tvenet_jax.bench.trace_top import profile_call


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m tvenet_jax.bench.train")
    p.add_argument("--config", default="paper")
    p.add_argument("--envs", default="16")
    p.add_argument("--epochs", type=int, default=2)
    p.add_argument("--set", dest="overrides", action="append", default=[])
    p.add_argument("--pieces", action="store_true", help="time the parts of an epoch instead of whole epochs")
    p.add_argument("--only", default="", metavar="WORDS",
                   help="with --pieces: only the pieces whose name holds one of these comma-separated words")
    p.add_argument("--profile", default="", metavar="DIR",
                   help="with --pieces: a jax.profiler trace of each piece's timed call under DIR/<piece> "
                        "(summarise with python -m tvenet_jax.bench.trace_top DIR)")
    p.add_argument("--memory", action="store_true", help="print the compiled epoch's memory analysis per env count")
    p.add_argument("--plot", default="", help="PNG of env frames/s vs env count (measured and --known rows)")
    p.add_argument("--known", action="append", default=[], metavar="ENVS:FPS",
                   help="a row measured earlier, for --plot (repeatable)")
    args = p.parse_args(argv)
    if (args.only or args.profile) and not args.pieces:
        p.error("--only and --profile apply to --pieces only")
    try:
        known = [(float(n), float(fps)) for n, fps in (k.split(":") for k in args.known)]
    except ValueError:
        p.error(f"--known takes ENVS:FPS pairs such as 256:2620, got {args.known}")

    import jax

    from tvenet_jax.training.session import TrainingSession

    rows = []
    print(provenance.header("tvenet_jax.bench.train", sys.argv[1:] if argv is None else argv))
    for n in [int(x) for x in args.envs.split(",") if int(x) > 0]:
        cfg = load_config(args.config, args.overrides + [f"num_envs={n}", "aux.enabled=false"])
        cfg = dataclasses.replace(cfg, total_steps=cfg.epoch_steps * (args.epochs + 1))
        if args.memory:
            _print_memory(cfg, n)
            continue
        with tempfile.TemporaryDirectory() as tmp:
            s = TrainingSession(cfg, tmp)
            t = time.time()
            s.prepare()
            if args.pieces:
                _time_pieces(s, n, args.profile, [w.strip().lower() for w in args.only.split(",") if w.strip()])
                continue
            params = s.params_for_epoch(0)
            compiled = s.epoch_fn.lower(s.runner, params).compile()
            compile_s = time.time() - t
            print(f"envs={n}: setup+compile {compile_s:.0f} s; {_memory_line(compiled)}", flush=True)
            t = time.time()
            runner, m = compiled(s.runner, params)  # warm-up epoch
            jax.block_until_ready(m)
            # Printed at once: a paper-sized count's timed epochs may not fit in what is left of a GPU call.
            warm = time.time() - t
            print(f"envs={n}: warm-up epoch {warm:.2f} s, {cfg.epoch_steps * n / warm:,.0f} env frames/s", flush=True)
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
    if args.plot:
        print(f"wrote {plot_scaling(known + [(r[0], r[4]) for r in rows], args.plot)}")
    return 0


def plot_scaling(points, out):
    """PNG of env frames/s (y) against env count (x, log2 axis) for (envs, fps) points, beside linear scaling."""
    import numpy as np

    from tvenet_jax.training.curves import draw_panel, write_png

    if not points:
        raise SystemExit("--plot: no rows (measure some with --envs, or pass --known ENVS:FPS)")
    pts = sorted(points)
    x = np.log2([n for n, _ in pts])
    y = np.asarray([f for _, f in pts])
    linear = y[0] * 2.0 ** (x - x[0])  # what perfect scaling from the smallest count would give
    return write_png(out, draw_panel("training epoch: env frames/s", [("measured", x, y), ("linear", x, linear)],
                                      xlabel="log2(envs)"))


def _time_pieces(s, n: int, profile: str = "", only: list[str] | None = None) -> None:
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
        ("global PPO update (epoch's decisions)",
         lambda rr, g: tr._global_update(rr, g, jnp.bool_(False), jnp.float32(0.0)), (r, _decisions(s, n)), 0),
    ]
    if only:
        pieces = [piece for piece in pieces if any(w in piece[0].lower() for w in only)]
        if not pieces:
            raise SystemExit(f"--only {','.join(only)}: no piece's name holds one of these words")
    for name, fn, fargs, frames in pieces:
        t = time.time()
        lowered = jax.jit(fn).lower(*fargs)
        lower_s = time.time() - t
        compiled = lowered.compile()
        compile_s = time.time() - t
        jax.block_until_ready(compiled(*fargs))
        t = time.time()
        jax.block_until_ready(compiled(*fargs))
        dt = time.time() - t
        if profile:  # one more call, so the timing above carries no profiler overhead
            out = Path(profile) / f"envs_{n}" / re.sub(r"[^a-z0-9]+", "_", name.lower()).strip("_")
            profile_call(compiled, fargs, out)
        rate = f", {frames / dt:,.0f} env frames/s" if frames else ""
        print(f"envs={n} {name:38s} compile {compile_s:6.1f} s (trace + lower {lower_s:5.1f}), "
              f"run {dt * 1000:9.1f} ms{rate}", flush=True)


def _print_memory(cfg, n: int) -> None:
    import jax
    import numpy as np

    from tvenet_jax.sim.batch import stack_params
    from tvenet_jax.sim.env import JetbotEnv
    from tvenet_jax.training.loop import make_trainer
    from tvenet_jax.training.session import TrainingSession

    with tempfile.TemporaryDirectory() as tmp:  # one scene: every env's params share its padded shapes
        _, params = TrainingSession(cfg, tmp)._scene_params("train", 1, cfg.randomize)
    one = stack_params(params[:1])
    shapes = jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct((n,) + np.shape(x)[1:], np.asarray(x).dtype), one)
    trainer = make_trainer(cfg, JetbotEnv(cfg.env))
    key = jax.random.PRNGKey(cfg.seed)
    runner = jax.eval_shape(trainer.start_episodes, jax.eval_shape(trainer.init, key, shapes), shapes,
                            trainer.first_episode_key(key))
    t = time.time()
    lowered = jax.jit(trainer.epoch, donate_argnums=0).lower(runner, shapes)
    lower_s, t = time.time() - t, time.time()
    compiled = lowered.compile()
    gib = lambda tree: sum(np.prod(x.shape) * np.dtype(x.dtype).itemsize  # noqa: E731
                           for x in jax.tree_util.tree_leaves(tree)) / 2**30
    parts = ", ".join(f"{name} {gib(getattr(runner, name)):.2f}" for name in ("replay", "agent", "env", "variables"))
    compile_s = time.time() - t
    print(f"envs={n} ({jax.default_backend()}; trace + lower {lower_s:.0f} s, XLA compile {compile_s:.0f} s): "
          f"runner {gib(runner):.2f} GiB ({parts}); {_memory_line(compiled)}", flush=True)


def _memory_line(compiled) -> str:
    """XLA's memory analysis of a compiled program, in GiB (the backend's own buffer assignment)."""
    m = compiled.memory_analysis()
    if m is None:
        return "no memory analysis on this backend"
    arg, temp = m.argument_size_in_bytes / 2**30, m.temp_size_in_bytes / 2**30
    return f"arguments {arg:.2f} GiB, temp {temp:.2f} GiB, total {arg + temp:.2f} GiB"


def _decisions(s, n: int):
    """An epoch's Global Policy decisions [global_segments, n] of the right shapes and dtypes (random maps, every
    goal allowed), to time the global PPO update alone."""
    import jax
    import jax.numpy as jnp

    from tvenet_jax.training.loop import GlobalStep

    gcfg, t = s.cfg.nets.global_policy, s.cfg.global_segments
    net = s.trainer.nets.global_policy
    maps = jax.random.uniform(jax.random.PRNGKey(1), (t, n, gcfg.map_size, gcfg.map_size, gcfg.in_channels))
    z = jnp.zeros((t, n), jnp.float32)
    return GlobalStep(input=maps.astype(net.compute_dtype or jnp.float32), mask=jnp.ones((t, n, gcfg.grid**2), bool),
                      action=jnp.zeros((t, n), jnp.int32), logp=z - jnp.log(gcfg.grid**2), value=z, reward=z + 0.1,
                      expert=jnp.zeros((t, n), jnp.int32))


if __name__ == "__main__":
    raise SystemExit(main())
