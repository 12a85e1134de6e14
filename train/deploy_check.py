"""Does the exported bundle explore like the JAX agent? Coverage of both on the same episodes.

    python -m train.deploy_check --checkpoint weights/small --episodes 12 --steps 500 --scenes 12 \\
        --out runs/deploy_check

1. The JAX agent runs `train.evaluate`'s episodes (split, seeds and start poses of `--seed`).
2. The checkpoint is exported (`python -m tvenet_jax.export`, parity-checked against Flax) into <out>/export.
3. The robot runtime (`tvenet_jax.deploy`: torch or ONNX, numpy mapping and A*, no jax) drives the virtual
   Jetbot through `deploy.loop.run_loop` from each episode's start pose in the same scene, for the same number
   of steps, with odometry from the commanded motion as on the robot (`--odometry commanded`, the default: a
   Jetbot has no wheel encoders) or the sim's measured odometry that the JAX agent gets (`--odometry sensor`:
   the like-for-like comparison); `deploy.virtual.GroundTruthCoverage`
   measures what its camera saw exactly as the evaluation measures the JAX agent (coverage_m2).
The two agents draw their actions from different random streams and the sim's noise differs, so single episodes
differ; the comparison is the mean coverage with the 95 % CI of the paired difference (issue bar: within 10 %).
Writes <out>/deploy_check.json and prints one row per episode. `--jax-from EARLIER_OUT` takes step 1 from an earlier
check with the same checkpoint files and episode flags (checked: train.evaluate's arguments and a sha256 of the
weights) and runs only steps 2 and 3, e.g. after a change to the robot runtime.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from tvenet_jax.core.stats import mean_ci95, paired_diff_ci95  # noqa: E402


def _parse(argv):
    p = argparse.ArgumentParser(prog="python -m train.deploy_check", description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", type=Path, required=True, help="weights folder or train.run workdir")
    p.add_argument("--out", type=Path, required=True, help="output folder (the export goes to <out>/export)")
    p.add_argument("--split", default="test", choices=("val", "test"))
    p.add_argument("--episodes", type=int, default=12)
    p.add_argument("--steps", type=int, default=500)
    p.add_argument("--scenes", help="number of generated scenes or a folder of .xml scenes (default: one per episode)")
    p.add_argument("--scene", type=Path, help="one MJCF scene for every episode")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--engine", default="torchscript", choices=("torchscript", "torch", "onnx"))
    p.add_argument("--noise-scale", type=float, default=1.0, help="actuation noise of both runs (0 = none)")
    p.add_argument("--odometry", default="commanded", choices=("commanded", "sensor"),
                   help="the exported agent's odometry: the commanded motion (as on a Jetbot) or the sim's measured "
                        "odometry (as the JAX agent gets)")
    p.add_argument("--localize", choices=("on", "off"),
                   help="map matching of the pose in both runs (core.localize; default: the checkpoint's setting)")
    p.add_argument("--jax-from", type=Path, metavar="DIR",
                   help="reuse the JAX agent's episodes of an earlier check's --out DIR (same checkpoint files and "
                        "episode flags) instead of running them again: half the time when only the runtime changed")
    return p.parse_args(argv)


def _fingerprint(checkpoint: Path) -> str:
    """sha256 of a weights folder's files (weights.npz, config.json), or of a run's config.json and checkpoint
    step names: what says the JAX half of an earlier check ran these networks."""
    import hashlib

    h = hashlib.sha256()
    files = [checkpoint / n for n in ("weights.npz", "config.json")]
    if not files[0].is_file():
        steps = sorted(p.name for p in (checkpoint / "checkpoints").glob("*") if p.name.isdigit())
        h.update(",".join(steps).encode())
        files = [checkpoint / "config.json"]
    for f in files:
        if f.is_file():
            h.update(f.read_bytes())
    return h.hexdigest()


def _jax_record(argv: list[str], checkpoint: Path) -> dict:
    """What the JAX half ran: train.evaluate's arguments without --out, and the checkpoint's fingerprint."""
    i = argv.index("--out")
    return {"evaluate_argv": argv[:i] + argv[i + 2:], "checkpoint_sha256": _fingerprint(checkpoint)}


def reuse_jax_episodes(src: Path, record: dict) -> list[dict]:
    """The per-episode rows of an earlier check's JAX half in `src`, if it ran what `record` describes; else a
    ValueError that names the difference."""
    old_path = src / "jax" / "deploy_check_jax.json"
    if not old_path.is_file():
        raise ValueError(f"--jax-from {src}: no {old_path.relative_to(src)} (not the --out folder of a "
                         "train.deploy_check run of this version); run without --jax-from")
    old = json.loads(old_path.read_text())
    if old["checkpoint_sha256"] != record["checkpoint_sha256"]:
        raise ValueError(f"--jax-from {src}: its JAX half ran other checkpoint files (sha256 differs); run without "
                         "--jax-from")
    if old["evaluate_argv"] != record["evaluate_argv"]:
        a, b = old["evaluate_argv"], record["evaluate_argv"]
        diff = [f"{x} -> {y}" for x, y in zip(a, b, strict=False) if x != y] or [f"{len(a)} -> {len(b)} arguments"]
        raise ValueError(f"--jax-from {src}: its JAX half ran other episodes ({'; '.join(diff[:4])}); pass the "
                         f"same flags, or run without --jax-from")
    return json.loads((src / "jax" / "metrics.json").read_text())["per_episode"]


def jax_episodes(args, agent_name: str) -> tuple[list[dict], float]:
    """The JAX agent's evaluation rows (train.evaluate) and its wall time."""
    from train import evaluate as E

    extra = ("--localize", args.localize) if args.localize else ()
    argv = E.final_map_argv(agent_name, args, args.out / "jax", "--noise-scale", str(args.noise_scale), *extra)
    record = _jax_record(argv, args.checkpoint)
    if args.jax_from is not None:
        return reuse_jax_episodes(args.jax_from, record), 0.0
    t0 = time.perf_counter()
    if E.main(argv) != 0:
        raise RuntimeError("train.evaluate failed (its error is printed above)")
    (args.out / "jax" / "deploy_check_jax.json").write_text(json.dumps(record, indent=1))
    rows = json.loads((args.out / "jax" / "metrics.json").read_text())["per_episode"]
    return rows, time.perf_counter() - t0


def robot_episode(agent, row: dict, steps: int, seed: int, noise_scale: float, odometry: str = "commanded") -> dict:
    """One episode of the exported agent (a `deploy.runtime.RobotAgent`) on the virtual Jetbot from the JAX
    episode's start; odometry "commanded" (the agent's own) or "sensor" (the sim's measured odometry)."""
    from tvenet_jax.deploy.loop import run_loop
    from tvenet_jax.deploy.virtual import VirtualJetbot

    agent.reset(seed=seed)
    bot = VirtualJetbot(row["scene_path"], agent.manifest.get("sim"), seed=seed, noise_scale=noise_scale,
                        start_pose=row["start_pose"], image_size=agent.config.image_size, agent=agent.config)
    t0 = time.perf_counter()
    result = run_loop(agent, bot.camera, bot.motors, steps, log=None,
                      odometry=bot.odometry if odometry == "sensor" else None)
    area, ratio = bot.coverage.area_m2()
    return {"episode": row["episode"], "scene": row["scene"], "steps": result.steps, "reason": result.reason,
            "coverage_m2": area, "coverage_ratio": ratio, "collisions": bot.collisions,
            "forward_steps": sum(a == 0 for a in bot.motors.actions), "seconds": time.perf_counter() - t0}


def main(argv: list[str] | None = None) -> int:
    from tvenet_jax.agents.registry import learned_agent_name
    from tvenet_jax.core.localize import with_localize
    from tvenet_jax.export.__main__ import main as export_main
    from tvenet_jax.training import config as C
    from tvenet_jax.training.checkpoint import load_variables

    args = _parse(argv)
    try:
        cfg, _ = load_variables(args.checkpoint)
    except C.ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    agent_name = learned_agent_name(cfg.nets.mapper.kind)
    try:
        jax_rows, jax_s = jax_episodes(args, agent_name)
    except (RuntimeError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    export = args.out / "export"
    if export_main(["--checkpoint", str(args.checkpoint), "--out", str(export)]) != 0:
        print("error: the export failed (its error is printed above)", file=sys.stderr)
        return 2

    from tvenet_jax.deploy.runtime import RobotAgent

    # one torch thread: with a second busy process on a 2-core machine, torch's thread barriers slow a step 100x
    robot = RobotAgent(export, engine=args.engine, num_threads=1)
    if args.localize:
        robot.settings = dataclasses.replace(robot.settings, agent=with_localize(robot.config, args.localize == "on"))
    robot_rows = []
    for row in jax_rows:
        r = robot_episode(robot, row, args.steps, args.seed * 100_003 + row["episode"], args.noise_scale,
                          args.odometry)
        robot_rows.append(r)
        print(f"episode {row['episode']:3d} {row['scene']:<16} coverage m2: JAX {row['coverage_m2']:6.2f}  "
              f"robot runtime {r['coverage_m2']:6.2f}  ({r['steps']} steps, {r['collisions']} collisions, "
              f"{r['seconds']:.0f} s)", flush=True)

    jax_cov = [r["coverage_m2"] for r in jax_rows]
    bot_cov = [r["coverage_m2"] for r in robot_rows]
    (jm, jc), (bm, bc) = mean_ci95(jax_cov), mean_ci95(bot_cov)
    dm, dc = paired_diff_ci95(bot_cov, jax_cov)
    report = {
        "checkpoint": str(args.checkpoint), "split": args.split, "episodes": args.episodes, "steps": args.steps,
        "seed": args.seed, "engine": args.engine, "noise_scale": args.noise_scale, "odometry": args.odometry,
        "localize": robot.config.localize.enabled,
        "jax": {"coverage_m2": jm, "ci95": jc, "seconds": jax_s,
                "from": str(args.jax_from or args.out) + "/jax"},
        "robot_runtime": {"coverage_m2": bm, "ci95": bc, "seconds": sum(r["seconds"] for r in robot_rows)},
        "paired_difference_m2": {"mean": dm, "ci95": dc, "relative": dm / jm if jm else float("nan")},
        "per_episode": [{"jax": j, "robot_runtime": b} for j, b in zip(jax_rows, robot_rows, strict=True)],
    }
    (args.out / "deploy_check.json").write_text(json.dumps(report, indent=2))
    print(f"\ncoverage over {args.episodes} episodes x {args.steps} steps (mean +- 95 % CI): JAX agent {jm:.2f} +- "
          f"{jc:.2f} m2, exported bundle on the virtual Jetbot ({args.engine}, {args.odometry} odometry) {bm:.2f} +- "
          f"{bc:.2f} m2; paired difference {dm:+.2f} +- {dc:.2f} m2 ({100 * dm / jm:+.1f} % of the JAX agent's)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
