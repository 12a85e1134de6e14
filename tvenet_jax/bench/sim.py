"""Simulator throughput: jitted, vmapped MJX step + JAX ray-cast render over different generated apartments.

    python -m tvenet_jax.bench.sim --envs 1,64,1024 --steps 20 [--image-size 128[,64]] [--scenes 16]
        [--split train] [--gl-frames 200] [--repeats 3] [--profile DIR] [--renderer fast|reference]
        [--outputs rgb_depth_seg|depth_seg|rgb_depth] [--kernel auto|xla|pallas] [--shade-kernel auto|xla|pallas]
        [--scene-files A.xml[,B.xml]]

Env i of a batch runs generated scene i mod K (K = --scenes, generated into a temporary folder; scenes that
do not fit the production capacities, padded geom layout or physics slots, are skipped and the next index is
tried). For each env count it times, after a warm-up (compile) call, `--repeats` calls of one jitted program
that runs `--steps` steps under `lax.scan`: (a) step + render (what training does), (b) render only, (c)
physics only, with FORWARD / TURN actions; frames/s = envs * steps / seconds (median call). `--gl-frames M`
also times MuJoCo's OpenGL renderer (RGB + depth at the same size, `GLRenderer`, EGL) over the same scenes for
the ratio; `--gl-frames 0` skips it. An env count that does not fit in memory is reported and the next one
is tried. `--image-size 128,64` gives one row per image size and env count; `--renderer reference` times the
reference ray caster (render/raycast.py) instead of the fast column renderer (render/fast.py, the default).
`--kernel` / `--shade-kernel` pick the nearest-hit scan and the lighting (`EnvConfig.render_kernel` /
`shade_kernel`: Pallas kernels or XLA; `python -m tvenet_jax.bench.render_ab` compares such variants' pictures).
`--scene-files` times the given MJCF files instead of generated apartments (e.g. the mesh example against a
primitive one; every file is loaded with the triangle capacity that holds the largest's meshes).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from tvenet_jax.bench import provenance

_ACTION_PROBS = (0.5, 0.25, 0.25)  # FORWARD, TURN_LEFT, TURN_RIGHT


@dataclass
class Row:
    """One env count's result: frames/s (None where it failed) and the error text."""

    envs: int
    size: int = 0
    step_render: float | None = None
    render: float | None = None
    physics: float | None = None
    compile_s: float | None = None
    error: str = ""
    times: dict[str, list[float]] = field(default_factory=dict)


def _parse(argv):
    p = argparse.ArgumentParser(prog="python -m tvenet_jax.bench.sim", description=__doc__.splitlines()[0])
    p.add_argument("--envs", default="1,64,1024", help="comma-separated env counts (batch sizes)")
    p.add_argument("--steps", type=int, default=20, help="steps per timed call (one lax.scan)")
    p.add_argument("--image-size", default="128", help="comma-separated image sizes (one row each)")
    p.add_argument("--renderer", default="fast", choices=("fast", "reference"), help="EnvConfig.render_method")
    p.add_argument(
        "--outputs",
        default="rgb_depth_seg",
        choices=("rgb_depth_seg", "depth_seg", "rgb_depth"),
        help="EnvConfig.render_outputs",
    )
    p.add_argument("--kernel", default="auto", choices=("auto", "xla", "pallas"),
                   help="EnvConfig.render_kernel (the nearest-hit scan: auto = Pallas on a CUDA GPU, XLA elsewhere)")
    p.add_argument("--shade-kernel", default="auto", choices=("auto", "xla", "pallas"),
                   help="EnvConfig.shade_kernel (the shading: auto = one Pallas kernel on a CUDA GPU, XLA elsewhere)")
    p.add_argument("--camera", type=Path, default=None, metavar="CALIB.yaml",
                   help="EnvConfig.camera from a calibration file (e.g. tvenet_jax/deploy/calibrations/"
                        "jetbot_imx219_160.yaml: the ray-table path); default the ideal pinhole")
    p.add_argument("--scenes", type=int, default=16, help="K different generated apartments")
    p.add_argument("--split", default="train", choices=("train", "val", "test"))
    p.add_argument("--scene-files", default="", help="comma-separated MJCF files to run instead of generated "
                                                      "scenes (env i runs file i mod their number)")
    p.add_argument("--start", type=int, default=0, help="index of the first generated scene")
    p.add_argument("--repeats", type=int, default=3, help="timed calls per measurement (median reported)")
    p.add_argument("--gl-frames", type=int, default=200, help="MuJoCo OpenGL frames to time (0 skips)")
    p.add_argument("--profile", type=Path, default=None, help="write a jax.profiler trace of one call here")
    args = p.parse_args(argv)
    try:
        args.envs = [int(x) for x in args.envs.split(",") if x.strip()]
    except ValueError:
        p.error(f"--envs must be comma-separated integers, got {args.envs!r}")
    try:
        args.image_size = [int(x) for x in args.image_size.split(",") if x.strip()]
    except ValueError:
        p.error(f"--image-size must be comma-separated integers, got {args.image_size!r}")
    if not args.image_size or min(args.image_size) < 1:
        p.error("--image-size needs positive sizes")
    for name in ("steps", "scenes", "repeats"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1")
    if not args.envs or min(args.envs) < 1:
        p.error("--envs needs positive env counts")
    if args.gl_frames < 0:
        p.error("--gl-frames must be >= 0")
    return args


def _load_scenes(args, cfg, tmp: Path):
    """K (LoadedScene, EnvParams) pairs of generated apartments that fit the config's capacities."""
    from scenes.config import GenConfig
    from scenes.generate import sample_spec, scene_seed
    from scenes.mjcf import write_scene
    from tvenet_jax.sim.batch import make_params
    from tvenet_jax.sim.scene_loader import SceneError, load_scene

    if args.scene_files:
        paths = [Path(p) for p in args.scene_files.split(",") if p]
        probe = [load_scene(p, capacity=cfg.max_geoms, robot=cfg.robot, triangles=None) for p in paths]
        tris = max(s.geoms.triangle_capacity for s in probe)
        scenes = [load_scene(p, capacity=cfg.max_geoms, robot=cfg.robot, triangles=tris) for p in paths]
        return [(s, make_params(s, cfg, seed=i)) for i, s in enumerate(scenes)]
    gen = GenConfig(max_geoms=cfg.max_geoms)
    out, skipped, index = [], [], args.start
    while len(out) < args.scenes and index < args.start + 4 * args.scenes + 8:
        spec = sample_spec(scene_seed(args.split, index), args.split, gen)
        index += 1
        try:
            scene = load_scene(write_scene(spec, tmp), capacity=cfg.max_geoms, robot=cfg.robot)
            out.append((scene, make_params(scene, cfg, seed=index)))
        except SceneError as e:
            skipped.append(f"{spec.name}: {str(e).split(': ', 1)[-1][:90]}")
    for s in skipped:
        print(f"  skipped {s}")
    if not out:
        raise SystemExit("error: no generated scene fits the config's capacities (see the skipped scenes above)")
    if len(out) < args.scenes:
        print(f"  only {len(out)} of {args.scenes} scenes fit; using those")
    return out


def _programs(env):
    """Jitted (step+render, render, physics) programs; each runs `steps` steps of a batch under lax.scan."""
    import jax
    import jax.numpy as jnp

    from tvenet_jax.sim import actuation

    vstep = jax.vmap(env.step)
    vrender = jax.vmap(env.render)
    vphys = jax.vmap(env._physics)  # physics alone has no public entry point on JetbotEnv

    @jax.jit
    def step_render(params, state, actions):
        return jax.lax.scan(lambda s, a: (vstep(params, s, a), None), state, actions)[0]

    @jax.jit
    def render(params, state, actions):
        def body(carry, t):
            pose = state.pose.at[:, 2].add(0.17 * t.astype(jnp.float32))  # a new view every step
            return vrender(params, pose, state.appearance), None

        shapes = jax.eval_shape(vrender, params, state.pose, state.appearance)
        init = jax.tree_util.tree_map(lambda x: jnp.zeros(x.shape, x.dtype), shapes)
        return jax.lax.scan(body, init, jnp.arange(actions.shape[0]))[0]

    @jax.jit
    def physics(params, state, actions):
        def body(qpos, a):
            delta = jax.vmap(actuation.nominal_delta)(a)
            return vphys(params, qpos, delta)[0], None

        return jax.lax.scan(body, state.qpos, actions)[0]

    return {"step+render": step_render, "render": render, "physics": physics}


def _error_text(e: Exception) -> str:
    msg = str(e).strip().splitlines()[0][:160] if str(e).strip() else ""
    return f"{type(e).__name__}: {msg}".replace("|", "/")


def _bench_envs(env, stacked, n_envs: int, args) -> Row:
    """Time the three programs on `n_envs` envs; a failing one (out of memory) is recorded, not raised."""
    import jax
    import numpy as np

    from tvenet_jax.bench.trace_top import profile_call

    row = Row(n_envs, size=env.cfg.image_size, compile_s=0.0)
    try:
        idx = np.arange(n_envs) % stacked.center.shape[0]
        params = jax.device_put(jax.tree_util.tree_map(lambda x: x[idx], stacked))
        state = jax.jit(jax.vmap(env.reset))(params, jax.random.split(jax.random.PRNGKey(n_envs), n_envs))
        rng = np.random.default_rng(n_envs)
        actions = jax.device_put(rng.choice(3, size=(args.steps, n_envs), p=_ACTION_PROBS).astype(np.int32))
    except Exception as e:  # out of device/host memory (XlaRuntimeError RESOURCE_EXHAUSTED) and the like
        row.error = f"reset: {_error_text(e)}"
        print(f"  envs={n_envs:5d} failed: {row.error}")
        return row
    frames = n_envs * args.steps
    errors = []
    for name, fn in _programs(env).items():
        try:
            t0 = time.perf_counter()
            compiled = fn.lower(params, state, actions).compile()
            jax.block_until_ready(compiled(params, state, actions))  # warm-up
            row.compile_s += time.perf_counter() - t0
            times = []
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                jax.block_until_ready(compiled(params, state, actions))
                times.append(time.perf_counter() - t0)
        except Exception as e:  # see above
            errors.append(f"{name}: {_error_text(e)}")
            print(f"  envs={n_envs:5d} {name:12s} failed: {errors[-1]}")
            continue
        row.times[name] = times
        fps = frames / statistics.median(times)
        setattr(row, {"step+render": "step_render"}.get(name, name), fps)
        calls = ", ".join(f"{t:.3f}" for t in times)
        print(f"  {row.size}² envs={n_envs:5d} {name:12s} {fps:10.1f} frames/s  (calls: {calls} s)")
        if args.profile is not None and name in ("step+render", "render"):
            out = args.profile / f"size_{row.size}_envs_{n_envs}" / name.replace("+", "_")
            profile_call(compiled, (params, state, actions), out)
            print(f"  profile of one {name} call written to {out} (summary: python -m tvenet_jax.bench.trace_top)")
    row.error = "; ".join(errors)
    return row


def _bench_gl(scenes, size: int, frames: int) -> tuple[float | None, str]:
    """Frames/s of MuJoCo's OpenGL renderer (RGB + depth) cycling over the scenes, or (None, why)."""
    import numpy as np

    from tvenet_jax.render.gl import GLRenderer

    per = -(-frames // len(scenes))
    elapsed = 0.0
    for scene, params in scenes:
        try:
            r = GLRenderer(scene.mj_model, size)
        except Exception as e:  # no GL context on this machine (EGL missing, no display)
            return None, _error_text(e)
        try:
            xy = np.asarray(params.spawn_xy)[np.arange(per + 2) % max(1, int(params.spawn_count))]
            poses = np.concatenate([xy, (0.17 * np.arange(per + 2))[:, None]], axis=1)
            for k, pose in enumerate(poses):
                if k == 2:  # after the warm-up frames (context, texture upload)
                    t0 = time.perf_counter()
                r.set_pose(pose)
                r._render("rgb"), r._render("depth")  # RGB + depth, what the JAX path's frames are used for
            elapsed += time.perf_counter() - t0
        finally:
            r.close()
    return per * len(scenes) / elapsed, ""


def _fmt(x: float | None) -> str:
    return "—" if x is None else f"{x:,.0f}" if x >= 100 else f"{x:.1f}"


def _table(rows: list[Row], gl: dict[int, float | None], args) -> str:
    head = (
        "| image | envs | step+render frames/s | render frames/s | physics steps/s | compile+warm-up s "
        "| step+render / GL | render / GL |\n|---:|---:|---:|---:|---:|---:|---:|---:|"
    )
    lines = [head]
    for r in rows:
        gl_fps = gl.get(r.size)
        ratio = lambda x, g=gl_fps: "—" if g is None or x is None else f"{x / g:.2f}×"  # noqa: E731
        lines.append(
            f"| {r.size}² | {r.envs} | {_fmt(r.step_render)} | {_fmt(r.render)} | {_fmt(r.physics)} "
            f"| {r.compile_s:.0f} | {ratio(r.step_render)} | {ratio(r.render)} |"
        )
    lines += [f"\n{r.size}² envs={r.envs} failed: {r.error}" for r in rows if r.error]
    for size in args.image_size:
        if args.gl_frames == 0:
            text = "skipped (--gl-frames 0)"
        else:
            text = "unavailable (no GL context)" if gl.get(size) is None else f"{_fmt(gl[size])} frames/s"
        lines.append(f"\nMuJoCo OpenGL (RGB + depth, {size}², one renderer per scene, loop): {text}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = _parse(argv)
    if args.gl_frames > 0:
        os.environ.setdefault("MUJOCO_GL", "egl")  # read when mujoco is imported, so before the imports below
    import jax

    from tvenet_jax.sim.batch import fit_light_slots, stack_params
    from tvenet_jax.sim.env import EnvConfig, JetbotEnv

    cfg = EnvConfig(image_size=args.image_size[0], render_method=args.renderer, render_outputs=args.outputs,
                    render_kernel=args.kernel, shade_kernel=args.shade_kernel)
    if args.camera is not None:
        from tvenet_jax.core.camera import load_calibration

        cfg = dataclasses.replace(cfg, camera=load_calibration(args.camera))
    print(provenance.header("tvenet_jax.bench.sim", sys.argv[1:] if argv is None else argv,
                            ("jaxlib", "mujoco", "mujoco-mjx")))
    print(
        f"config: images {args.image_size}, renderer {cfg.render_method} ({cfg.render_outputs}, kernel "
        f"{cfg.render_kernel}, shade kernel {cfg.shade_kernel}), camera "
        f"{args.camera or 'ideal pinhole'}, "
        f"max_geoms {cfg.max_geoms}, render_chunk {cfg.render_chunk}, "
        f"physics {cfg.physics}, steps/call {args.steps}, repeats {args.repeats}"
    )
    with tempfile.TemporaryDirectory(prefix="tvenet_bench_scenes_") as tmp:
        t0 = time.perf_counter()
        scenes = _load_scenes(args, cfg, Path(tmp))
        print(
            f"scenes: {len(scenes)} from {args.scene_files or args.split} ({', '.join(s.name for s, _ in scenes)}), "
            f"geoms {min(s.num_geoms for s, _ in scenes)}–{max(s.num_geoms for s, _ in scenes)}, triangles "
            f"{max(s.num_triangles for s, _ in scenes)} (table {scenes[0][0].geoms.triangle_capacity}), "
            f"loaded in {time.perf_counter() - t0:.1f} s"
        )
    stacked = stack_params(fit_light_slots([p for _, p in scenes]))

    rows, gl = [], {}
    for size in args.image_size:
        env = JetbotEnv(dataclasses.replace(cfg, image_size=size))
        for n in args.envs:
            rows.append(_bench_envs(env, stacked, n, args))
            jax.clear_caches()  # free the executables of this batch size
        if args.gl_frames > 0:
            gl[size], why = _bench_gl(scenes, size, args.gl_frames)
            print(
                f"  MuJoCo GL {size}²: {_fmt(gl[size])} frames/s"
                if gl[size] is not None
                else f"  MuJoCo GL unavailable: {why}"
            )
    print()
    print(_table(rows, gl, args))
    return 0


if __name__ == "__main__":
    sys.exit(main())
