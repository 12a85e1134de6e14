"""Calibrate the mapper's occupied threshold on held-out val scenes and write the calibrated weights.

    python -m train.calibrate --checkpoint weights/small --shifts 0,0.5,1,1.5 --episodes 12 --steps 500 \\
        --scenes 12 --out runs/small_cal

Why: the mapper's BCE weights occupied cells by `mapper.occupied_pos_weight` w, which moves its optimal occupied
logit up by log w, so the maps over-call obstacles and the planner steers around phantom walls. For each shift s
the learned agent runs the same val episodes (`train.evaluate`'s episodes and seeds) with its mapper's occupied
logit lowered by s, folded into the head's bias (`training.weights.shift_mapper_logit`); the shift with the
best mean IoU against OccAnt's environment layout wins (`--metric`; ties go to the smaller shift). The winner is
written as a weights folder (weights.npz, config.json, meta.json with a "calibration" entry) that every consumer
of weights reads unchanged: `train.evaluate`, `tvenet_jax.export` and the robot runtime, `--init-from`. Every
shift's val means (95 % CIs) and its paired difference to the first shift go to <out>/calibration.json (with
every episode's scores, for paired comparisons of other weights on the same episodes) and are printed. Report
test-split numbers of the result with `train.evaluate --split test`, never these. `--channel explored` shifts the
explored logit instead (how much of the map counts as seen; meta.json's "calibration_explored" entry).
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from tvenet_jax.constants import MAP_CHANNELS  # noqa: E402
from tvenet_jax.core.stats import mean_ci95, paired_diff_ci95  # noqa: E402

REPORTED = ("layout_iou_mean", "layout_iou_free", "layout_iou_occ", "iou_mean", "coverage_m2", "collisions")
METRICS = ("layout_iou_mean", "iou_mean")


def _parse(argv):
    p = argparse.ArgumentParser(prog="python -m train.calibrate", description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", type=Path, required=True, help="weights folder or train.run workdir")
    p.add_argument("--out", type=Path, required=True, help="folder for the calibrated weights (not --checkpoint)")
    p.add_argument("--shifts", default="0,0.5,1,1.5", help="comma-separated logit shifts to try")
    p.add_argument("--channel", default="occupied", choices=MAP_CHANNELS,
                   help="the mapper logit to shift (occupied: the weighted BCE's overshoot; explored: how much of "
                        "the map counts as seen)")
    p.add_argument("--metric", default="layout_iou_mean", choices=METRICS, help="what the shift maximises")
    p.add_argument("--split", default="val", choices=("val", "test"), help="val (test only to reproduce a study)")
    p.add_argument("--episodes", type=int, default=12)
    p.add_argument("--steps", type=int, default=500)
    p.add_argument("--scenes", help="number of generated scenes, or a folder of .xml scenes (default: one per episode)")
    p.add_argument("--scene", type=Path, help="calibrate on this MJCF scene")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--localize", choices=("on", "off"),
                   help="map matching of the pose while calibrating (default: the checkpoint's setting, which the "
                        "calibrated weights keep)")
    p.add_argument("--batch", type=int, help="episodes run together (default: min(episodes, 4))")
    return p.parse_args(argv)


def parse_shifts(text: str) -> list[float]:
    try:
        shifts = [float(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise ValueError(f"--shifts {text!r}: give numbers separated by commas, e.g. --shifts 0,0.5,1") from None
    if not shifts or not all(math.isfinite(s) for s in shifts):
        raise ValueError(f"--shifts {text!r}: give at least one finite number, e.g. --shifts 0,0.5,1")
    if len(set(shifts)) != len(shifts):
        raise ValueError(f"--shifts {text!r}: each shift once")
    return shifts


def choose(table: dict[float, dict], metric: str) -> float:
    """The shift with the largest mean `metric` (the smallest shift among equals)."""
    return max(sorted(table), key=lambda s: (table[s]["mean"][metric], -s))


def summarize(rows: list[dict], base_rows: list[dict], metric: str) -> dict:
    mean, ci = {}, {}
    for k in REPORTED:
        mean[k], ci[k] = mean_ci95([r[k] for r in rows])
    diff, diff_ci = paired_diff_ci95([r[metric] for r in rows], [r[metric] for r in base_rows])
    return {"mean": mean, "ci95": ci, "paired_vs_first": {"metric": metric, "mean": diff, "ci95": diff_ci}}


def main(argv: list[str] | None = None) -> int:
    from train import evaluate as E
    from tvenet_jax.agents.registry import AgentUnavailableError, learned_agent_name
    from tvenet_jax.sim.scene_loader import SceneError
    from tvenet_jax.training import config as C
    from tvenet_jax.training.checkpoint import load_variables
    from tvenet_jax.training.weights import code_revision, save_weights, shift_mapper_logit

    t_start = time.perf_counter()
    args = _parse(argv)
    try:
        shifts = parse_shifts(args.shifts)
        if args.out.resolve() == args.checkpoint.resolve():
            raise ValueError(f"--out {args.out}: is the --checkpoint folder; write the calibrated weights elsewhere")
        cfg, variables = load_variables(args.checkpoint)
        agent_name = learned_agent_name(cfg.nets.mapper.kind)
        extra = [] if args.batch is None else ["--batch", str(args.batch)]
        extra += [] if args.localize is None else ["--localize", args.localize]
        eargs = E._parse(E.final_map_argv(agent_name, args, args.out / "scenes_eval", *extra))
        setup = E.prepare(eargs)
    except (SceneError, ValueError, AgentUnavailableError, C.ConfigError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2

    batch = args.batch or min(args.episodes, 4)
    per_shift: dict[float, list[dict]] = {}
    for s in shifts:
        agent = dataclasses.replace(setup.agent, variables=shift_mapper_logit(setup.agent.variables, s, args.channel))
        outs, _ = E.evaluate(setup.env, agent, setup.map_cfg, setup.scenes, setup.params, args.episodes,
                             args.steps, args.steps, args.seed, batch)
        per_shift[s] = [o.row for o in outs]
        m = np.mean([r[args.metric] for r in per_shift[s]])
        print(f"shift {s:g}: {args.metric} {100 * m:.1f} %", flush=True)

    table = {s: summarize(rows, per_shift[shifts[0]], args.metric) for s, rows in per_shift.items()}
    best = choose(table, args.metric)
    meta_path = args.checkpoint / "meta.json"
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {"source": str(args.checkpoint)}
    ch = args.channel
    entry = "calibration" if ch == "occupied" else f"calibration_{ch}"  # meta.json keeps each channel's record
    prior = float(meta.get(entry, {}).get(f"{ch}_logit_shift_total", 0.0))
    record = {
        f"{ch}_logit_shift": best, f"{ch}_logit_shift_total": prior + best, "metric": args.metric,
        "split": args.split, "episodes": args.episodes, "steps": args.steps, "seed": args.seed,
        "scenes": [sc.name for sc in setup.scenes], "from": str(args.checkpoint), "revision": code_revision(),
        "shifts": {f"{s:g}": table[s] for s in shifts},
    }
    save_weights(shift_mapper_logit(variables, best, ch), cfg, args.out, {**meta, entry: record})
    # calibration.json also keeps every episode's scores (meta.json only the means): another mapper evaluated on the
    # same val episodes can then be compared paired.
    def episodes(rows):
        return {k: [r[k] for r in rows] for k in ("episode", *REPORTED)}

    full = {**record, "shifts": {f"{s:g}": {**table[s], "per_episode": episodes(per_shift[s])} for s in shifts}}
    (args.out / "calibration.json").write_text(json.dumps(full, indent=2))
    _print(record, shifts, best, ch, time.perf_counter() - t_start)
    return 0


def _print(record: dict, shifts: list[float], best: float, channel: str, seconds: float) -> None:
    metric = record["metric"]
    print(f"\n{record['split']} split, {record['episodes']} episodes x {record['steps']} steps "
          f"(mean +- 95 % CI; paired: {metric} minus shift {shifts[0]:g})")
    heads = ("layout", "layout free", "layout occ", "footprint", "coverage m2", "collisions", "paired")
    print(f"{'shift':>6}" + "".join(f"{h:>16}" for h in heads))
    for s in shifts:
        t = record["shifts"][f"{s:g}"]
        cells = "".join(f"{t['mean'][k]:>9.3f}±{t['ci95'][k]:<6.3f}" for k in REPORTED)
        p = t["paired_vs_first"]
        print(f"{s:>6g}{cells}{p['mean']:>+9.3f}±{p['ci95']:<6.3f}" + ("  <- chosen" if s == best else ""))
    print(f"{channel} logit shift {best:g} folded into the mapper (total {record[f'{channel}_logit_shift_total']:g}); "
          f"{seconds:.0f} s")


if __name__ == "__main__":
    sys.exit(main())
