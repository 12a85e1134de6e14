"""One narrow logging interface: metrics.jsonl, TensorBoard event files and a terminal progress bar."""

from __future__ import annotations

import json
import math
import sys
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
    """purge_step: on a resume, the first env step that is logged again; TensorBoard drops the events at and after
    it (written by the interrupted run), so no step appears twice."""

    def __init__(self, workdir: str | Path, tensorboard: bool = True, purge_step: int | None = None):
        self.path = Path(workdir) / "metrics.jsonl"
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tb = None
        if tensorboard:
            try:
                from tensorboardX import SummaryWriter
            except ImportError:  # metrics.jsonl still has everything
                print("tensorboardX is not installed: no TensorBoard events (pip install tensorboardX)")
            else:
                self._tb = SummaryWriter(str(Path(workdir) / "tb"), purge_step=purge_step)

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
        rows = []
        for i, r in enumerate(self.path.read_text(errors="replace").splitlines(), 1):
            try:
                row_step = json.loads(r)["step"] if r.strip() else None
            except (json.JSONDecodeError, KeyError, TypeError):  # a line cut by a kill mid-write, or damage
                print(f"warning: {self.path}:{i}: damaged line dropped ({r[:60]!r})", file=sys.stderr)
                continue
            if row_step is not None and row_step <= step:
                rows.append(r)
        tmp = self.path.with_suffix(".jsonl.tmp")
        tmp.write_text("".join(r + "\n" for r in rows))
        tmp.replace(self.path)

    def close(self) -> None:
        if self._tb is not None:
            self._tb.close()
