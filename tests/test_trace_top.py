"""bench.trace_top: a GPU trace's overlapping lines are counted once, and ops are named after their JAX code."""

import gzip
import json

import jax
import jax.numpy as jnp

from tvenet_jax.bench import trace_top


def _m(pid, tid, kind, name):
    return {"ph": "M", "pid": pid, "tid": tid, "name": kind, "args": {"name": name}}


def _x(pid, tid, name, ts, dur, **args):
    return {"ph": "X", "pid": pid, "tid": tid, "name": name, "ts": ts, "dur": dur, "args": args}


def _trace():
    return {"traceEvents": [
        _m(1, 0, "process_name", "/host:CPU"), _m(2, 0, "process_name", "/device:GPU:0"),
        _m(2, 1, "thread_name", "XLA Modules"), _m(2, 2, "thread_name", "XLA Ops"),
        _m(2, 3, "thread_name", "Stream #14(Compute)"),
        _x(1, 0, "$python frame", 0, 900.0),
        _x(2, 1, "jit_epoch", 0, 200.0),  # the module spans its ops: not counted again
        _x(2, 2, "while.3", 0, 100.0, hlo_op="while.3"),  # spans two of its body's ops: 50 us of its own
        _x(2, 2, "fusion.1", 10, 30.0, hlo_op="fusion.1"), _x(2, 2, "fusion.1", 50, 20.0, hlo_op="fusion.1"),
        _x(2, 2, "conv.2", 120, 40.0, hlo_op="conv.2"),
        _x(2, 3, "kernel_a", 10, 50.0), _x(2, 3, "kernel_b", 120, 40.0),  # the same work as the ops' line
    ]}


def test_gpu_trace_counts_the_ops_line_once_by_self_time():
    total, count, rows = trace_top.summarise(_trace())
    assert (total, count) == (140.0, 4)
    assert {op: (t, n) for op, t, n, _ in rows} == {"fusion.1": (50.0, 2), "while.3": (50.0, 1), "conv.2": (40.0, 1)}
    assert [t for _, t, _, _ in rows] == sorted((t for _, t, _, _ in rows), reverse=True)


def test_cpu_trace_counts_only_xla_ops_by_self_time():
    trace = {"traceEvents": [
        _m(1, 0, "process_name", "/host:CPU"), _m(1, 7, "thread_name", "worker"),
        _x(1, 7, "$api.py block_until_ready", 0, 500.0),  # Python's and the runtime's events: no hlo_op
        _x(1, 7, "ThunkExecutor::Execute", 0, 400.0),
        _x(1, 7, "while.5", 0, 60.0, hlo_op="while.5"),
        _x(1, 7, "fusion.7", 5, 20.0, hlo_op="fusion.7"), _x(1, 7, "fusion.7", 30, 20.0, hlo_op="fusion.7"),
    ]}
    total, count, rows = trace_top.summarise(trace)
    assert (total, count) == (60.0, 3)
    assert [(op, t, n) for op, t, n, _ in rows] == [("fusion.7", 40.0, 2), ("while.5", 20.0, 1)]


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


def test_parts_group_ops_by_the_agents_scopes_with_the_backward_apart():
    @jax.named_scope("local_policy")
    def net(w, x):
        return jnp.tanh(x @ w).sum()

    @jax.named_scope("ppo_update")
    def update(w, x):
        return w - 0.1 * jax.grad(net)(w, x)

    text = jax.jit(update).lower(jnp.ones((4, 4)), jnp.ones((3, 4))).compile().as_text()
    sources = trace_top.hlo_sources(text)
    ops = list(sources)
    rows = [(op, 10.0, 1, "") for op in ops] + [("unknown.9", 5.0, 2, "")]
    parts = {k: (t, n) for k, t, n in trace_top.by_part(rows, sources)}
    assert parts["other"][0] >= 5.0  # the unknown op and the program's parameters
    assert set(parts) <= {"other", "ppo_update", "ppo_update > local_policy", "ppo_update > local_policy (grad)"}
    assert "ppo_update > local_policy (grad)" in parts, sources
    assert sum(t for t, _ in parts.values()) == 10.0 * len(ops) + 5.0
