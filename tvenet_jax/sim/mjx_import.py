"""`mujoco.mjx` for the simulator, imported once with the notes of its optional Warp backend kept quiet.

Importing `mujoco.mjx` probes for NVIDIA Warp (`mujoco/mjx/warp/__init__.py`) and, when it is not installed,
`print`s "Failed to import warp: ..." and "Failed to import mujoco_warp: ..." to stdout. The simulator never uses
the Warp backend (MJX's JAX implementation runs everything), so those lines are noise at the start of every command.
They are plain prints (no logger, warning or option governs them), so the import runs here with stdout captured and
every other line it prints is passed through unchanged. `from tvenet_jax.sim.mjx_import import mjx` is the one
place the package imports `mujoco.mjx`.
"""

from __future__ import annotations

import contextlib
import io
import sys

_PROBE_NOTES = ("Failed to import warp:", "Failed to import mujoco_warp:")


def _import_mjx():
    if "mujoco.mjx" in sys.modules:
        return sys.modules["mujoco.mjx"]
    captured = io.StringIO()
    try:
        with contextlib.redirect_stdout(captured):
            from mujoco import mjx
    finally:
        for line in captured.getvalue().splitlines(keepends=True):
            if not line.startswith(_PROBE_NOTES):
                sys.stdout.write(line)
    return mjx


mjx = _import_mjx()
