"""Export a trained agent for the robot.

    python -m tvenet_jax.export --checkpoint DIR --out DIR [--frames N] [--scene FILE.xml] [--tol 1e-4]
        [--static-batch N] [--opset 13..17]

Loads the checkpoint's networks (`load_variables`), exports the ones the agent uses (the configured mapper,
pose, global_policy, local_policy) with `export_all` (`<name>.pt` state dicts, `<name>.onnx`), traces each
torch mirror to TorchScript (`<name>.ts`), and checks every
back-end against Flax on random inputs and on inputs built from frames the JAX renderer draws in a scene (env
resets at random spawn points; the pose/global-policy inputs come from the mapper's predictions on those
frames, which are kept in `parity_frames.npz`). `tvenet_jax.deploy` runs any of the three without jax (`--engine
torchscript|torch|onnx`; `torch` loads the `.pt` state dicts into its torch mirrors). `manifest.json` gains the
runtime's agent settings (`agent`: the trainer's `AgentConfig` and the checkpoint's trained `pose_gate`, which
register_pose 'gated' applies as the JAX agent does),
the simulator config (`sim`, for the virtual Jetbot), the TorchScript files and their parity. Exit status 1
(with the reason) if any output differs from Flax by more than `--tol` (1e-4), or if the checkpoint cannot
be read.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import shutil
import sys
from pathlib import Path

import numpy as np

from tvenet_jax.deploy.settings import AgentSettings

# Without an explicit scene the parity frames come from the checkpoint's own generated validation scene 0.
PARITY_SPLIT = "val"


class ExportError(RuntimeError):
    pass


def _parse(argv):
    p = argparse.ArgumentParser(prog="python -m tvenet_jax.export", description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", required=True, help="training workdir or its checkpoints/ folder")
    p.add_argument("--out", required=True, help="output folder (created)")
    p.add_argument("--frames", type=int, default=4, help="rendered frames for the parity check (default 4)")
    p.add_argument("--scene", default=None, help="MJCF scene for the frames (default: a generated one)")
    p.add_argument("--step", type=int, default=None, help="checkpoint step (default: latest)")
    p.add_argument("--tol", type=float, default=None, help="max abs error allowed (default 1e-4)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--static-batch", type=int, default=0, metavar="N",
                   help="fix the ONNX files' batch axis to N (static shapes, e.g. 1 for TensorRT on the Jetson); "
                        "default 0 keeps it dynamic")
    p.add_argument("--opset", type=int, default=17, help="ONNX opset, 13..17 (default 17; below 17 LayerNorm is "
                   "written as primitive ops, for TensorRT parsers that predate opset 17)")
    args = p.parse_args(argv)
    if not 13 <= args.opset <= 17:
        p.error(f"--opset {args.opset}: must be in 13..17")
    if args.static_batch < 0:
        p.error(f"--static-batch {args.static_batch}: must be >= 0 (0 = dynamic batch axis, 1 = the robot's)")
    if args.frames < 1:
        p.error(f"--frames {args.frames}: need at least 1 frame")
    return args


def _load(checkpoint: Path, step: int | None):
    from tvenet_jax.training.checkpoint import load_variables
    from tvenet_jax.training.config import ConfigError

    if not checkpoint.is_dir():
        raise ExportError(
            f"--checkpoint {checkpoint}: folder not found; pass a training workdir "
            "(python -m train.run --workdir DIR) or its checkpoints/ folder"
        )
    try:
        cfg, variables = load_variables(checkpoint, step)
    except (ConfigError, FileNotFoundError) as e:  # corrupted / mismatching / missing: the message says which
        raise ExportError(f"--checkpoint {checkpoint}: {e}") from None
    except Exception as e:  # anything else Orbax raises reading the folder
        raise ExportError(
            f"--checkpoint {checkpoint}: the checkpoint could not be read ({type(e).__name__}: "
            f"{str(e).splitlines()[0][:200]}); export another --step or re-train"
        ) from None
    bad = non_finite_leaves(variables)
    if bad:
        raise ExportError(
            f"--checkpoint {checkpoint}: non-finite weights ({'; '.join(bad[:3])}); the run diverged: export an "
            "earlier --step or re-train with lower learning rates"
        )
    kind = cfg.nets.mapper.kind
    missing = sorted({"mapper", "pose", "global_policy", "local_policy"} - set(variables))
    if missing:
        raise ExportError(f"--checkpoint {checkpoint}: variables lack networks {missing}")
    return cfg, {
        kind: variables["mapper"],
        "pose": variables["pose"],
        "global_policy": variables["global_policy"],
        "local_policy": variables["local_policy"],
    }, pose_gate_of(variables)


def pose_gate_of(variables) -> float | None:
    """The checkpoint's trained pose gate (`variables["pose_gate"]`, 0 or 1; None if it has none), which the
    runtime settings carry so register_pose 'gated' weighs the estimator's correction as the JAX agent does."""
    if "pose_gate" not in variables:
        return None
    return float(np.asarray(variables["pose_gate"]) > 0.5)


def runtime_settings(cfg, pose_gate: float | None) -> AgentSettings:
    """The runtime's agent settings (`manifest.json["agent"]`) of a checkpoint: its TrainConfig and pose gate."""
    return AgentSettings.from_train_config(cfg, pose_gate=pose_gate)


def non_finite_leaves(variables) -> list[str]:
    """'net/path/to/leaf: N of M not finite' for every float array of a variables tree with NaN/inf."""
    out = []

    def walk(tree, prefix):
        if isinstance(tree, dict):
            for k, v in tree.items():
                walk(v, f"{prefix}/{k}" if prefix else str(k))
            return
        a = np.asarray(tree)
        if a.dtype.kind == "f":
            n = int(a.size - np.isfinite(a).sum())
            if n:
                out.append(f"{prefix}: {n} of {a.size} not finite")

    walk(variables, "")
    return out


def _require_torch() -> None:
    import importlib

    for module in ("torch", "onnx"):
        try:
            importlib.import_module(module)
        except ImportError:
            raise ExportError(
                f"export needs {module}, which is not installed; install the export extra: "
                "pip install 'tvenet_jax[torch]' (torch, onnx, onnxruntime)"
            ) from None


def _check_out(out: Path) -> None:
    """--out must be a new or empty folder, or an earlier export (replaced only when this one succeeds)."""
    if out.exists() and not out.is_dir():
        raise ExportError(f"--out {out}: is a file, not a folder; choose another --out")
    if out.is_dir() and any(out.iterdir()) and not (out / "manifest.json").is_file():
        raise ExportError(f"--out {out}: folder is not empty and holds no export; choose a new or empty --out")
    probe = out.parent / f".{out.name}.probe"
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise ExportError(f"--out {out}: cannot write there ({e.strerror or e}); choose a writable --out") from None


def _checkpoint_step(checkpoint: Path, step: int | None) -> int | None:
    if step is not None:
        return step
    d = checkpoint / "checkpoints" if (checkpoint / "checkpoints").is_dir() else checkpoint
    steps = [int(p.name) for p in d.iterdir() if p.is_dir() and p.name.isdigit()]
    return max(steps) if steps else None


def render_frames(cfg, count: int, scene: str | None, cache_dir: Path, seed: int) -> tuple[np.ndarray, str]:
    """uint8[count, S, S, 3] RGB frames of the JAX renderer at random spawn points of a scene, and the
    scene's path."""
    import jax

    from tvenet_jax.sim.batch import make_params
    from tvenet_jax.sim.env import JetbotEnv
    from tvenet_jax.sim.scene_loader import load_scene

    if scene is None:
        from tvenet_jax.training.scene_set import ensure_scenes

        path = ensure_scenes(cfg.scenes, PARITY_SPLIT, 1, cache_dir, cfg.env.max_geoms)[0]
    else:
        path = Path(scene)
        if not path.is_file():
            raise ExportError(f"--scene {path}: file not found")
    env = JetbotEnv(cfg.env)
    params = make_params(
        load_scene(path, capacity=cfg.env.max_geoms, robot=cfg.env.robot,
                   triangles=cfg.env.max_triangles), cfg.env, seed=seed
    )
    reset = jax.jit(jax.vmap(env.reset, in_axes=(None, 0)))
    states = reset(params, jax.random.split(jax.random.key(seed), count))
    return np.asarray(states.obs.rgb), str(path)


def example_inputs(cfg, nets_vars: dict, frames: np.ndarray, seed: int) -> dict:
    """Flax-layout inputs per network derived from rendered frames: the mapper sees the frames; the pose
    estimator the mapper's ego maps with the previous frame's map warped by a FORWARD step; the global policy
    the view of a map holding one registered ego map; the local policy the frames with random goals, steps
    and GRU states."""
    import cv2
    import torch

    from tvenet_jax.deploy import mapping
    from tvenet_jax.export.convert import load_torch

    rng = np.random.default_rng(seed)
    s = AgentSettings.from_train_config(cfg)
    a, maps = s.agent, s.agent.maps
    kind = a.mapper_kind
    rgb = frames.astype(np.float32) / 255.0
    # The mapper's ego maps from its torch mirror (no JAX compile; export_all checks it against Flax).
    with torch.no_grad():
        probs = load_torch(kind, nets_vars[kind], cfg.nets)(
            torch.from_numpy(rgb.transpose(0, 3, 1, 2).copy())
        )[0]
    ego = np.ascontiguousarray(probs.numpy().transpose(0, 2, 3, 1))
    step = np.array([s.forward_m, 0.0, 0.0])
    prev = np.stack([mapping.warp_ego_by_delta(e, step, maps) for e in np.roll(ego, 1, axis=0)])
    views = []
    for k, e in enumerate(ego):
        gmap = np.zeros((maps.map_size, maps.map_size, 2), np.float32)
        visited = np.zeros((maps.map_size, maps.map_size), np.float32)
        pose = np.array([0.0, 0.0, 2 * np.pi * k / len(ego)])
        mapping.register(gmap, e, pose, maps)
        mapping.mark_visited(visited, pose, maps)
        views.append(mapping.policy_view(gmap, visited, pose, a))
    n = len(frames)
    lp_rgb = (
        rgb
        if a.lp_image_size == a.image_size
        else np.stack(
            [cv2.resize(f, (a.lp_image_size, a.lp_image_size), interpolation=cv2.INTER_AREA) for f in rgb]
        )
    )
    lp = (
        lp_rgb,
        rng.uniform(0.05, 3.0, n).astype(np.float32),
        rng.uniform(-np.pi, np.pi, n).astype(np.float32),
        rng.integers(0, 1000, n).astype(np.int32),
        np.clip(rng.normal(0, 0.5, (n, a.lp_hidden)), -1, 1).astype(np.float32),
    )
    return {kind: (rgb,), "pose": (ego, prev), "global_policy": (np.stack(views),), "local_policy": lp}


def export_torchscript(
    cfg, nets_vars: dict, examples: dict, flax_errors: dict, out: Path, tol: float, seed: int
) -> dict:
    """Trace each torch mirror (batch 1) to `<name>.ts` and check it. Returns {name: report}.

    The traced module is compared with the mirror it was traced from on random inputs (batch 1) and on the
    examples (batch N); on the examples, `vs_flax_bound` = that difference + the mirror's error vs Flax there
    (`flax_errors[name]`, from `export_all`) bounds the TorchScript's error vs Flax (triangle inequality)
    without compiling the Flax networks again.
    """
    import torch

    from tvenet_jax.deploy.engines import TORCHSCRIPT_SUFFIX, TorchScriptEngine, save_torchscript
    from tvenet_jax.export.convert import load_torch
    from tvenet_jax.export.onnx_export import run_torch, to_export_layout
    from tvenet_jax.networks.factory import make_network

    rng = np.random.default_rng(seed)
    reports = {}
    for name, variables in nets_vars.items():
        net = make_network(name, cfg.nets)
        module = load_torch(name, variables, cfg.nets)
        ex = to_export_layout(net.inputs, examples[name])
        path = save_torchscript(
            module, [torch.from_numpy(a[:1]) for a in ex], out / f"{name}{TORCHSCRIPT_SUFFIX}"
        )
        engine = TorchScriptEngine(path)
        rand = [_random_like(a[:1], spec, rng) for a, spec in zip(ex, net.inputs, strict=True)]
        errs = {}
        for label, inputs in (("random", rand), ("examples", ex)):
            ref, got = run_torch(module, inputs), engine(*inputs)
            errs[label] = max(
                float(np.max(np.abs(r.astype(np.float64) - g))) for r, g in zip(ref, got, strict=True)
            )
        bound = errs["examples"] + flax_errors[name]
        reports[name] = {
            "file": path.name,
            "vs_torch": errs,
            "vs_flax_bound": bound,
            "tol": tol,
            "ok": bool(bound <= tol and errs["random"] <= tol),
        }
    return reports


def _random_like(a: np.ndarray, spec, rng) -> np.ndarray:
    if a.dtype.kind in "iu":
        return rng.integers(int(spec.low), int(spec.high), a.shape).astype(a.dtype)
    return rng.uniform(spec.low, spec.high, a.shape).astype(a.dtype)


def _summary(manifest: dict) -> str:
    lines = [
        f"{'network':<14} {'random':>10} {'frames':>10} {'torchscript':>12}   (max abs error vs Flax; "
        "torchscript: bound on the frames)"
    ]
    for name, e in manifest["networks"].items():
        p = e["parity"]
        lines.append(
            f"{name:<14} {p['random']['max_abs_err']:>10.2e} {p['examples']['max_abs_err']:>10.2e} "
            f"{p['torchscript']['vs_flax_bound']:>12.2e}"
        )
    return "\n".join(lines)


def run(args) -> int:
    _require_torch()
    from tvenet_jax.export.onnx_export import PARITY_TOL

    tol = PARITY_TOL if args.tol is None else args.tol
    if not (math.isfinite(tol) and tol > 0):
        raise ExportError(f"--tol {args.tol}: must be a finite number > 0 (default {PARITY_TOL:g})")
    checkpoint, final = Path(args.checkpoint), Path(args.out)
    if args.scene is not None and not Path(args.scene).is_file():
        raise ExportError(f"--scene {args.scene}: file not found; pass an MJCF scene .xml (or leave it out)")
    _check_out(final)
    cfg, nets_vars, pose_gate = _load(checkpoint, args.step)
    # Written into a staging folder that becomes --out only when every check passed: no bundle from a failure.
    out = final.parent / f".{final.name}.partial"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    try:
        code = _export(args, cfg, nets_vars, checkpoint, out, final, tol, pose_gate)
    except BaseException:
        shutil.rmtree(out, ignore_errors=True)
        raise
    if final.exists():
        shutil.rmtree(final)
    out.rename(final)
    print(
        f"export: ok, all outputs within {tol:g} of Flax; run it with "
        f"`python -m tvenet_jax.deploy --export {final} ...`"
    )
    return code


def _export(args, cfg, nets_vars, checkpoint: Path, out: Path, final: Path, tol: float, pose_gate=None) -> int:
    from tvenet_jax.export.bundle import export_all

    print(f"export: {checkpoint} ({', '.join(nets_vars)}) -> {final}", flush=True)
    frames, scene = render_frames(cfg, args.frames, args.scene, out / "parity_scene", args.seed)
    examples = example_inputs(cfg, nets_vars, frames, args.seed)
    np.savez_compressed(out / "parity_frames.npz", rgb=frames)
    try:
        report = export_all(nets_vars, cfg.nets, out, example_inputs=examples, tol=tol, seed=args.seed,
                            static_batch=args.static_batch, opset=args.opset)
    except RuntimeError as e:
        raise ExportError(f"parity check failed, nothing written to {final}: {e}") from None
    flax_errors = {n: r["examples"].get("torch", {}) for n, r in report.items()}
    flax_errors = {n: max(e.values()) if e else 0.0 for n, e in flax_errors.items()}
    ts = export_torchscript(cfg, nets_vars, examples, flax_errors, out, tol, args.seed)
    manifest = json.loads((out / "manifest.json").read_text())
    for name, rep in ts.items():
        entry = manifest["networks"][name]
        entry["files"]["torchscript"] = rep.pop("file")
        entry["parity"]["torchscript"] = rep
    manifest["agent"] = runtime_settings(cfg, pose_gate).to_dict()
    manifest["sim"] = dataclasses.asdict(cfg.env)
    manifest["checkpoint"] = {
        "path": str(checkpoint.absolute()),
        "step": _checkpoint_step(checkpoint, args.step),
    }
    manifest["parity_frames"] = {
        "file": "parity_frames.npz",
        "scene": scene.replace(str(out), str(final)),  # a generated scene moves with the staging folder
        "count": int(len(frames)),
        "seed": args.seed,
    }
    bad = {n: {"vs_flax_bound": r["vs_flax_bound"], **r["vs_torch"]} for n, r in ts.items() if not r["ok"]}
    manifest["ok"] = not bad and manifest.get("ok", True)
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2))
    print(_summary(manifest))
    if bad:
        raise ExportError(f"parity check failed, nothing written to {final}: TorchScript above {tol} for {bad}")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parse(argv)
    try:
        return run(args)
    except ExportError as e:
        print(f"export: error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
