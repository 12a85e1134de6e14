"""Forward-latency benchmark of every network: `python -m tvenet_jax.bench.models [--batch 1,256] [--small]`.

Prints module, parameter count, forward GFLOP per sample (XLA's cost analysis of the compiled eval-mode forward
at the smallest batch, divided by it) and median jitted eval-mode forward latency (ms, `block_until_ready`, after
a warm-up call) per batch size, and the device. A batch whose estimated time (from the
smaller batches) exceeds `--budget-s` per run is skipped and marked `skip`.
"""

from __future__ import annotations

import argparse
import statistics
import time

import jax

from tvenet_jax.bench import provenance
from tvenet_jax.networks import NetworksConfig, make_aux_model, make_networks, param_count


def _time_forward(net, variables, batch: int, runs: int) -> tuple[float, float | None]:
    """(median ms of the jitted forward, GFLOP per sample from XLA's cost analysis of it, None if it gives none)."""
    inputs = net.example_inputs(jax.random.key(batch), batch)
    fn = jax.jit(net.apply).lower(variables, *inputs).compile()
    cost = fn.cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    gflop = cost["flops"] / batch / 1e9 if cost and "flops" in cost else None
    jax.block_until_ready(fn(variables, *inputs))  # warm-up
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(variables, *inputs))
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e3, gflop


def run(cfg: NetworksConfig, batches: list[int], runs: int, budget_s: float, only: list[str] | None) -> list:
    nets = make_networks(cfg)
    nets["aux"] = make_aux_model(cfg.mapper.tfpm, cfg.aux)
    rows = []
    for name, net in nets.items():
        if only and name not in only:
            continue
        variables = net.init(jax.random.key(0))
        row = {"module": name, "params": param_count(variables), "gflop": None}
        per_item = None
        for b in sorted(batches):
            if per_item is not None and per_item * b / 1e3 > budget_s:
                row[b] = None
                continue
            ms, gflop = _time_forward(net, variables, b, runs if per_item is None or per_item * b < 2e3 else 2)
            row[b] = ms
            if row["gflop"] is None:  # from the smallest batch timed
                row["gflop"] = gflop
            per_item = ms / b
        rows.append(row)
    return rows


def format_table(rows: list, batches: list[int], title: str) -> str:
    head = f"{'module':<14} {'params':>11} {'GFLOP/sample':>12} "
    head += " ".join(f"{f'b={b} ms':>12}" for b in sorted(batches))
    lines = [title, head, "-" * len(head)]
    for r in rows:
        cells = " ".join(f"{'skip' if r[b] is None else f'{r[b]:.2f}':>12}" for b in sorted(batches))
        gflop = "n/a" if r.get("gflop") is None else f"{r['gflop']:.3f}"
        lines.append(f"{r['module']:<14} {r['params']:>11,} {gflop:>12} {cells}")
    return "\n".join(lines)


def device_name() -> str:
    """The first JAX device, with the CPU model and core count when it is the host CPU."""
    dev = jax.devices()[0]
    return f"{dev.platform} {dev.device_kind}" if dev.platform != "cpu" else f"cpu {provenance.cpu_name()}"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", default="1,256", help="comma-separated batch sizes")
    ap.add_argument("--small", action="store_true", help="NetworksConfig.small() instead of the paper sizes")
    ap.add_argument("--runs", type=int, default=5, help="timed runs per cell (median)")
    ap.add_argument("--budget-s", type=float, default=20.0, help="skip a batch estimated slower than this")
    ap.add_argument("--only", default="", help="comma-separated module names")
    args = ap.parse_args(argv)
    batches = [int(b) for b in args.batch.split(",") if b]
    cfg = NetworksConfig.small() if args.small else NetworksConfig()
    only = [m for m in args.only.split(",") if m] or None
    rows = run(cfg, batches, args.runs, args.budget_s, only)
    title = (f"{'small' if args.small else 'paper'} config, device: {device_name()} (jax {jax.__version__}), "
             f"eval-mode jitted forward, median of {args.runs}")
    print(format_table(rows, batches, title))


if __name__ == "__main__":
    main()
