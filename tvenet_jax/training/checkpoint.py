"""Atomic Orbax checkpoints of the full training state, with the resolved config beside them.

Layout: `<workdir>/checkpoints/<epoch>/{runner,variables}` (Orbax writes to a temporary folder and renames it when
complete, so a kill mid-save leaves the previous checkpoint intact) and `<workdir>/checkpoints/config.json`.
`variables` alone (the networks' Flax variables) is what export and evaluation need.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import jax
import numpy as np
import orbax.checkpoint as ocp

from tvenet_jax.training import config as C


def _flatten(d, prefix=""):
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def architecture_diff(saved: C.TrainConfig, current: C.TrainConfig) -> list[str]:
    """Config keys that change array shapes (networks, maps, image size, envs, replay) and differ."""
    keys = ("nets", "maps", "num_envs")
    a = _flatten(
        {k: C.to_dict(saved)[k] for k in keys}
        | {"env.image_size": saved.env.image_size, "mapper.replay_size": saved.mapper.replay_size}
    )
    b = _flatten(
        {k: C.to_dict(current)[k] for k in keys}
        | {"env.image_size": current.env.image_size, "mapper.replay_size": current.mapper.replay_size}
    )
    return [
        f"{k}: checkpoint {a.get(k)!r} vs config {b.get(k)!r}" for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)
    ]


class Checkpointer:
    def __init__(self, workdir: str | Path, keep: int = 2):
        self.dir = Path(workdir).absolute() / "checkpoints"
        self.manager = ocp.CheckpointManager(
            self.dir,
            item_names=("runner", "variables"),
            options=ocp.CheckpointManagerOptions(max_to_keep=keep, create=True),
        )

    def latest(self) -> int | None:
        return self.manager.latest_step()

    def save(self, step: int, runner, cfg: C.TrainConfig) -> None:
        C.save_json(cfg, self.dir / "config.json")
        self.manager.save(
            step,
            args=ocp.args.Composite(
                runner=ocp.args.StandardSave(runner), variables=ocp.args.StandardSave(runner.variables)
            ),
        )
        self.manager.wait_until_finished()

    def restore_runner(self, template, cfg: C.TrainConfig, step: int | None = None):
        """Restore into the structure of `template` (a freshly initialised Runner for `cfg`)."""
        saved = C.load_json(self.dir / "config.json")
        diff = architecture_diff(saved, cfg)
        if diff:
            raise C.ConfigError(
                f"{self.dir}: checkpoint was written by another architecture ({'; '.join(diff[:6])}); "
                "use the same config/--set values, or a fresh --workdir"
            )
        step = self.latest() if step is None else step
        abstract = jax.tree_util.tree_map(ocp.utils.to_shape_dtype_struct, template)
        restored = self.manager.restore(step, args=ocp.args.Composite(runner=ocp.args.StandardRestore(abstract)))
        return restored.runner


def load_variables(checkpoint: str | Path, step: int | None = None):
    """(TrainConfig, networks' variables) of a training run or of its checkpoints folder."""
    from tvenet_jax.agents.tvenet import Nets

    path = Path(checkpoint).absolute()
    if (path / "checkpoints").is_dir():
        path = path / "checkpoints"
    cfg = C.load_json(path / "config.json")
    manager = ocp.CheckpointManager(path, item_names=("runner", "variables"))
    step = manager.latest_step() if step is None else step
    if step is None:
        raise FileNotFoundError(f"{path}: no checkpoint steps found; train first with `python -m train.run`")
    template = jax.eval_shape(Nets(cfg.nets).init, jax.random.PRNGKey(0))
    restored = manager.restore(step, args=ocp.args.Composite(variables=ocp.args.StandardRestore(template)))
    return cfg, jax.tree_util.tree_map(np.asarray, restored.variables)


def write_json(path: str | Path, data) -> None:
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=_json_default))
    tmp.replace(path)


def _json_default(x):
    if dataclasses.is_dataclass(x):
        return dataclasses.asdict(x)
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON serialisable: {type(x)}")
