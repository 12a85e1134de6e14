"""Learning curves of a run as one PNG (`curves.png` next to `metrics.jsonl`), drawn with OpenCV.

    python -m tvenet_jax.training.curves RUN_DIR [--out FILE.png]
    python -m tvenet_jax.training.curves --evals EVAL_DIR [EVAL_DIR ...] --out FILE.png
    python -m tvenet_jax.training.curves --runs RUN_DIR [RUN_DIR ...] [--labels ...] [--smooth K] --out FILE.png

Panels (x: env frames): mapper BCE, the pose estimator's error vs odometry's, coverage per episode, the local and
global PPO returns (mean local reward per step, global return per decision); and the held-out evaluation of the run
(`eval.json`, written by the end-of-run report): mean IoU over the episode's steps per agent (paper Fig. 9). A panel
whose metric the run did not log says so. `train.run` rewrites the PNG after every epoch and after the report.
`--runs` overlays the training panels of several runs (an ablation, a mapper comparison), one line per run,
optionally as a trailing mean over K epochs.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import cv2
import numpy as np

# (title, [(metrics key, legend)]): the series of each panel
PANELS = (
    ("mapper BCE", [("mapper/bce", "train batch")]),
    ("pose error per step (m)", [("pose_err_est", "estimator"), ("pose_err_odom", "odometry")]),
    ("coverage per episode (m2)", [("coverage_m2", "train envs")]),
    ("local PPO: reward per step", [("local_reward", "mean")]),
    ("global PPO: return per decision", [("global_return", "mean")]),
)
EVAL_AGENTS = (("tvenet (trained)", "trained"), ("untrained", "untrained"), ("frontier (GT depth)", "frontier"))
COLOURS = ((200, 80, 30), (40, 140, 230), (60, 170, 60), (30, 30, 200), (160, 60, 160), (20, 160, 200),
           (90, 90, 90))  # BGR
PANEL_W, PANEL_H, MARGIN = 420, 260, 48


def read_metrics(path: str | Path) -> list[dict]:
    """The rows of a `metrics.jsonl` (damaged lines, e.g. cut by a kill mid-write, are skipped)."""
    rows = []
    for line in Path(path).read_text(errors="replace").splitlines():
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(row, dict) and "step" in row:
            rows.append(row)
    return rows


def series(rows: list[dict], key: str) -> tuple[np.ndarray, np.ndarray]:
    """(env frames, values) of `key` over the rows that hold a finite value for it."""
    pts = [(r["step"], r[key]) for r in rows if isinstance(r.get(key), (int, float)) and math.isfinite(r[key])]
    return (np.array([p[0] for p in pts], np.float64), np.array([p[1] for p in pts], np.float64))


def _fmt(v: float) -> str:
    return f"{v:.3g}" if abs(v) < 1e4 else f"{v:.2e}"


def _text(img, s, org, scale=0.42, colour=(40, 40, 40)):
    cv2.putText(img, s, org, cv2.FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv2.LINE_AA)


def _legend_corner(lines_px: list[np.ndarray], n: int, box, width: int = 110) -> tuple[int, int]:
    """Top-left pixel of the legend: the plot corner whose legend box covers the fewest points of the lines."""
    x0, y0, x1, y1 = box
    height = 15 * n + 4
    corners = [(x1 - width, y0 + 4), (x0 + 8, y0 + 4), (x1 - width, y1 - height - 4), (x0 + 8, y1 - height - 4)]
    samples = [np.zeros((0, 2))]
    for p in lines_px:
        samples.append(p)
        if len(p) > 1:  # points along each segment, not only its ends
            t = np.linspace(0.0, 1.0, 16)[:, None, None]
            samples.append((p[:-1] + (p[1:] - p[:-1]) * t).reshape(-1, 2))
    pts = np.concatenate(samples)

    def covered(corner):
        cx, cy = corner
        inside = (pts[:, 0] >= cx) & (pts[:, 0] <= cx + width) & (pts[:, 1] >= cy) & (pts[:, 1] <= cy + height)
        return int(inside.sum())

    return min(corners, key=covered)  # ties keep the first: top right, as before


def draw_panel(title: str, lines: list[tuple[str, np.ndarray, np.ndarray]], xlabel: str = "env frames",
               empty: str = "not logged by this run") -> np.ndarray:
    """One panel (uint8 [PANEL_H, PANEL_W, 3]): a line per (legend, x, y), points marked when there are few."""
    img = np.full((PANEL_H, PANEL_W, 3), 255, np.uint8)
    _text(img, title, (MARGIN, 18), 0.5)
    x0, y0, x1, y1 = MARGIN, 28, PANEL_W - 12, PANEL_H - 34
    cv2.rectangle(img, (x0, y0), (x1, y1), (180, 180, 180), 1)
    lines = [(n, x, y) for n, x, y in lines if len(x)]
    if not lines:
        _text(img, empty, (x0 + 20, (y0 + y1) // 2))
        return img
    xs = np.concatenate([x for _, x, _ in lines])
    ys = np.concatenate([y for _, _, y in lines])
    xlo, xhi = float(xs.min()), float(xs.max())
    ylo, yhi = float(ys.min()), float(ys.max())
    if xhi == xlo:
        xlo, xhi = xlo - 1.0, xhi + 1.0
    if yhi == ylo:
        ylo, yhi = ylo - max(abs(ylo), 1.0) * 0.05, yhi + max(abs(yhi), 1.0) * 0.05
    pad = 0.05 * (yhi - ylo)
    ylo, yhi = ylo - pad, yhi + pad

    def to_px(x, y):
        u = x0 + (x - xlo) / (xhi - xlo) * (x1 - x0)
        v = y1 - (y - ylo) / (yhi - ylo) * (y1 - y0)
        return np.stack([u, v], -1).round().astype(np.int32)

    drawn = []
    for i, (_, x, y) in enumerate(lines):
        colour = COLOURS[i % len(COLOURS)]
        pts = to_px(x, y)
        if len(pts) > 1:
            cv2.polylines(img, [pts.reshape(-1, 1, 2)], False, colour, 2, cv2.LINE_AA)
        if len(pts) <= 40:
            for p in pts:
                cv2.circle(img, (int(p[0]), int(p[1])), 3, colour, -1, cv2.LINE_AA)
        drawn.append(pts)
    lx, ly = _legend_corner(drawn, len(lines), (x0, y0, x1, y1))
    for i, (name, _, _) in enumerate(lines):
        _text(img, name, (lx, ly + 12 + 15 * i), 0.4, COLOURS[i % len(COLOURS)])
    _text(img, _fmt(yhi), (2, y0 + 10), 0.35)
    _text(img, _fmt(ylo), (2, y1), 0.35)
    _text(img, _fmt(xlo), (x0, y1 + 14), 0.35)
    _text(img, _fmt(xhi), (x1 - 50, y1 + 14), 0.35)
    _text(img, xlabel, ((x0 + x1) // 2 - 30, y1 + 28), 0.38)
    return img


def eval_lines(report: dict | None) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(legend, episode steps, mean IoU) per agent of an `eval.json` (none without one)."""
    if not report or "curve_iou_mean" not in report:
        return []
    steps = np.asarray(report["curve_steps"], np.float64)
    return [(legend, steps, np.asarray(report["curve_iou_mean"][name], np.float64))
            for name, legend in EVAL_AGENTS if name in report["curve_iou_mean"]]


def plot_curves(rows: list[dict], out: str | Path, report: dict | None = None) -> Path:
    """Write the panels of `PANELS` for `rows` (metrics.jsonl rows) and the held-out IoU curves of `report`
    (an eval.json) to `out` (PNG, 3 x 2 panels); returns it."""
    panels = [draw_panel(title, [(legend, *series(rows, key)) for key, legend in keys]) for title, keys in PANELS]
    panels.append(draw_panel("held-out mean IoU over the episode", eval_lines(report), xlabel="episode step",
                             empty="no eval.json yet (end-of-run report)"))
    return write_png(out, np.concatenate([np.concatenate(panels[i:i + 3], axis=1) for i in (0, 3)], axis=0))


def write_png(out: str | Path, img: np.ndarray) -> Path:
    """Write `img` to `out` atomically (a reader never sees half a PNG); returns the path."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.stem + ".tmp.png")
    if not cv2.imwrite(str(tmp), img):
        raise OSError(f"{out}: OpenCV could not write the PNG")
    tmp.replace(out)
    return out


def write_run_curves(run: str | Path, out: str | Path | None = None) -> Path:
    """curves.png of a training workdir from its metrics.jsonl and (when present) eval.json."""
    run = Path(run)
    report = json.loads((run / "eval.json").read_text()) if (run / "eval.json").is_file() else None
    return plot_curves(read_metrics(run / "metrics.jsonl"), out or run / "curves.png", report)


def read_eval_curve(folder: str | Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(episode steps, {column: values}) of the `curve.csv` that `train.evaluate --out FOLDER` writes."""
    path = Path(folder) / "curve.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: not found; pass the --out folder of a `python -m train.evaluate` run")
    lines = [ln.split(",") for ln in path.read_text().splitlines() if ln.strip()]
    head, body = lines[0], np.array(lines[1:], np.float64).reshape(-1, len(lines[0]))
    if "step" not in head or len(body) == 0:
        raise ValueError(f"{path}: expected a header with 'step' and at least one row")
    cols = {name: body[:, i] for i, name in enumerate(head)}
    return cols.pop("step"), cols


def plot_eval_curves(folders: list[str | Path], out: str | Path, labels: list[str] | None = None) -> Path:
    """Per-step held-out curves of several `train.evaluate` folders (paper Fig. 9/11): mean IoU, occupied IoU and
    coverage over the episode, one line per folder (legend: its agent, from metrics.json, or `labels`)."""
    curves = [read_eval_curve(f) for f in folders]
    if labels is None:
        labels = []
        for f in folders:
            meta = Path(f) / "metrics.json"
            agent = json.loads(meta.read_text()).get("agent") if meta.is_file() else None
            labels.append(str(agent or Path(f).name))
    if len(labels) != len(folders):
        raise ValueError(f"{len(labels)} labels for {len(folders)} folders")
    panels = [
        draw_panel(title, [(lab, x, c[key]) for lab, (x, c) in zip(labels, curves, strict=True) if key in c],
                   xlabel="episode step")
        for title, key in (("mean IoU", "iou_mean"), ("occupied IoU", "iou_occ"), ("coverage (m2)", "coverage_m2"))
    ]
    return write_png(out, np.concatenate(panels, axis=1))


# (title, metrics key): the one-series panels of PANELS, which `--runs` overlays one line per run
COMPARED = tuple((title, keys[0][0]) for title, keys in PANELS if len(keys) == 1)


def trailing_mean(y: np.ndarray, k: int) -> np.ndarray:
    """Mean of the last `k` values at each point (fewer at the start); `k <= 1` returns `y`."""
    if k <= 1 or len(y) == 0:
        return y
    c = np.cumsum(np.concatenate([[0.0], y]))
    i = np.arange(1, len(y) + 1)
    lo = np.maximum(i - k, 0)
    return (c[i] - c[lo]) / (i - lo)


def plot_run_comparison(runs: list[str | Path], out: str | Path, labels: list[str] | None = None,
                        smooth: int = 1) -> Path:
    """The training panels of `COMPARED` for several workdirs, one line per run (legend: its folder name or
    `labels`), each a trailing mean over `smooth` epochs; written to `out` (PNG, 1 x 4 panels)."""
    labels = labels or [Path(r).name for r in runs]
    if len(labels) != len(runs):
        raise ValueError(f"{len(labels)} labels for {len(runs)} runs")
    if smooth < 1:
        raise ValueError(f"--smooth {smooth}: must be >= 1 (epochs)")
    rows = []
    for r in runs:
        path = Path(r) / "metrics.jsonl"
        if not path.is_file():
            raise FileNotFoundError(f"{path}: not found; pass the --workdir of a `python -m train.run`")
        rows.append(read_metrics(path))
    title = "" if smooth == 1 else f" (mean of {smooth} epochs)"
    panels = [draw_panel(name + title, [(lab, x, trailing_mean(y, smooth))
                                        for lab, (x, y) in zip(labels, (series(r, key) for r in rows), strict=True)])
              for name, key in COMPARED]
    return write_png(out, np.concatenate(panels, axis=1))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m tvenet_jax.training.curves", description=__doc__.splitlines()[0])
    p.add_argument("run", nargs="?", help="training workdir (holds metrics.jsonl)")
    p.add_argument("--evals", nargs="+", metavar="DIR", help="instead: `train.evaluate --out` folders to compare "
                                                              "over the episode (needs --out)")
    p.add_argument("--runs", nargs="+", metavar="DIR", help="instead: training workdirs to compare over env frames "
                                                             "(needs --out)")
    p.add_argument("--labels", nargs="+", help="legends for --evals or --runs (default: each folder's agent or name)")
    p.add_argument("--smooth", type=int, default=1, help="--runs: trailing mean over this many epochs")
    p.add_argument("--out", default=None, help="PNG to write (default RUN/curves.png)")
    args = p.parse_args(argv)
    if args.evals or args.runs:
        if args.evals and args.runs:
            p.error("pass --evals or --runs, not both")
        if not args.out:
            p.error(f"{'--evals' if args.evals else '--runs'} needs --out FILE.png")
        try:
            out = (plot_eval_curves(args.evals, args.out, args.labels) if args.evals
                   else plot_run_comparison(args.runs, args.out, args.labels, args.smooth))
        except (OSError, ValueError) as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        print(f"wrote {out}")
        return 0
    if not args.run:
        p.error("pass a training workdir, or --evals DIR ... --out FILE.png")
    path = Path(args.run) / "metrics.jsonl"
    if not path.is_file():
        print(f"error: {path}: not found; pass the --workdir of a `python -m train.run`", file=sys.stderr)
        return 2
    out = write_run_curves(args.run, args.out)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
