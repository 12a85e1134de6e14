"""Compact shipped weights: a checkpoint's network variables as one float16 `.npz` next to its config.

`python -m tvenet_jax.training.pack_weights --checkpoint RUN --out weights/NAME` (training/pack_weights.py)
writes `weights.npz` (every variable, '/'-joined names), `config.json` (the training config) and `meta.json`
(step, dtype, parameter count, code revision). `training.checkpoint.load_variables` reads such a folder like a
checkpoint, so `train.evaluate --checkpoint weights/<name>` and `tvenet_jax.export --checkpoint weights/<name>`
work on it.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import jax
import numpy as np

from tvenet_jax.constants import MAP_CHANNELS
from tvenet_jax.training import config as C

WEIGHTS_FILE = "weights.npz"


def code_revision() -> str:
    """The short git revision of this checkout, for a weights folder's meta.json ("unknown" outside git)."""
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              check=True, cwd=Path(__file__).parent).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def shift_mapper_logit(variables: dict, shift: float, channel: str = "occupied") -> dict:
    """Agent variables (with a "mapper" entry) whose mapper predicts `channel`'s logit - `shift` (the other channel
    unchanged), by folding the shift into the bias of the head's last conv (both mappers end in `MapHead`). A
    positive shift raises the evidence a cell needs to count as occupied (explored): the occupied-weighted BCE
    (`mapper.occupied_pos_weight` w) trains the occupied logit to overshoot by log w, and `train.calibrate` picks
    the shift on held-out val scenes."""
    if channel not in MAP_CHANNELS:
        raise ValueError(f"channel {channel!r}: choose one of {', '.join(MAP_CHANNELS)}")
    mapper = variables["mapper"]
    try:
        head = mapper["params"]["head"]
        bias = np.asarray(head["conv2"]["bias"])
    except KeyError:
        raise ValueError("mapper variables have no params/head/conv2/bias: not a TFPM/ResNet mapper") from None
    delta = np.zeros(len(MAP_CHANNELS), bias.dtype)
    delta[MAP_CHANNELS.index(channel)] = shift
    head = {**head, "conv2": {**head["conv2"], "bias": bias - delta}}
    return {**variables, "mapper": {**mapper, "params": {**mapper["params"], "head": head}}}


def flatten(tree, sep: str = "/", prefix: str = "") -> dict:
    """A nested dict as one level, keys joined by `sep` (leaves unchanged)."""
    out = {}
    for k, v in tree.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, sep, name + sep))
        else:
            out[name] = v
    return out


def is_weights_dir(path: str | Path) -> bool:
    return (Path(path) / WEIGHTS_FILE).is_file()


def save_weights(variables, cfg: C.TrainConfig, out: str | Path, meta: dict | None = None,
                 dtype=np.float16) -> Path:
    """Write `variables` (cast to `dtype`) and `cfg` to the folder `out`."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    flat = {k: v.astype(dtype) if np.issubdtype(v.dtype, np.floating) else v
            for k, v in flatten(jax.tree_util.tree_map(np.asarray, jax.device_get(variables))).items()}
    tmp = out / (WEIGHTS_FILE + ".tmp.npz")
    np.savez_compressed(tmp, **flat)
    tmp.replace(out / WEIGHTS_FILE)
    C.save_json(cfg, out / "config.json")
    params = sum(int(v.size) for k, v in flat.items() if "/params/" in f"/{k}")
    info = {"dtype": np.dtype(dtype).name, "parameters": params, "arrays": len(flat), **(meta or {})}
    (out / "meta.json").write_text(json.dumps(info, indent=2, sort_keys=True))
    return out


def load_weights(path: str | Path, template) -> dict:
    """Variables of a weights folder, as float32 and shaped like `template` (an eval_shape of `Nets.init`).
    A missing, extra or wrongly shaped array is a ValueError naming it."""
    path = Path(path)
    try:
        data = np.load(path / WEIGHTS_FILE)
        flat = {k: data[k] for k in data.files}
    except Exception as e:
        raise ValueError(f"{path / WEIGHTS_FILE}: unreadable ({type(e).__name__}); re-export the weights") from None
    want = flatten(jax.tree_util.tree_map(lambda x: np.zeros(x.shape, x.dtype), template))
    missing, extra = sorted(set(want) - set(flat)), sorted(set(flat) - set(want))
    bad = [f"{k} {flat[k].shape} != {want[k].shape}" for k in want if k in flat and flat[k].shape != want[k].shape]
    if missing or extra or bad:
        parts = [f"missing {missing[:3]}" if missing else "", f"unexpected {extra[:3]}" if extra else "",
                 f"shapes {bad[:3]}" if bad else ""]
        raise ValueError(f"{path / WEIGHTS_FILE}: arrays do not match {path / 'config.json'} "
                         f"({'; '.join(p for p in parts if p)}); use the config.json they were saved with")

    def build(tree, prefix=""):
        return {k: build(v, f"{prefix}{k}/") if isinstance(v, dict) else
                np.asarray(flat[f"{prefix}{k}"]).astype(want[f"{prefix}{k}"].dtype) for k, v in tree.items()}

    return build(jax.tree_util.tree_map(lambda x: x, template))
