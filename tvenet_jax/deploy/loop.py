"""The robot loop: camera frame -> agent -> record -> pictures -> motors, timed like the paper's Table 1.

Per step: "prepare input" (frame -> network tensors), "inference" (the whole agent step: networks, map
registration, planner, sampling; broken down in `StepTimings.stages`), "record" (trajectory line + maps on
disk), "image write" (picture panel PNG). Motor time is measured apart (`motion`); it is not compute.
Every exit path goes through `SafetyStop`, which stops the motors.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from collections.abc import Callable

from tvenet_jax.constants import ACTION_NAMES
from tvenet_jax.deploy.hardware import CameraLost, SafetyStop

COLUMNS = ("prepare", "inference", "record", "image_write")
COLUMN_TITLES = {
    "prepare": "prepare input",
    "inference": "inference",
    "record": "record",
    "image_write": "image write",
}


@dataclasses.dataclass
class StepTimings:
    """Seconds of one step: the Table 1 columns, the motion, and the inference stages."""

    prepare: float
    inference: float
    record: float
    image_write: float
    motion: float
    stages: dict[str, float]


@dataclasses.dataclass
class RunResult:
    """steps: steps completed; reason: 'done', 'camera lost' or 'motion timeout'; timings per
    step; outputs: the agent's StepOutputs (kept only if `keep_outputs`)."""

    steps: int
    reason: str
    timings: list[StepTimings]
    outputs: list

    def medians(self) -> dict[str, float]:
        """Median seconds of each column and stage over the steps (the first step, which includes lazy
        initialisation, is left out when there are more than two)."""
        rows = self.timings[1:] if len(self.timings) > 2 else self.timings
        if not rows:
            return {}
        out = {c: statistics.median(getattr(r, c) for r in rows) for c in (*COLUMNS, "motion")}
        for k in rows[0].stages:
            out[f"stage.{k}"] = statistics.median(r.stages[k] for r in rows)
        return out


def format_step(out, tm: StepTimings) -> str:
    return (
        f"step {out.t:4d} {ACTION_NAMES[out.action]:<10} p=[{' '.join(f'{p:.2f}' for p in out.probs)}] "
        f"(x,y,th)=({out.pose[0]:+.2f},{out.pose[1]:+.2f},{out.pose[2]:+.2f}) "
        f"(m,n)=({out.cell[0]},{out.cell[1]}) "
        f"| prepare {tm.prepare * 1e3:6.1f} ms  inference {tm.inference * 1e3:7.1f} ms  "
        f"record {tm.record * 1e3:6.1f} ms  image write {tm.image_write * 1e3:6.1f} ms"
    )


def format_table(rows: dict[str, dict[str, float]], title: str = "Time per step (s), median") -> str:
    """Markdown table in the layout of Table 1: one row per setup, seconds per column."""
    head = "| setup | " + " | ".join(COLUMN_TITLES[c] for c in COLUMNS) + " |"
    lines = [f"{title}", "", head, "|---" * (len(COLUMNS) + 1) + "|"]
    for name, med in rows.items():
        lines.append(f"| {name} | " + " | ".join(f"{med.get(c, float('nan')):.4f}" for c in COLUMNS) + " |")
    return "\n".join(lines)


def run_loop(
    agent,
    camera,
    motors,
    steps: int,
    recorder=None,
    frame_timeout_s: float = 2.0,
    motion_timeout_s: float | None = None,
    log: Callable[[str], None] | None = print,
    keep_outputs: bool = False,
    odometry: Callable[[], object] | None = None,
) -> RunResult:
    """Run `steps` agent steps on `camera` / `motors` (hardware or virtual); returns after a camera loss or a
    motion timeout (`motion_timeout_s`, watchdog) with the reason, motors stopped; re-raises any other
    exception after stopping them.

    odometry: optional callable giving the body-frame motion since the previous frame (None: the agent uses
    the commanded motion of its last action).
    """
    timings: list[StepTimings] = []
    outputs: list = []
    say = log or (lambda _msg: None)
    done = 0
    with SafetyStop(motors, motion_timeout_s, say) as safety:
        try:
            for _ in range(steps):
                rgb = camera.read(frame_timeout_s)
                if rgb is None:
                    raise CameraLost(f"no camera frame within {frame_timeout_s:.1f} s")
                t0 = time.perf_counter()
                inp = agent.prepare(rgb)
                t1 = time.perf_counter()
                out = agent.act(inp, None if odometry is None else odometry())
                t2 = time.perf_counter()
                if recorder is not None:
                    recorder.record(out, agent.global_map)
                t3 = time.perf_counter()
                if recorder is not None:
                    recorder.write_image(rgb, out, agent.global_map, agent.config.maps.res)
                t4 = time.perf_counter()
                with safety.motion():
                    motors.execute(out.action)
                t5 = time.perf_counter()
                tm = StepTimings(t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, dict(out.timings))
                timings.append(tm)
                if keep_outputs:
                    outputs.append(out)
                done += 1
                say(format_step(out, tm))
                if safety.reason:  # the watchdog stopped a motion that overran
                    break
        except CameraLost as e:
            safety.reason = "camera lost"
            say(f"safety: {e}; stopping")
    return RunResult(done, safety.reason or "done", timings, outputs)
