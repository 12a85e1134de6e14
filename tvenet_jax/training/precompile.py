"""Compile a jitted program on a background thread while the host does other work.

XLA compiles on the host's CPU cores; a training run's pretraining stages (Aux, the Local Policy's warm start, the
mapper's pretraining) mostly wait on the accelerator. Compiling the epoch program alongside them takes its
minutes of compile off the critical path. `jit(f).lower(*args).compile()` fills the same in-memory cache a call
of `f(*args)` looks in (and the persistent cache where one is configured), so the first call only traces; when the
arguments the call gets differ in shape, dtype or placement from those given here, the call compiles as it would
have, and nothing is lost but the host time.

It pays where cores are idle while the accelerator works; on a 2-core CPU the compile and the pretraining compete
for the same cores (the CPU default: training 284 -> 215 s, but Aux + warm start 36 -> 99 s; 6 min 17 s against
6 min 0 s in all, identical metrics); on a fresh H100 it took a first epoch from 225 s to 129 s. So `train.run`
does it by default with an accelerator only (`--compile-ahead auto|on|off`).
"""

from __future__ import annotations

import threading
import time


class BackgroundCompile:
    """Start compiling `fn` (a `jax.jit` function) for `args` now; `wait()` blocks until it is done."""

    def __init__(self, fn, *args, name: str = "program"):
        self.name = name
        self.error: BaseException | None = None
        self.seconds = 0.0
        # Not a daemon: an interpreter exiting during an XLA compile would tear it down mid-way.
        self._thread = threading.Thread(target=self._run, args=(fn, args), name=f"compile-{name}")
        self._thread.start()

    def _run(self, fn, args) -> None:
        t = time.time()
        try:
            fn.lower(*args).compile()
        except Exception as e:  # noqa: BLE001 - the foreground call compiles again and raises it where it belongs
            self.error = e
        self.seconds = time.time() - t

    def wait(self) -> float:
        """Block until the compile has finished; returns the seconds waited."""
        t = time.time()
        self._thread.join()
        return time.time() - t
