"""What a benchmark measured: the date, the command, the code (git revision and a digest of the sources), the
devices, the host CPU and the versions, printed as the first lines of every bench's output."""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path


def sources_digest(pkg: Path | None = None) -> str:
    """sha256 (12 hex digits) of the library's Python sources (`tvenet_jax/**/*.py`, by relative path): names the
    code measured even where a copied checkout's git metadata is stale; the same files give the same digest."""
    import hashlib

    pkg = Path(__file__).resolve().parents[1] if pkg is None else pkg
    h = hashlib.sha256()
    for f in sorted(pkg.rglob("*.py")):
        h.update(f.relative_to(pkg).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:12]


def source_rev() -> str:
    """Git revision of the code being measured (read-only git calls), or why it is unknown, and `sources_digest`."""
    import subprocess

    root = str(Path(__file__).resolve().parents[2])
    digest = f"sources {sources_digest()}"
    try:
        run = lambda *a: subprocess.run(  # noqa: E731
            ["git", "-C", root, *a], capture_output=True, text=True, timeout=10, check=True
        ).stdout.strip()
        dirty = run("status", "--porcelain", "--untracked-files=no")
        return run("rev-parse", "--short", "HEAD") + (" + uncommitted changes" if dirty else "") + f" ({digest})"
    except (OSError, subprocess.SubprocessError):
        return f"unknown, not a git checkout ({digest})"


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return f"{line.split(':', 1)[1].strip()} ({os.cpu_count()} logical cores)"
    except OSError:
        pass
    return f"{platform.processor() or platform.machine()} ({os.cpu_count()} logical cores)"


def dist_version(dist: str) -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(dist)
    except PackageNotFoundError:
        return "?"


def header(module: str, argv: list[str], dists: tuple[str, ...] = ("jaxlib", "flax", "optax")) -> str:
    """The lines a bench prints first: date, `python -m MODULE ARGV`, code, devices, host CPU, versions."""
    import jax
    import numpy as np

    versions = {"python": platform.python_version(), "jax": jax.__version__,
                **{d: dist_version(d) for d in dists}, "numpy": np.__version__}
    return "\n".join([
        f"date: {time.strftime('%Y-%m-%d %H:%M %Z')}",
        f"command: python -m {module} {' '.join(argv)}".rstrip(),
        f"code: {source_rev()}",
        f"devices: {jax.devices()} ({jax.devices()[0].device_kind})",
        f"host CPU: {cpu_name()}",
        "versions: " + ", ".join(f"{k} {v}" for k, v in versions.items()),
    ])
