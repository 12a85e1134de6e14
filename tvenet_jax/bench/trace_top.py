"""Where a `jax.profiler` trace's device time goes: the top HLO ops (kernels grouped by the op that launched them).

    python -m tvenet_jax.bench.trace_top DIR [--top 25]

DIR is a trace written with `create_perfetto_trace=True` (`bench.train --pieces --profile DIR` writes one per
piece); every `perfetto_trace.json.gz` under it is summarised on its own. Device events are those of processes whose
name holds "/device:" (a GPU: its "XLA Ops" line, else its streams' kernels); without any (a CPU trace) the host
threads' events that carry an `hlo_op`. Nested events count by self time. An event's op is its `hlo_op` argument
where XLA wrote one, else its name; time is summed over calls. Where the trace's folder or one above it (up to DIR)
holds the compiled program's text as `hlo.txt.gz` (`bench.train --profile` writes it), each op is also named by the
JAX code it came from (its `op_name` metadata: the name stack, with the named scopes of the agent's parts).
"""

from __future__ import annotations

import argparse
import collections
import gzip
import json
import re
from pathlib import Path

WHERE = ("tf_op", "long_name", "source", "source_info")  # event arguments that say which JAX code an op is


SCOPES = ("ppo_update", "mapper_phase", "global_policy", "mapper", "planner", "local_policy", "physics", "render",
          "raycast", "normals", "gouraud", "lighting", "texture")  # the last five: the render's stages


def by_part(rows, sources: dict[str, str]) -> list[tuple[str, float, int]]:
    """[(part, µs, calls)] largest first: `summarise`'s rows grouped by the agent's named scopes in each op's JAX
    name stack (outermost first, joined by " > "), with " (grad)" where the op is a transpose (backward pass), and
    "other" where the stack names none of them."""
    parts: dict[str, list] = collections.defaultdict(lambda: [0.0, 0])
    for op, t, n, where in rows:
        stack = sources.get(op, where)
        words = [w for w in re.split(r"[/()]", stack) if w in SCOPES]
        names = list(dict.fromkeys(words))
        key = " > ".join(names) or "other"
        if names and "transpose(" in stack:
            key += " (grad)"
        parts[key][0] += t
        parts[key][1] += n
    return sorted(((k, t, n) for k, (t, n) in parts.items()), key=lambda r: -r[1])


def summarise(trace: dict, top: int | None = 25) -> tuple[float, int, list[tuple[str, float, int, str]]]:
    """(device µs in all, number of op events, [(op, µs, calls, where)] largest first) of one Chrome-format trace;
    `where` is the first of an op's WHERE arguments found, else "". An op's time is its self time: its events'
    durations less those of the events nested inside them on the same line (a `while` op spans its body's ops)."""
    events = trace["traceEvents"] if isinstance(trace, dict) else trace
    meta = [e for e in events if e.get("ph") == "M"]
    procs = {e["pid"]: e.get("args", {}).get("name", "") for e in meta if e.get("name") == "process_name"}
    threads = {(e["pid"], e["tid"]): e.get("args", {}).get("name", "") for e in meta if e.get("name") == "thread_name"}
    device = {pid for pid, name in procs.items() if "/device:" in name}
    if device:
        # A GPU's lines overlap (modules, ops, streams): count one. Its "XLA Ops" line has one event per HLO op;
        # without it, the streams' kernels.
        ops = {k for k, name in threads.items() if k[0] in device and name == "XLA Ops"}
        keep = ops or {k for k, name in threads.items() if k[0] in device and name.startswith("Stream")}
    else:  # a CPU trace: XLA's ops run on the host's threads, beside Python's and the runtime's own events
        keep = {k for k in threads if "/host:" in procs.get(k[0], "")}
    lines: dict[tuple, list] = collections.defaultdict(list)
    for e in events:
        if e.get("ph") == "X" and (e.get("pid"), e.get("tid")) in keep and (device or "hlo_op" in e.get("args", {})):
            lines[(e["pid"], e["tid"])].append(e)
    by_op: dict[str, list] = collections.defaultdict(lambda: [0.0, 0, ""])
    for line in lines.values():
        line.sort(key=lambda e: (float(e.get("ts", 0.0)), -float(e.get("dur", 0.0))))
        dur = [float(e.get("dur", 0.0)) for e in line]
        own = list(dur)
        enclosing: list[tuple[float, int]] = []  # (end time, index) of the events around the current one
        for i, e in enumerate(line):
            start = float(e.get("ts", 0.0))
            while enclosing and start >= enclosing[-1][0]:
                enclosing.pop()
            if enclosing:
                own[enclosing[-1][1]] -= dur[i]
            enclosing.append((start + dur[i], i))
        for e, t in zip(line, own, strict=True):
            args = e.get("args", {})
            row = by_op[args.get("hlo_op") or e.get("name", "?")]
            row[0] += t
            row[1] += 1
            row[2] = row[2] or next((str(args[k]) for k in WHERE if args.get(k)), "")
    rows = sorted(((op, t, int(n), where) for op, (t, n, where) in by_op.items()), key=lambda r: -r[1])
    return sum(r[1] for r in rows), sum(r[2] for r in rows), rows if top is None else rows[:top]


_HLO_LINE = re.compile(r'^\s*(?:ROOT )?%?([\w.\-]+) = .*?metadata=\{op_name="([^"]*)"')


def hlo_sources(text: str) -> dict[str, str]:
    """{instruction name: its op_name metadata (the JAX name stack)} from a compiled program's text
    (`Compiled.as_text()`)."""
    out = {}
    for line in text.splitlines():
        m = _HLO_LINE.match(line)
        if m:
            out.setdefault(*m.groups())
    return out


def _sources_near(trace_file: Path, root: Path) -> dict[str, str]:
    for d in trace_file.parents:
        if (d / "hlo.txt.gz").exists():
            with gzip.open(d / "hlo.txt.gz", "rt") as fh:
                return hlo_sources(fh.read())
        if d == root:
            break
    return {}


def profile_call(compiled, args, out: Path) -> None:
    """Run a compiled program (`jax.jit(f).lower(*args).compile()`) once under the profiler, writing what `main`
    reads under `out`: its Perfetto trace and its HLO text (`hlo.txt.gz`, which names each op after its JAX code)."""
    import jax

    with jax.profiler.trace(str(out), create_perfetto_trace=True):
        jax.block_until_ready(compiled(*args))
    with gzip.open(Path(out) / "hlo.txt.gz", "wt") as f:
        f.write(compiled.as_text())


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dir", type=Path)
    p.add_argument("--top", type=int, default=25)
    args = p.parse_args(argv)
    files = sorted(args.dir.rglob("perfetto_trace.json.gz"))
    if not files:
        p.error(f"no perfetto_trace.json.gz under {args.dir}: write the trace with create_perfetto_trace=True")
    for f in files:
        with gzip.open(f, "rt") as fh:
            total, count, rows = summarise(json.load(fh), None)
        sources = _sources_near(f, args.dir)
        print(f"\n{f.relative_to(args.dir)}: {total / 1e3:,.1f} ms of device time in {count:,} events")
        print("  by part (the agent's named scopes):")
        for part, t, n in by_part(rows, sources):
            print(f"  {100 * t / max(total, 1e-9):5.1f} %  {t / 1e3:9.2f} ms  {n:6d} x  {part}")
        print(f"  top {args.top} ops:")
        for op, t, n, where in rows[: args.top]:
            where = sources.get(op, where)
            print(f"  {100 * t / max(total, 1e-9):5.1f} %  {t / 1e3:9.2f} ms  {n:6d} x  {op[:60]}  {where[-140:]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
