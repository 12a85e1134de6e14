"""One narrow logging interface: metrics.jsonl, TensorBoard event files and a terminal progress bar."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path

import jax
import numpy as np


def flatten_metrics(tree, prefix: str = "") -> dict[str, float]:
    """A metrics pytree (dataclasses/dicts of scalars) → {'a/b': float}."""
    leaves = jax.tree_util.tree_flatten_with_path(tree)[0]
    out = {}
    for path, value in leaves:
        name = "/".join(str(getattr(p, "name", getattr(p, "key", getattr(p, "idx", p)))) for p in path)
        out[prefix + name] = float(np.asarray(value))
    return out


class Logger:
    def __init__(self, workdir: str | Path, tensorboard: bool = True):
        self.path = Path(workdir) / "metrics.jsonl"
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tb = None
        if tensorboard:
            try:
                from tensorboardX import SummaryWriter
            except ImportError:  # metrics.jsonl still has everything
                print("tensorboardX is not installed: no TensorBoard events (pip install tensorboardX)")
            else:
                self._tb = SummaryWriter(str(Path(workdir) / "tb"))

    def write(self, step: int, metrics: Mapping[str, float]) -> None:
        row = {"step": int(step), **{k: (None if not math.isfinite(v) else v) for k, v in metrics.items()}}
        with self.path.open("a") as f:
            f.write(json.dumps(row) + "\n")
        if self._tb is not None:
            for k, v in metrics.items():
                if math.isfinite(v):
                    self._tb.add_scalar(k, v, step)
            self._tb.flush()

    def truncate_after(self, step: int) -> None:
        """Drop rows past `step` (a resumed run re-logs the epochs it repeats)."""
        if not self.path.is_file():
            return
        rows = [r for r in self.path.read_text().splitlines() if r and json.loads(r)["step"] <= step]
        self.path.write_text("".join(r + "\n" for r in rows))

    def close(self) -> None:
        if self._tb is not None:
            self._tb.close()
