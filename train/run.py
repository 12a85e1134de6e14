"""Train TVENet: `python -m train.run [--config {default,debug,paper}] [--set key=value ...] [--workdir DIR]`.

Generates the train/val apartments, optionally pretrains the visual encoder (Aux), runs the jit-compiled training
epochs (local policy every 25 steps, mapper every 100, global policy every 500), checkpoints atomically, and ends
by evaluating on held-out val scenes next to the untrained mapper and the frontier baseline.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
# A GPU run holds the replay (18 GB at 160,000 frames) beside the epoch's working set: let XLA take 90 % of
# the card instead of its default 75 % (a 512-env paper epoch ran out at 75 % of an H100).
os.environ.setdefault("XLA_PYTHON_CLIENT_MEM_FRACTION", "0.90")

import argparse  # noqa: E402
import importlib  # noqa: E402
import inspect  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402

from tvenet_jax.sim.scene_loader import SceneError  # noqa: E402
from tvenet_jax.training import config as C  # noqa: E402

PRESETS = ("default", "debug", "paper")


def parse_args(argv):
    p = argparse.ArgumentParser(prog="python -m train.run", description=__doc__.splitlines()[0])
    p.add_argument("--config", default="default", help=f"preset: one of {', '.join(PRESETS)}")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config leaf, e.g. --set ppo_local.lr=1e-4 (repeatable)",
    )
    p.add_argument("--workdir", default=None, help="output folder (default runs/<config>)")
    p.add_argument("--resume", action="store_true", help="continue from the latest checkpoint in --workdir")
    p.add_argument(
        "--overwrite", action="store_true", help="replace the run already in --workdir (its checkpoints and logs)"
    )
    p.add_argument("--init-from", default=None, metavar="DIR",
                   help="start a new run from the networks of a weights folder (pack_weights) or a run's workdir, "
                        "e.g. to continue training on a machine the full checkpoint cannot travel to")
    p.add_argument("--no-eval", action="store_true", help="skip the final evaluation")
    p.add_argument("--stop-after", type=int, default=0, help="stop after this many epochs (testing resume)")
    p.add_argument("--compile-ahead", nargs="?", const="on", default="auto", choices=("auto", "on", "off"),
                   help="compile the epoch program on a thread during the set-up (Aux stage, warm start, checkpoint "
                        "restore) instead of in the first epoch; auto (default): on with an accelerator, off on a "
                        "CPU, where the compile and the set-up share the cores")
    p.add_argument("--budget-minutes", type=float, default=0.0,
                   help="stop (checkpointed) after the epoch that passes this wall-clock budget; --resume continues")
    return p.parse_args(argv)


def load_config(name: str, overrides: list[str]) -> C.TrainConfig:
    if name not in PRESETS:
        raise C.ConfigError(f"--config {name!r}: unknown preset; choose one of {', '.join(PRESETS)}")
    get_config = importlib.import_module(f"train.configs.{name}").get_config
    cfg = C.apply_overrides(get_config(), overrides)
    if "num_envs" in inspect.signature(get_config).parameters and cfg.num_envs != get_config().num_envs:
        cfg = C.apply_overrides(get_config(num_envs=cfg.num_envs), overrides)  # a preset sizing its batch for N envs
    cfg = cfg.validate()
    if cfg.scenes.dir:
        cfg = fit_scene_folder(cfg, {o.split("=", 1)[0].strip() for o in overrides})
    return cfg


def fit_scene_folder(cfg: C.TrainConfig, given: set[str]) -> C.TrainConfig:
    """A folder of user scenes sizes what depends on the scenes, unless set by hand (`given` keys): the
    renderer's triangle table for mesh geoms, and the allocentric map for apartments larger than the config's.
    The resolved config saved with the run says what it used."""
    import dataclasses

    from tvenet_jax.training.scene_set import map_cells_needed, map_multiple, triangle_capacity

    if "env.max_triangles" not in given:
        need = triangle_capacity(cfg.scenes.dir)
        if need > cfg.env.max_triangles:
            print(f"note: the meshes of scenes.dir={cfg.scenes.dir} need env.max_triangles={need} (was "
                  f"{cfg.env.max_triangles}); using {need}")
            cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, max_triangles=need))
    if "maps.map_size" not in given:
        need = map_cells_needed(cfg.scenes.dir, cfg.maps.res, map_multiple(cfg.nets.global_policy.map_size))
        if need > cfg.maps.map_size:
            print(f"note: the apartments of scenes.dir={cfg.scenes.dir} need maps.map_size={need} cells (was "
                  f"{cfg.maps.map_size}); using {need}")
            cfg = dataclasses.replace(cfg, maps=dataclasses.replace(cfg.maps, map_size=need))
    return cfg.validate()


def compile_ahead(choice: str) -> bool:
    """`--compile-ahead`: measured on a fresh H100 it took 96 s off the first epoch (docs/PERFORMANCE.md); on the
    2-core CPU it cost 17 s, the compile slowing the set-up it overlaps."""
    if choice != "auto":
        return choice == "on"
    import jax

    return jax.default_backend() != "cpu"


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        cfg = load_config(args.config, args.overrides)
    except (C.ConfigError, SceneError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    from tvenet_jax.training.sharding import maybe_initialize_distributed

    maybe_initialize_distributed()
    workdir = Path(args.workdir or f"runs/{args.config}")
    from tvenet_jax.training.session import NonFiniteError, TrainingSession

    if not args.budget_minutes >= 0:
        print(f"error: --budget-minutes {args.budget_minutes}: must be >= 0 (0 = no budget)", file=sys.stderr)
        return 2
    if args.stop_after < 0:
        print(f"error: --stop-after {args.stop_after}: must be >= 0 (0 = run all epochs)", file=sys.stderr)
        return 2
    session = TrainingSession(cfg, workdir)
    try:
        session.prepare(resume=args.resume, overwrite=args.overwrite, init_from=args.init_from,
                        compile_ahead=compile_ahead(args.compile_ahead))
    except (C.ConfigError, SceneError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except NonFiniteError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    t0 = time.time()
    try:
        session.train(stop_after=args.stop_after, budget_s=60.0 * args.budget_minutes)
    except NonFiniteError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(f"training took {time.time() - t0:.0f} s; outputs in {workdir}")
    if not args.no_eval and not args.stop_after:
        session.evaluate_and_report()
    return 0


if __name__ == "__main__":
    # Re-runs skip XLA compilation (minutes on a small CPU) through JAX's persistent cache ($JAX_COMPILATION_CACHE_DIR
    # moves it).
    cache = os.environ.get("JAX_COMPILATION_CACHE_DIR") or os.path.expanduser("~/.cache/tvenet_jax/xla")
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 2.0)
    jax.config.update("jax_default_matmul_precision", "float32")
    np.set_printoptions(precision=3, suppress=True)
    sys.exit(main())
