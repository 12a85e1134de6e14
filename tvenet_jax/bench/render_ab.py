"""Render A/B: the same batched render under EnvConfig variants, each in its own process; frames/s and pictures.

    python -m tvenet_jax.bench.render_ab --variant render_kernel=xla --variant render_kernel=auto \
        [--variant render_kernel=auto,shade_kernel=auto] [--envs 1024] [--image-size 128] [--steps 20]

A variant is `field=value[,field=value]` over `EnvConfig`'s string and number fields. Each runs in a child process
(its own compile, so no variant reuses another's program or warms its caches): `--envs` envs of the bench
apartments (env i: generated train scene i mod `--scenes`, as `bench.sim`) each render `--steps` views under one
jitted `lax.scan` (bench.sim's "render" program: the pose turns 0.17 rad a step), timed over `--repeats` calls
after a warm-up call. The parent prints each variant's frames/s (median call) and, against the first variant,
how far its last views' RGB, depth and segmentation are from the first's.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _parse(argv):
    p = argparse.ArgumentParser(prog="python -m tvenet_jax.bench.render_ab", description=__doc__.splitlines()[0])
    p.add_argument("--variant", action="append", default=[], help="field=value[,field=value] (repeatable)")
    p.add_argument("--envs", type=int, default=1024)
    p.add_argument("--image-size", type=int, default=128)
    p.add_argument("--steps", type=int, default=20, help="views per env and call")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--scenes", type=int, default=16)
    p.add_argument("--child", default=None, help=argparse.SUPPRESS)
    p.add_argument("--out", default=None, help=argparse.SUPPRESS)
    return p.parse_args(argv)


def _overrides(text: str) -> dict:
    """'a=1,b=xla' -> {'a': 1, 'b': 'xla'} checked against EnvConfig's fields."""
    from tvenet_jax.sim.env import EnvConfig

    fields = {f.name: f for f in dataclasses.fields(EnvConfig)}
    out = {}
    for item in filter(None, text.split(",")):
        key, sep, value = item.partition("=")
        if not sep or key not in fields:
            raise SystemExit(f"--variant {text!r}: {item!r} is not field=value of an EnvConfig field "
                             f"({', '.join(sorted(fields))})")
        default = getattr(EnvConfig(), key)
        if not isinstance(default, (str, int, float)):
            raise SystemExit(f"--variant {text!r}: {key} is not a string or number field")
        out[key] = type(default)(value)
    return out


def _child(args) -> None:
    import jax
    import jax.numpy as jnp
    import numpy as np

    from tvenet_jax.bench import sim
    from tvenet_jax.sim.batch import fit_light_slots, stack_params
    from tvenet_jax.sim.env import EnvConfig, JetbotEnv

    cfg = EnvConfig(image_size=args.image_size, **_overrides(args.child))
    load = argparse.Namespace(scene_files="", scenes=args.scenes, split="train", start=0)
    with tempfile.TemporaryDirectory() as tmp:
        scenes = sim._load_scenes(load, cfg, Path(tmp))
    stacked = stack_params(fit_light_slots([p for _, p in scenes]))
    env = JetbotEnv(cfg)
    n, steps = args.envs, args.steps
    idx = np.arange(n) % stacked.center.shape[0]
    params = jax.device_put(jax.tree_util.tree_map(lambda x: x[idx], stacked))
    state = jax.jit(jax.vmap(env.reset))(params, jax.random.split(jax.random.PRNGKey(n), n))
    render = sim._programs(env)["render"]  # bench.sim's render program; it reads only the actions' length
    actions = jnp.zeros((steps, n), jnp.int32)

    t = time.perf_counter()
    out = jax.block_until_ready(render(params, state, actions))
    compile_s = time.perf_counter() - t
    times = []
    for _ in range(args.repeats):
        t = time.perf_counter()
        jax.block_until_ready(render(params, state, actions))
        times.append(time.perf_counter() - t)
    np.savez_compressed(args.out, rgb=np.asarray(out.rgb), depth=np.asarray(out.depth), seg=np.asarray(out.seg))
    print(json.dumps({"compile_s": compile_s, "times": times, "device": jax.devices()[0].device_kind}))


def main(argv=None) -> None:
    args = _parse(argv)
    if args.child is not None:
        return _child(args)
    import numpy as np

    if not args.variant:
        raise SystemExit("give at least one --variant field=value (the first is the baseline)")
    for v in args.variant:
        _overrides(v)  # a typo fails before any child starts
    common = ["--envs", str(args.envs), "--image-size", str(args.image_size), "--steps", str(args.steps),
              "--repeats", str(args.repeats), "--scenes", str(args.scenes)]
    with tempfile.TemporaryDirectory(prefix="tvenet_render_ab_") as tmp:
        pictures = []
        for i, v in enumerate(args.variant):
            out = Path(tmp) / f"{i}.npz"
            run = subprocess.run([sys.executable, "-m", "tvenet_jax.bench.render_ab", "--child", v, "--out", str(out),
                                  *common], capture_output=True, text=True)
            if run.returncode:
                print(f"{v}: failed\n{run.stderr[-3000:]}")
                pictures.append(None)
                continue
            res = json.loads(run.stdout.strip().splitlines()[-1])
            med = sorted(res["times"])[len(res["times"]) // 2]
            calls = ", ".join(f"{x:.3f}" for x in res["times"])
            print(f"{v}: {args.envs * args.steps / med:,.0f} frames/s ({res['device']}, {args.envs} envs, "
                  f"{args.image_size}^2, calls {calls} s, compile + first call {res['compile_s']:.1f} s)")
            pictures.append(dict(np.load(out)))
        base = pictures[0]
        for v, pic in zip(args.variant[1:], pictures[1:], strict=True):
            if base is None or pic is None:
                continue
            for k in ("rgb", "depth", "seg"):
                d = np.abs(base[k].astype(np.float64) - pic[k].astype(np.float64))
                print(f"  {v} vs {args.variant[0]}: {k} max |diff| {d.max():g}, values differing {(d > 0).mean():.2e}")


if __name__ == "__main__":
    main()
