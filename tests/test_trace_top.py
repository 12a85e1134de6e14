"""bench.trace_top: a GPU trace's overlapping lines are counted once, and ops are named after their JAX code."""

import gzip
import json

import jax
import jax.numpy as jnp

from tvenet_jax.bench import trace_top


def _trace():
    m = lambda pid, tid, kind, name: {"ph": "M", "pid": pid, "tid": tid, "name": kind, "args": {"name": name}}  # noqa: E731
    x = lambda pid, tid, name, dur, **args: {"ph": "X", "pid": pid, "tid": tid, "name": name, "dur": dur,  # noqa: E731
                                             "ts": 0, "args": args}
    return {"traceEvents": [
        m(1, 0, "process_name", "/host:CPU"), m(2, 0, "process_name", "/device:GPU:0"),
        m(2, 1, "thread_name", "XLA Modules"), m(2, 2, "thread_name", "XLA Ops"),
        m(2, 3, "thread_name", "Stream #14(Compute)"),
        x(1, 0, "$python frame", 900.0),
        x(2, 1, "jit_epoch", 100.0),  # the module spans its ops: not counted again
        x(2, 2, "fusion.1", 30.0, hlo_op="fusion.1"), x(2, 2, "fusion.1", 20.0, hlo_op="fusion.1"),
        x(2, 2, "conv.2", 40.0, hlo_op="conv.2"),
        x(2, 3, "kernel_a", 50.0), x(2, 3, "kernel_b", 40.0),  # the same work as the ops' line
    ]}


def test_gpu_trace_counts_the_ops_line_once_and_sorts_by_time():
    total, count, rows = trace_top.summarise(_trace())
    assert (total, count) == (90.0, 3)
    assert [(op, t, n) for op, t, n, _ in rows] == [("fusion.1", 50.0, 2), ("conv.2", 40.0, 1)]


def test_ops_are_named_by_the_compiled_programs_name_stack(tmp_path):
    @jax.named_scope("planner")
    def f(x):
        return jnp.sin(x) * 2.0 + jnp.cos(x).sum()

    text = jax.jit(f).lower(jnp.ones(8)).compile().as_text()
    sources = trace_top.hlo_sources(text)
    assert sources and any("planner" in v for v in sources.values())
    run = tmp_path / "piece" / "plugins" / "profile" / "t0"
    run.mkdir(parents=True)
    with gzip.open(run / "perfetto_trace.json.gz", "wt") as fh:
        json.dump(_trace(), fh)
    with gzip.open(tmp_path / "piece" / "hlo.txt.gz", "wt") as fh:
        fh.write(text.replace(next(iter(sources)), "fusion.1"))
    assert trace_top._sources_near(run / "perfetto_trace.json.gz", tmp_path)["fusion.1"] == next(iter(sources.values()))
    assert trace_top.main([str(tmp_path), "--top", "2"]) == 0
