"""`export_all`: state_dicts, ONNX files, a manifest and a parity report for a set of trained networks."""

from __future__ import annotations

import dataclasses
import json
import os
from importlib import metadata
from pathlib import Path

import jax
import numpy as np
import torch

from tvenet_jax.core.config import IMAGE_MEAN, IMAGE_STD, NetworksConfig, config_for
from tvenet_jax.deploy.torch_modules import build_torch
from tvenet_jax.export.convert import state_dict_from_flax
from tvenet_jax.export.onnx_export import MIN_OPSET, OPSET, PARITY_TOL, check_parity, export_onnx, to_export_layout
from tvenet_jax.networks.base import Network, param_count
from tvenet_jax.networks.factory import make_network

NOTES = {
    "tfpm": "probs = sigmoid(logits); channel 0 occupied, 1 explored; ego map row 0 farthest ahead, "
            "column 0 robot's far left (docs/CONVENTIONS.md)",
    "resnet18": "same outputs as tfpm (OccAnt-RGB baseline)",
    "pose": "input channels stacked [prev_ego_map_warped, ego_map]; output (dx m, dy m, dtheta rad) correction "
            "in the robot frame, added to the odometry increment",
    "global_policy": "maps channels (obstacles, explored, current position, visited); logits index k = goal "
                     "cell (k // goal_grid, k % goal_grid) of the G x G input",
    "local_policy": "rho metres, phi radians, t int32 step; h is the GRU state (zeros at episode start); "
                    "actions FORWARD, TURN_LEFT, TURN_RIGHT, STOP",
}


def _versions() -> dict:
    out = {}
    for pkg in ("jax", "flax", "torch", "onnx", "onnxruntime", "numpy", "tvenet_jax"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = None
    return out


def _spec_json(spec, batch="B") -> dict:
    return {"name": spec.name, "shape": [batch, *spec.torch_shape()], "dtype": spec.dtype,
            "layout": "NCHW" if spec.kind == "image" else ("B" if spec.kind == "scalar" else "BD")}


def _export_one(name: str, net: Network, variables: dict, out_dir: Path, examples, key, tol,
                static_batch: int = 0, opset: int = OPSET) -> dict:
    module = build_torch(name, net.cfg)
    sd = state_dict_from_flax(module, variables, name)
    module.load_state_dict(sd, strict=True)
    module.eval()
    pt_path, onnx_path = out_dir / f"{name}.pt", out_dir / f"{name}.onnx"
    torch.save(sd, pt_path)
    batch = int(np.asarray(examples[0]).shape[0]) if examples is not None else 2
    rand = net.example_inputs(key, batch)
    traced = net.example_inputs(key, static_batch) if static_batch else rand
    export_onnx(module, [torch.from_numpy(a) for a in to_export_layout(net.inputs, traced)], onnx_path,
                [s.name for s in net.inputs], [s.name for s in net.outputs], opset=opset,
                dynamic_batch=not static_batch)
    apply_fn = jax.jit(net.apply)
    parity = {"random": check_parity(net, variables, rand, module, onnx_path, tol, apply_fn)}
    if examples is not None:
        parity["examples"] = check_parity(net, variables, examples, module, onnx_path, tol, apply_fn)
    entry = {
        "config": dataclasses.asdict(net.cfg),
        "torch_class": type(module).__name__,
        "files": {"state_dict": pt_path.name, "onnx": onnx_path.name},
        "inputs": [_spec_json(s, static_batch or "B") for s in net.inputs],
        "outputs": [_spec_json(s, static_batch or "B") for s in net.outputs],
        "params": param_count(variables),
        "notes": NOTES.get(name, ""),
        "parity": parity,
    }
    return entry


def export_all(variables_by_name: dict, cfg: NetworksConfig, out_dir: str | os.PathLike,
               example_inputs: dict | None = None, tol: float = PARITY_TOL, seed: int = 0,
               static_batch: int = 0, opset: int = OPSET) -> dict:
    """Write `<name>.pt` (state_dict), `<name>.onnx` and `manifest.json` for each network given.

    variables_by_name: `{name: flax variables}` with names from `networks.factory.make_networks` (`tfpm`,
    `resnet18`, `pose`, `global_policy`, `local_policy`). example_inputs: optional `{name: tuple of Flax-layout
    input arrays}` (e.g. rendered frames) checked in addition to random inputs. Raises RuntimeError if any
    torch or ONNX output differs from Flax by more than `tol` (the files are still written). Returns the
    parity report `{name: {'random': ..., 'examples': ...}}`. static_batch > 0 fixes the ONNX files' batch axis
    to that size (static shapes throughout; the parity checks run it in chunks); 0 keeps it dynamic. opset: the
    ONNX opset (13..17; below 17 torch writes LayerNormalization as primitive ops, for older TensorRT parsers).
    """
    if opset not in range(MIN_OPSET, OPSET + 1):
        raise ValueError(f"export_all: opset={opset!r} must be in {MIN_OPSET}..{OPSET}")
    if int(static_batch) != static_batch or static_batch < 0:
        raise ValueError(f"export_all: static_batch={static_batch!r} must be an int >= 0 (0: dynamic batch axis)")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    example_inputs = example_inputs or {}
    unknown = sorted(set(example_inputs) - set(variables_by_name))
    if unknown:
        raise ValueError(f"export_all: example_inputs for networks not being exported: {unknown}")
    manifest = {
        "format": "tvenet_jax-export-1",
        "opset": int(opset),
        "versions": _versions(),
        "normalisation": {"rgb_range": [0.0, 1.0], "mean": list(IMAGE_MEAN), "std": list(IMAGE_STD),
                          "applied": "inside the network: feed RGB in [0, 1], NCHW float32"},
        "parity_tol": tol,
        "onnx_batch": int(static_batch) or "dynamic",
        "networks": {},
    }
    for name, variables in variables_by_name.items():
        leaves = jax.tree_util.tree_flatten_with_path(variables)[0]
        bad = [
            jax.tree_util.keystr(p) for p, x in leaves if np.asarray(x).dtype.kind == "f" and not np.isfinite(x).all()
        ]
        if bad:
            raise ValueError(
                f"export_all: network {name!r} has non-finite weights ({', '.join(bad[:3])}); export a checkpoint "
                "from before the training run diverged"
            )
    key = jax.random.key(seed)
    for i, (name, variables) in enumerate(variables_by_name.items()):
        net = make_network(name, config_for(name, cfg))
        manifest["networks"][name] = _export_one(name, net, variables, out_dir, example_inputs.get(name),
                                                 jax.random.fold_in(key, i), tol, int(static_batch), int(opset))
    report = {n: e["parity"] for n, e in manifest["networks"].items()}
    bad = {n: {k: r["max_abs_err"] for k, r in p.items() if not r["ok"]} for n, p in report.items()}
    bad = {n: v for n, v in bad.items() if v}
    manifest["ok"] = not bad  # runtimes refuse a bundle whose manifest is not ok
    (out_dir / "manifest.json").write_text(json.dumps(manifest, indent=2))
    if bad:
        raise RuntimeError(f"export_all: parity above {tol} for {bad}; see {out_dir / 'manifest.json'}")
    return report
