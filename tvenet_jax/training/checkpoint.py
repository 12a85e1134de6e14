"""Atomic Orbax checkpoints of the full training state, with the resolved config beside them.

Layout: `<workdir>/checkpoints/<epoch>/{runner,variables}` (Orbax writes to a temporary folder and renames it when
complete, so a kill mid-save leaves the previous checkpoint intact) and `<workdir>/checkpoints/config.json`.
`variables` alone (the networks' Flax variables) is what export and evaluation need.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import sys
import threading
import time
import zlib
from pathlib import Path

import jax
import numpy as np
import orbax.checkpoint as ocp

from tvenet_jax.networks.factory import Nets
from tvenet_jax.training import config as C
from tvenet_jax.training.weights import flatten, is_weights_dir, load_weights


def architecture_diff(saved: C.TrainConfig, current: C.TrainConfig) -> list[str]:
    """Config keys that change array shapes (networks, maps, image size, envs, replay) and differ."""
    keys = ("nets", "maps", "num_envs")
    a = flatten(
        {k: C.to_dict(saved)[k] for k in keys}
        | {"env.image_size": saved.env.image_size, "mapper.replay_size": saved.mapper.replay_size},
        sep=".",
    )
    b = flatten(
        {k: C.to_dict(current)[k] for k in keys}
        | {"env.image_size": current.env.image_size, "mapper.replay_size": current.mapper.replay_size},
        sep=".",
    )
    return [
        f"{k}: checkpoint {a.get(k)!r} vs config {b.get(k)!r}" for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)
    ]


class CheckpointError(C.ConfigError):
    """A checkpoint that cannot be used; the message names the file or folder and the fix."""


class CorruptedCheckpoint(CheckpointError):
    pass


class ArchitectureMismatch(CheckpointError):
    pass


INTEGRITY = "tvenet_integrity.json"  # {relative path: [size, crc32]} of every file of one step, written after it


def _crc(path: Path) -> int:
    crc = 0
    with path.open("rb") as f:
        while chunk := f.read(1 << 22):
            crc = zlib.crc32(chunk, crc)
    return crc


def _files(step_dir: Path) -> dict[str, list[int]]:
    return {
        str(p.relative_to(step_dir)): [p.stat().st_size, _crc(p)]
        for p in sorted(step_dir.rglob("*"))
        if p.is_file() and p.name != INTEGRITY
    }


def write_integrity(step_dir: Path) -> None:
    tmp = step_dir / (INTEGRITY + ".tmp")
    tmp.write_text(json.dumps(_files(step_dir)))
    tmp.replace(step_dir / INTEGRITY)


def verify_integrity(step_dir: Path, items: tuple[str, ...]) -> None:
    """Raise CorruptedCheckpoint naming the first missing, truncated or changed file of `items` (and the
    step's own metadata). A step saved before integrity records existed (or killed right after Orbax committed
    it) has no record and passes; Orbax's own checks then apply."""
    record_path = step_dir / INTEGRITY
    if not step_dir.is_dir():
        raise CorruptedCheckpoint(f"{step_dir}: checkpoint folder missing")
    if not record_path.is_file():
        return
    try:
        record = json.loads(record_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        raise CorruptedCheckpoint(f"{record_path}: corrupted integrity record") from None
    for rel, (size, crc) in record.items():
        top = rel.split("/", 1)[0]
        if "/" in rel and top not in items:
            continue
        p = step_dir / rel
        if not p.is_file():
            raise CorruptedCheckpoint(f"{p}: file missing from the checkpoint")
        if p.stat().st_size != size:
            raise CorruptedCheckpoint(f"{p}: truncated or resized ({p.stat().st_size} bytes, saved {size})")
        if _crc(p) != crc:
            raise CorruptedCheckpoint(f"{p}: contents changed since it was saved (checksum mismatch)")


def _key(path) -> str:
    return ".".join(str(getattr(k, "name", getattr(k, "key", getattr(k, "idx", k)))) for k in path)


def structure_diff(template, item_dir: Path) -> list[str]:
    """Differences between the arrays saved in `item_dir` and `template` (names and shapes), without reading
    array data. Raises CorruptedCheckpoint when the saved metadata cannot be read."""
    try:
        md = ocp.StandardCheckpointHandler().metadata(item_dir)
        saved = {
            _key(p): tuple(getattr(m, "shape", ()) or ())
            for p, m in jax.tree_util.tree_flatten_with_path(md)[0]
            if m is not None
        }
    except Exception as e:  # missing/garbled _METADATA or OCDBT manifest
        meta = item_dir / "_METADATA"
        where = meta if not meta.is_file() or isinstance(e, (UnicodeDecodeError, json.JSONDecodeError)) else item_dir
        raise CorruptedCheckpoint(f"{where}: unreadable checkpoint metadata ({type(e).__name__})") from None
    want = {_key(p): tuple(np.shape(x)) for p, x in jax.tree_util.tree_flatten_with_path(template)[0]}
    out = [f"{k}: missing from the checkpoint" for k in want if k not in saved]
    out += [f"{k}: in the checkpoint but not in the config" for k in saved if k not in want]
    out += [f"{k}: shape {saved[k]} saved, {want[k]} expected" for k in want if k in saved and saved[k] != want[k]]
    return out


class Checkpointer:
    def __init__(self, workdir: str | Path, keep: int = 2):
        self.dir = Path(workdir).absolute() / "checkpoints"
        self.keep = keep
        self.restored_step: int | None = None
        self._pending: threading.Thread | None = None
        self._pending_error: BaseException | None = None
        self._open()

    def _open(self) -> None:
        self.manager = ocp.CheckpointManager(
            self.dir,
            item_names=("runner", "variables"),
            options=ocp.CheckpointManagerOptions(max_to_keep=self.keep, create=True),
        )

    def latest(self) -> int | None:
        self.finish()
        return self.manager.latest_step()

    def steps(self) -> list[int]:
        self.finish()
        return sorted(self.manager.all_steps())

    def save(self, step: int, runner, cfg: C.TrainConfig, background: bool = False) -> None:
        """Save `runner` as `step`. With `background`, return once the arrays are copied to the host and finish
        the disk write and the integrity record on a thread while training goes on (a paper-sized runner with its
        replay is ~19 GB: tens of seconds of disk a save); `finish()` (or the next save) waits for it. A kill
        before it completes leaves that step uncommitted, so resuming starts from the step before."""
        self.finish()
        C.save_json(cfg, self.dir / "config.json")
        self.manager.save(
            step,
            args=ocp.args.Composite(
                runner=ocp.args.StandardSave(runner), variables=ocp.args.StandardSave(runner.variables)
            ),
        )
        if background:
            self._pending = threading.Thread(target=self._complete, args=(step,), name=f"checkpoint-{step}")
            self._pending.start()  # not a daemon: the interpreter waits for it at exit
        else:
            self._complete(step, reraise=True)

    def _complete(self, step: int, reraise: bool = False) -> None:
        try:
            self.manager.wait_until_finished()
            if jax.process_index() == 0:
                write_integrity(self.dir / str(step))
        except BaseException as e:
            if reraise:
                raise
            self._pending_error = e

    def finish(self) -> None:
        """Wait for a background save; re-raise its error, if any."""
        if self._pending is not None:
            self._pending.join()
            self._pending = None
        if self._pending_error is not None:
            e, self._pending_error = self._pending_error, None
            raise CheckpointError(f"{self.dir}: saving a checkpoint failed ({type(e).__name__}: {e})") from e

    def _set_aside(self, step: int) -> Path:
        """Move a damaged step out of the checkpoints folder (so a later save of that step can happen)."""
        dest = self.dir.parent / "checkpoints_damaged" / f"{step}-{int(time.time())}"
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(self.dir / str(step)), str(dest))
        return dest

    def restore_runner(self, template, cfg: C.TrainConfig, step: int | None = None):
        """Restore into the structure of `template` (a freshly initialised Runner for `cfg`).

        Without `step`, the newest intact step: a damaged newer one (missing, truncated or changed files) is
        reported, moved to `<workdir>/checkpoints_damaged/` and the next older one is tried."""
        saved = C.load_json(self.dir / "config.json")
        diff = architecture_diff(saved, cfg)
        if diff:
            raise ArchitectureMismatch(
                f"{self.dir}: checkpoint was written by another architecture ({'; '.join(diff[:6])}); "
                "use the same config/--set values, or a fresh --workdir"
            )
        candidates = self.steps()[::-1] if step is None else [step]
        if not candidates:
            raise CheckpointError(f"{self.dir}: no checkpoint steps found; train without --resume first")
        abstract = jax.tree_util.tree_map(ocp.utils.to_shape_dtype_struct, template)
        errors = []
        for s in candidates:
            step_dir = self.dir / str(s)
            try:
                verify_integrity(step_dir, ("runner",))
                mismatch = structure_diff(abstract, step_dir / "runner")
                if mismatch:
                    raise ArchitectureMismatch(
                        f"{step_dir / 'runner'}: saved arrays do not match the architecture in the folder's "
                        f"config.json ({'; '.join(mismatch[:3])}); restore the run's own config.json"
                    )
                restored = self.manager.restore(s, args=ocp.args.Composite(runner=ocp.args.StandardRestore(abstract)))
            except ArchitectureMismatch:
                raise
            except CorruptedCheckpoint as e:
                errors.append(str(e))
            except Exception as e:  # Orbax/TensorStore read errors of a step without an integrity record
                errors.append(f"{step_dir}: unreadable ({type(e).__name__}: {str(e).splitlines()[0][:160]})")
            else:
                self.restored_step = s
                if errors:
                    self._open()  # the manager forgets the steps set aside
                return restored.runner
            if step is not None:
                break
            moved = self._set_aside(s)
            print(f"warning: checkpoint step {s} is damaged: {errors[-1]}; moved to {moved}", file=sys.stderr)
        raise CorruptedCheckpoint(
            f"{errors[0]}; no intact checkpoint left in {self.dir}: start again in a fresh --workdir"
            if step is None
            else f"{errors[0]}; pick another step ({', '.join(map(str, self.steps())) or 'none'})"
        )


def load_variables(checkpoint: str | Path, step: int | None = None):
    """(TrainConfig, networks' variables) of a training run or of its checkpoints folder.

    Raises CheckpointError (a ConfigError) for a missing, corrupted or mismatching checkpoint, naming the file."""
    path = Path(checkpoint).absolute()
    if is_weights_dir(path):  # shipped weights (training.weights)
        cfg = C.load_json(path / "config.json")
        template = jax.eval_shape(Nets(cfg.nets).init, jax.random.PRNGKey(0))
        try:
            return cfg, load_weights(path, template)
        except ValueError as e:
            raise ArchitectureMismatch(str(e)) from None
    if (path / "checkpoints").is_dir():
        path = path / "checkpoints"
    cfg = C.load_json(path / "config.json")
    manager = ocp.CheckpointManager(path, item_names=("runner", "variables"))
    steps = sorted(manager.all_steps())
    step = (steps[-1] if steps else None) if step is None else step
    if step is None:
        raise CheckpointError(f"{path}: no checkpoint steps found; train first with `python -m train.run`")
    if step not in steps:
        raise CheckpointError(f"{path}: no checkpoint step {step} (have {', '.join(map(str, steps))}); pick one")
    step_dir = path / str(step)
    try:
        template = jax.eval_shape(Nets(cfg.nets).init, jax.random.PRNGKey(0))
    except Exception as e:
        raise CheckpointError(f"{path / 'config.json'}: its networks cannot be built ({e}); fix config.json") from e
    try:
        verify_integrity(step_dir, ("variables",))
        mismatch = structure_diff(template, step_dir / "variables")
    except CorruptedCheckpoint as e:
        older = [s for s in steps if s < step]
        hint = f"; try an older step (--step {older[-1]})" if older else "; re-train or restore it from a copy"
        raise CorruptedCheckpoint(f"corrupted checkpoint: {e}{hint}") from None
    if mismatch:
        raise ArchitectureMismatch(
            f"{step_dir / 'variables'}: saved arrays do not match the architecture in the folder's config.json "
            f"({'; '.join(mismatch[:3])}); use the config.json the checkpoint was trained with"
        )
    try:
        restored = manager.restore(step, args=ocp.args.Composite(variables=ocp.args.StandardRestore(template)))
    except Exception as e:
        raise CorruptedCheckpoint(
            f"corrupted checkpoint: {step_dir / 'variables'} is unreadable ({type(e).__name__}: "
            f"{str(e).splitlines()[0][:160]}); try an older --step or restore it from a copy"
        ) from None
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
