"""Evaluate an exploration agent on held-out scenes: map IoU, map accuracy and coverage (OccAnt's measure).

    python -m train.evaluate --agent frontier --split test --episodes 20 --steps 500 --out runs/eval_frontier
    python -m train.evaluate --agent tvenet --checkpoint runs/default --episodes 20 --out ...
    python -m train.evaluate --agent gtmap --checkpoint runs/default --episodes 20 --out ...   # a diagnostic
    python -m train.evaluate --agent random --scene my_flat.xml --episodes 2 --out runs/eval_mine

Scenes: by default scenes 0..K-1 of the split are generated deterministically (`scenes.generate`) into
<out>/scenes (cached); `--scene-dir` evaluates every .xml of a folder, `--scene` one MJCF file of your own.
Episode e runs in scene e mod K from a start drawn with key fold_in(PRNGKey(seed), e), B episodes at a time
through the vmapped env. Writes <out>/metrics.json (means and one row per episode), <out>/curve.csv (metrics
every --every steps) and <out>/episodes/*.png (first-person RGB, ground-truth layout with the trajectory,
predicted map), and prints a summary table. The defaults (small apartments, 64 px images, 9.6 m maps) run
on a laptop CPU; for learned agents the image and map sizes default to the checkpoint's config.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported

import argparse  # noqa: E402
import csv  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import jax  # noqa: E402
import numpy as np  # noqa: E402

from tvenet_jax.agents.base import MapConfig  # noqa: E402
from tvenet_jax.agents.layout import LAYOUT_METRICS, layout_labels, layout_scores  # noqa: E402
from tvenet_jax.agents.registry import AGENTS, NEEDS_CHECKPOINT, AgentUnavailableError, describe, make_agent  # noqa: E402,E501
from tvenet_jax.agents.rollout import agent_maps, make_rollout, metric_steps  # noqa: E402
from tvenet_jax.agents.tvenet import TVENetAgent  # noqa: E402
from tvenet_jax.core.config import PLANNER_FIELDS, planner_overrides  # noqa: E402
from tvenet_jax.core.modes import add_goal_rule_args, goal_rule_overrides  # noqa: E402
from tvenet_jax.core.stats import mean_ci95  # noqa: E402
from tvenet_jax.maps.ground_truth import FREE, OCCUPIED  # noqa: E402
from tvenet_jax.sim import actuation  # noqa: E402
from tvenet_jax.sim import geoms as G  # noqa: E402
from tvenet_jax.sim.batch import fit_light_slots, make_params, stack_params  # noqa: E402
from tvenet_jax.sim.env import EnvConfig, JetbotEnv  # noqa: E402
from tvenet_jax.sim.physics import PhysicsConfig  # noqa: E402
from tvenet_jax.sim.scene_loader import MAP_MARGIN_M, LoadedScene, SceneError, load_scene  # noqa: E402
from tvenet_jax.training.scene_set import map_fit_problem  # noqa: E402

METRICS = ("iou_mean", "iou_free", "iou_occ", "acc_m2", "coverage_m2", "coverage_ratio")
POSE_METRICS = ("pose_err_m", "heading_err_deg")  # the agent's pose estimate at the episode's end
DEFAULTS = {"image_size": 64, "map_size": 192, "ego_size": 64, "register_mode": MapConfig().register_mode}
DEFAULT_MAX_GEOMS = 96


# ------------------------------------------------------------------------------------------- arguments


def _parse(argv):
    p = argparse.ArgumentParser(prog="python -m train.evaluate", description=__doc__.splitlines()[0])
    p.add_argument("--agent", required=True, choices=AGENTS, help=describe())
    p.add_argument("--checkpoint", type=Path, help="training checkpoint directory (tvenet, occant)")
    p.add_argument("--split", default="test", choices=("val", "test"),
                   help="held-out split to generate (test for reported numbers, val for model selection)")
    p.add_argument("--episodes", type=int, default=4)
    p.add_argument("--steps", type=int, default=500, help="env steps per episode")
    p.add_argument("--every", type=int, default=25, help="metrics curve period (divides --steps)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--scene", type=Path, help="evaluate on this MJCF scene instead of generated ones")
    p.add_argument("--scene-dir", type=Path, help="evaluate on every .xml in this folder (also: --scenes DIR)")
    p.add_argument("--scenes", help="a folder of .xml scenes to evaluate on, or the number of generated scenes "
                                    "(default: one per episode)")
    p.add_argument("--seed", type=int, default=0, help="episode seed (start poses, noise, random agent)")
    p.add_argument("--batch", type=int, help="episodes run together (default: min(episodes, 4))")
    p.add_argument("--image-size", type=int, help=f"camera image side (default {DEFAULTS['image_size']})")
    p.add_argument("--map-size", type=int, help=f"global map side M, cells (default {DEFAULTS['map_size']}; for "
                                                 "--scene/--scenes DIR: sized to hold the largest apartment)")
    p.add_argument("--ego-size", type=int, help=f"ego map side V, cells (default {DEFAULTS['ego_size']})")
    p.add_argument("--register-mode", choices=("max", "avg"), help="map aggregation (default avg)")
    p.add_argument("--noise-scale", type=float, default=1.0, help="actuation/odometry noise (0 = none)")
    p.add_argument("--localize", choices=("on", "off"), help="map matching of the pose (core.localize; default: "
                   "the checkpoint's setting, off for the baselines)")
    p.add_argument("--decision-every", type=int, metavar="N",
                   help="steps a Global Policy goal is held (default: the checkpoint's local_steps, as trained; "
                        "TVENet agents only)")
    p.add_argument("--step-horizon", type=int, metavar="N",
                   help="hold the Local Policy's step input at N-1 past step N (default: the checkpoint's training "
                        "episode length, since its step embedding never saw later steps; 0: never, as before "
                        "2026-12-23; TVENet agents only)")
    p.add_argument("--planner", action="append", metavar="KEY=VALUE",
                   help="override a planner setting of the checkpoint (PlannerConfig: downsample, num_iters, step_m, "
                        "robot_radius, stg_timeout; repeatable; TVENet agents only). The path distances it sets "
                        "also feed the frontier teacher's cost, the frontier goal point and a 5-channel Global "
                        "Policy's path-nearness view")
    add_goal_rule_args(p, "the checkpoint's; TVENet agents only")
    p.add_argument("--min-rooms", type=int, default=1)
    p.add_argument("--max-rooms", type=int, default=2)
    p.add_argument("--min-area", type=float, default=15.0, help="generated apartment area range (m²)")
    p.add_argument("--max-area", type=float, default=35.0)
    p.add_argument("--max-geoms", type=int, help="geom capacity of generated/loaded scenes (default: 96 for "
                                                 "generated ones, the smallest that holds them for --scene/--scenes)")
    p.add_argument("--max-triangles", type=int, help="triangle capacity of the mesh geoms' table (default: the "
                                                     "smallest that holds every scene's meshes; 0 without meshes)")
    p.add_argument("--no-png", action="store_true", help="skip the per-episode figures")
    args = p.parse_args(argv)
    if args.scenes is not None:  # --scenes N (generated) or --scenes DIR (a folder of user scenes)
        try:
            args.scenes = int(args.scenes)
        except ValueError:
            if args.scene_dir is not None:
                p.error("give the scene folder once: --scenes DIR or --scene-dir DIR")
            args.scene_dir, args.scenes = Path(args.scenes), None
    return args


def final_map_argv(agent: str, args, out: Path, *extra: str) -> list[str]:
    """Arguments of an evaluation that scores only the final maps (one curve point, no figures) of `agent` on
    the episodes another tool's `args` name (checkpoint, split, episodes, steps, seed, and scenes/scene if set)."""
    argv = ["--agent", agent, "--checkpoint", str(args.checkpoint), "--split", args.split,
            "--episodes", str(args.episodes), "--steps", str(args.steps), "--every", str(args.steps),
            "--seed", str(args.seed), "--out", str(out), "--no-png", *extra]
    for name in ("scenes", "scene"):
        if getattr(args, name) is not None:
            argv += [f"--{name}", str(getattr(args, name))]
    return argv


def _fail(msg: str) -> int:
    print(f"error: {msg}", file=sys.stderr)
    return 2


def _checkpoint_defaults(checkpoint: Path | None) -> dict:
    """Image and map sizes of the training config next to a checkpoint (config.json in it or its parent)."""
    if checkpoint is None:
        return {}
    for where in (checkpoint, checkpoint.parent):
        if (where / "config.json").is_file():
            from tvenet_jax.training.config import load_json

            cfg = load_json(where / "config.json")
            return {"image_size": cfg.env.image_size, "map_size": cfg.maps.map_size,
                    "ego_size": cfg.maps.ego_size, "register_mode": cfg.maps.register_mode}
    return {}


def _settings(args) -> dict:
    ckpt = _checkpoint_defaults(args.checkpoint) if args.agent in NEEDS_CHECKPOINT else {}
    out = {}
    for name, default in DEFAULTS.items():
        given = getattr(args, name)
        out[name] = given if given is not None else ckpt.get(name, default)
    return out


def _check_args(args) -> None:
    for name in ("episodes", "steps", "every"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name} must be >= 1, got {getattr(args, name)}")
    if args.steps % args.every:
        raise ValueError(f"--every {args.every} must divide --steps {args.steps} (e.g. --every 25)")
    if args.batch is not None and args.batch < 1:
        raise ValueError(f"--batch must be >= 1, got {args.batch}")
    if args.scenes is not None and args.scenes < 1:
        raise ValueError(f"--scenes must be >= 1, got {args.scenes}")
    if args.scene is not None and args.scene_dir is not None:
        raise ValueError("give either --scene or --scene-dir, not both")
    if not args.noise_scale >= 0 or args.noise_scale == float("inf"):
        raise ValueError(f"--noise-scale must be a finite number >= 0, got {args.noise_scale}")
    for name in ("min_area", "max_area"):
        if not 0 < getattr(args, name) < float("inf"):
            raise ValueError(f"--{name.replace('_', '-')} must be a finite area > 0 (m2), got {getattr(args, name)}")
    _check_writable(args.out)


def _check_writable(out: Path) -> None:
    """The output folder, checked before any episode runs (results are written at the end)."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out}: is a file, not a folder; choose another --out")
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / ".write_probe").write_text("")
        (out / ".write_probe").unlink()
    except OSError as e:
        raise ValueError(f"--out {out}: cannot write there ({e.strerror or e}); choose a writable --out") from None


# ---------------------------------------------------------------------------------------------- scenes


def scene_paths(args) -> list[Path]:
    """The scene files to evaluate on (generating the split's scenes into <out>/scenes if needed)."""
    if args.scene is not None:
        return [args.scene]
    if args.scene_dir is not None:
        from tvenet_jax.training.scene_set import scene_files

        paths = scene_files(args.scene_dir)  # not the <mujocoinclude> files next to them
        if not paths:
            raise SceneError(f"{args.scene_dir}: no .xml scenes in this folder (write some: scenes.generate)")
        return paths
    from tvenet_jax.training.config import SceneSetConfig
    from tvenet_jax.training.scene_set import ensure_scenes

    cfg = SceneSetConfig(min_rooms=args.min_rooms, max_rooms=args.max_rooms, min_area=args.min_area,
                         max_area=args.max_area)
    count = args.scenes or args.episodes
    return ensure_scenes(cfg, args.split, count, args.out / "scenes", args.max_geoms or DEFAULT_MAX_GEOMS)


def _load(path: Path, capacity: int, triangles: int | None = None) -> LoadedScene:
    try:
        return load_scene(path, capacity=capacity, triangles=triangles)
    except SceneError as e:
        if "max_geoms" in str(e):
            raise SceneError(f"{e} (here: pass a larger --max-geoms)") from e
        raise


def _round_up(n: int, k: int) -> int:
    return max(k, -(-n // k) * k)


def _type_counts(scene: LoadedScene, collidable: bool) -> dict[int, int]:
    g = scene.geoms
    mask = np.asarray(g.valid).astype(bool)
    if collidable:
        mask &= np.asarray(g.collide).astype(bool)
    types = np.asarray(g.type)[mask]
    counts = {t: int(np.sum(types == t)) for t in (G.BOX, G.CYLINDER, G.SPHERE, G.ELLIPSOID)}
    if not collidable:  # ellipsoids share the sphere slots of the table
        counts[G.SPHERE] += counts.pop(G.ELLIPSOID)
    return counts


def _capacity(scenes: list[LoadedScene], upper: int) -> int:
    """Smallest multiple of 16 (at most `upper`) whose typed slot ranges hold every scene's geoms."""
    need = [_type_counts(s, collidable=False) for s in scenes]
    for cap in range(_round_up(max(s.num_geoms for s in scenes), 16), upper, 16):
        ranges = G.type_ranges(cap)
        if all(n[t] <= ranges[t][1] - ranges[t][0] for n in need for t in n):
            return cap
    return upper


def env_config(
    scenes: list[LoadedScene], image_size: int, max_geoms: int, max_triangles: int | None = None
) -> EnvConfig:
    """The smallest env that holds every scene (loaded with capacity `max_geoms`): geom capacity and physics
    slots rounded up, so similar scene sets share compiled programs; the triangle capacity `max_triangles`, or
    (None) the largest the scenes were loaded with. Mesh geoms collide as boxes or cylinders
    (`LoadedScene.mesh_colliders`)."""
    counts = [_type_counts(s, collidable=True) for s in scenes]
    for c, s in zip(counts, scenes, strict=True):
        for gtype, *_ in s.mesh_colliders:
            c[gtype] += 1
    slots = {t: max(c[t] for c in counts) for t in (G.BOX, G.CYLINDER, G.SPHERE, G.ELLIPSOID)}
    physics = PhysicsConfig(box_slots=_round_up(slots[G.BOX], 8),
                            cylinder_slots=_round_up(slots[G.CYLINDER], 8),
                            sphere_slots=_round_up(slots[G.SPHERE], 4),
                            ellipsoid_slots=-(-slots[G.ELLIPSOID] // 4) * 4)
    tris = max(s.geoms.triangle_capacity for s in scenes) if max_triangles is None else max_triangles
    return EnvConfig(image_size=image_size, max_geoms=_capacity(scenes, max_geoms), physics=physics,
                     max_triangles=tris)


def derived_map_size(scenes: list[LoadedScene], res: float, at_least: int) -> int:
    """Map side for user scenes: the smallest multiple of 16 cells that holds every apartment with MAP_MARGIN_M of
    room (`LoadedScene.map_cells`), and not below `at_least`."""
    return max([at_least] + [s.map_cells(res, MAP_MARGIN_M) for s in scenes])


def check_map_fits(scenes: list[LoadedScene], map_cfg: MapConfig) -> None:
    problem = map_fit_problem(scenes, map_cfg.map_size, map_cfg.res, 16, what="--map-size",
                              fix="pass --map-size {n} or more")
    if problem:
        raise ValueError(problem)
    if map_cfg.ego.window > map_cfg.map_size:
        raise ValueError(f"--map-size {map_cfg.map_size} is too small for --ego-size {map_cfg.ego_size}; "
                         f"use at least {map_cfg.ego.window}")


# --------------------------------------------------------------------------------------------- figures

_PALETTE = {0: (150, 150, 150), FREE: (245, 245, 245), OCCUPIED: (45, 45, 45)}  # BGR
PANEL = 256


def _label_image(labels: np.ndarray) -> np.ndarray:
    img = np.empty(labels.shape + (3,), np.uint8)
    for k, c in _PALETTE.items():
        img[labels == k] = c
    return img


def predicted_labels(global_map: np.ndarray) -> np.ndarray:
    """uint8[M, M] labels of a predicted map (0.5 thresholds, like the metrics)."""
    explored = global_map[..., 1] > 0.5
    occ = explored & (global_map[..., 0] > 0.5)
    return np.where(occ, OCCUPIED, np.where(explored, FREE, 0)).astype(np.uint8)


def _crop_box(scene: LoadedScene, map_cfg: MapConfig) -> tuple[int, int, int]:
    """(i0, j0, size) of a square map window around the apartment (map frame centred on it)."""
    x0, y0, x1, y1 = scene.bounds
    half = 0.5 * max(x1 - x0, y1 - y0) + 0.3
    m = map_cfg.map_size
    size = min(m, int(math.ceil(2 * half / map_cfg.res)))
    i0 = j0 = (m - size) // 2
    return i0, j0, size


def _panel(labels: np.ndarray, box, traj_cells=None) -> np.ndarray:
    """North-up BGR panel of a label map window; traj_cells float[T, 2] continuous (i, j) map cells."""
    i0, j0, size = box
    img = _label_image(labels[i0:i0 + size, j0:j0 + size])[::-1]
    img = np.ascontiguousarray(cv2.resize(img, (PANEL, PANEL), interpolation=cv2.INTER_NEAREST))
    if traj_cells is not None and len(traj_cells):
        scale = PANEL / size
        px = np.stack([(traj_cells[:, 1] - j0 + 0.5) * scale,
                       PANEL - (traj_cells[:, 0] - i0 + 0.5) * scale], -1)
        px = np.round(px).astype(np.int32)
        cv2.polylines(img, [px.reshape(-1, 1, 2)], False, (40, 40, 220), 2, cv2.LINE_AA)
        cv2.circle(img, (int(px[0, 0]), int(px[0, 1])), 5, (40, 170, 40), -1)
        cv2.circle(img, (int(px[-1, 0]), int(px[-1, 1])), 5, (200, 90, 30), -1)
    return img


def episode_figure(row: dict, first_rgb, last_rgb, labels, pred_map, traj_world, center, scene: LoadedScene,
                   map_cfg: MapConfig) -> np.ndarray:
    """Fig. 10-style BGR image: first and last RGB views, ground-truth layout with the true trajectory
    (green start, blue end), and the predicted map."""
    box = _crop_box(scene, map_cfg)
    xy = np.asarray(traj_world)[:, :2] - np.asarray(center)
    ox, oy = map_cfg.mapg.origin
    cells = np.stack([(xy[:, 1] - oy) / map_cfg.res - 0.5, (xy[:, 0] - ox) / map_cfg.res - 0.5], -1)
    half = PANEL // 2
    views = [cv2.resize(np.asarray(v)[..., ::-1], (half, half), interpolation=cv2.INTER_NEAREST)
             for v in (first_rgb, last_rgb)]
    gt = _panel(np.asarray(labels), box, cells)
    pred = _panel(predicted_labels(np.asarray(pred_map)), box)
    body = np.concatenate([np.concatenate(views, 0), gt, pred], 1)
    head = np.full((28, body.shape[1], 3), 255, np.uint8)
    text = (f"{row['agent']} | {row['scene']} | IoU {100 * row['iou_mean']:.1f}% | "
            f"coverage {row['coverage_m2']:.1f} m2 | acc {row['acc_m2']:.1f} m2")
    cv2.putText(head, text, (6, 19), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    foot = np.full((20, body.shape[1], 3), 255, np.uint8)
    for x, label in ((4, "first / last view"), (half + 4, "ground truth + trajectory"),
                     (half + PANEL + 4, "predicted map")):
        cv2.putText(foot, label, (x, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (60, 60, 60), 1, cv2.LINE_AA)
    return np.concatenate([head, body, foot], 0)


# --------------------------------------------------------------------------------------------- running


@dataclasses.dataclass
class EpisodeOut:
    """Host-side results of one episode: final metrics, curve float[R, len(METRICS)], and figure inputs."""

    row: dict
    curve: np.ndarray
    first_rgb: np.ndarray
    last_rgb: np.ndarray
    labels: np.ndarray
    pred_map: np.ndarray
    trajectory: np.ndarray
    center: np.ndarray


def pose_errors(estimate, true_pose, center) -> dict:
    """POSE_METRICS at an episode's end: the agent's pose estimate float[3] (map frame) against the true pose of
    the last observation it registered, float[3] (world frame; the map frame is centred on `center`)."""
    d = np.asarray(estimate, np.float64) - np.asarray(true_pose, np.float64)
    d[:2] += np.asarray(center, np.float64)
    yaw = (d[2] + np.pi) % (2 * np.pi) - np.pi
    return {"pose_err_m": float(np.hypot(d[0], d[1])), "heading_err_deg": float(abs(np.degrees(yaw)))}


def evaluate(env: JetbotEnv, agent, map_cfg: MapConfig, scenes: list[LoadedScene], params: list,
             episodes: int, steps: int, every: int, seed: int, batch: int) -> tuple[list[EpisodeOut], dict]:
    """Run `episodes` episodes (episode e in scene e mod len(scenes), key fold_in(PRNGKey(seed), e)), `batch`
    at a time (the last batch is padded by repeating its last episode). Returns per-episode results and
    timings {compile_s, run_s}."""
    rollout = make_rollout(env, agent, map_cfg, steps, every)
    t0 = time.perf_counter()
    layouts = layout_labels(env, map_cfg, params)
    print(f"environment layouts of {len(scenes)} scenes in {time.perf_counter() - t0:.1f} s", flush=True)
    base_key = jax.random.PRNGKey(seed)
    order = list(range(episodes))
    chunks = [order[i:i + batch] for i in range(0, episodes, batch)]
    outs, compiled, timing = [], None, {"compile_s": 0.0, "run_s": 0.0}
    for n, chunk in enumerate(chunks):
        ids = chunk + [chunk[-1]] * (batch - len(chunk))
        p = stack_params([params[e % len(scenes)] for e in ids])
        keys = jax.numpy.stack([jax.random.fold_in(base_key, e) for e in ids])
        if compiled is None:
            t0 = time.perf_counter()
            compiled = rollout.compile(p, keys)
            timing["compile_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = jax.device_get(compiled(p, keys))
        dt = time.perf_counter() - t0
        timing["run_s"] += dt
        print(f"batch {n + 1}/{len(chunks)}: episodes {chunk[0]}-{chunk[-1]} in {dt:.1f} s", flush=True)
        maps = agent_maps(res.agent_state)
        for b, e in enumerate(chunk):
            scene = scenes[e % len(scenes)]
            final = {k: float(np.asarray(getattr(res.metrics, k))[-1, b]) for k in METRICS}
            pred_map = np.asarray(maps.global_map[b])
            final.update(layout_scores(pred_map, layouts[e % len(scenes)], map_cfg.res))
            row = {"episode": e, "scene": scene.name, "scene_path": str(scene.path), "agent": agent.name,
                   "start_pose": [round(float(v), 4) for v in res.trajectory[0, b]], **final,
                   **pose_errors(np.asarray(maps.pose[b]), res.trajectory[-1, b], np.asarray(p.center[b])),
                   "collisions": int(np.sum(res.collided[:, b])),
                   "forward_steps": int(np.sum(res.actions[:, b] == 0))}
            curve = np.stack([np.asarray(getattr(res.metrics, k))[:, b] for k in METRICS], -1)
            outs.append(EpisodeOut(row=row, curve=curve, first_rgb=res.first_rgb[b], last_rgb=res.last_rgb[b],
                                   labels=res.labels[b], pred_map=pred_map,
                                   trajectory=np.concatenate([res.trajectory[:, b], res.final_pose[b][None]]),
                                   center=np.asarray(p.center[b])))
    return outs, timing


# --------------------------------------------------------------------------------------------- outputs


def summarize(outs: list[EpisodeOut]) -> tuple[dict, dict, dict]:
    """Per-metric mean, standard deviation and 95 % confidence half-width (t interval) over episodes."""
    keys = METRICS + LAYOUT_METRICS + POSE_METRICS + ("collisions",)
    table = np.array([[o.row[k] for k in keys] for o in outs], np.float64)
    mean = {k: float(v) for k, v in zip(keys, table.mean(0), strict=True)}
    std = {k: float(v) for k, v in zip(keys, table.std(0), strict=True)}
    ci95 = {k: mean_ci95(table[:, i])[1] for i, k in enumerate(keys)}
    return mean, std, ci95


def write_outputs(out_dir: Path, outs: list[EpisodeOut], info: dict, steps: int, every: int) -> dict:
    out_dir.mkdir(parents=True, exist_ok=True)
    mean, std, ci95 = summarize(outs)
    report = {**info, "mean": mean, "std": std, "ci95": ci95, "per_episode": [o.row for o in outs]}
    (out_dir / "metrics.json").write_text(json.dumps(report, indent=2))
    curve = np.mean([o.curve for o in outs], axis=0)
    with open(out_dir / "curve.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(("step",) + METRICS)
        for step, vals in zip(metric_steps(steps, every), curve, strict=True):
            w.writerow([int(step)] + [f"{v:.6g}" for v in vals])
    return report


def print_summary(report: dict) -> None:
    cols = ("IoU %", "free %", "occ %", "acc m2", "cov m2", "cov %", "coll")
    st = report["settings"]
    print(f"\nagent {report['agent']} | {report['scene_source']} | {len(report['per_episode'])} episodes x "
          f"{report['steps']} steps | image {st['image_size']} | map {st['map_size']} | ego {st['ego_size']}"
          f" | noise {st['noise_scale']}")
    print(f"{'episode':>7}  {'scene':<16}" + "".join(f"{c:>8}" for c in cols))

    def fmt(r):
        vals = (100 * r["iou_mean"], 100 * r["iou_free"], 100 * r["iou_occ"], r["acc_m2"], r["coverage_m2"],
                100 * r["coverage_ratio"], r["collisions"])
        return "".join(f"{v:8.1f}" for v in vals)

    for r in report["per_episode"]:
        print(f"{r['episode']:>7}  {r['scene']:<16}" + fmt(r))
    print(f"{'mean':>7}  {'':<16}" + fmt(report["mean"]))
    print(f"{'+-95%':>7}  {'':<16}" + fmt(report["ci95"]))
    m, c = report["mean"], report["ci95"]
    print("IoU against OccAnt's environment layout (the surfaces visible from the floor): "
          + ", ".join(f"{name} {100 * m[k]:.1f} +- {100 * c[k]:.1f} %" for name, k in
                      zip(("mean", "free", "occ"), LAYOUT_METRICS, strict=True)))
    print(f"final pose error {m['pose_err_m']:.3f} +- {c['pose_err_m']:.3f} m, heading "
          f"{m['heading_err_deg']:.1f} +- {c['heading_err_deg']:.1f} deg")
    t = report["runtime"]
    print(f"compile {t['compile_s']:.1f} s, run {t['run_s']:.1f} s ({t['env_steps_per_s']:.1f} env steps/s), "
          f"total {t['total_s']:.1f} s\n")


# ------------------------------------------------------------------------------------------------ main


@dataclasses.dataclass
class Setup:
    """What an evaluation runs on, built from the parsed arguments (`prepare`)."""

    settings: dict
    env_cfg: EnvConfig
    env: JetbotEnv
    map_cfg: MapConfig
    scenes: list
    params: list
    agent: object


def prepare(args) -> Setup:
    """Scenes, env, map layout and agent of parsed arguments. Raises SceneError, ValueError or
    AgentUnavailableError with a message naming the argument to fix."""
    _check_args(args)
    settings = _settings(args)
    paths = scene_paths(args)
    user_scenes = args.scene is not None or args.scene_dir is not None
    if args.max_geoms is None and user_scenes:  # sized from the scenes
        probe = [_load(p, None, args.max_triangles) for p in paths]
        upper = max(s.geoms.capacity for s in probe)
    else:
        upper = args.max_geoms or DEFAULT_MAX_GEOMS
        probe = [_load(p, upper, args.max_triangles) for p in paths]
    env_cfg = env_config(probe, settings["image_size"], upper, args.max_triangles)
    scenes = [load_scene(p, capacity=env_cfg.max_geoms, robot=env_cfg.robot, triangles=env_cfg.max_triangles)
              for p in paths]
    if user_scenes and args.map_size is None and "map_size" not in _checkpoint_defaults(
            args.checkpoint if args.agent in NEEDS_CHECKPOINT else None):  # sized from the scenes
        settings["map_size"] = derived_map_size(scenes, MapConfig().res, DEFAULTS["map_size"])
    map_cfg = MapConfig(map_size=settings["map_size"], ego_size=settings["ego_size"],
                        register_mode=settings["register_mode"])
    check_map_fits(scenes, map_cfg)
    env = JetbotEnv(env_cfg)
    noise = actuation.locobot_noise(args.noise_scale)
    params = fit_light_slots([make_params(s, env_cfg, noise=noise, seed=i) for i, s in enumerate(scenes)])
    localize = None if args.localize is None else args.localize == "on"
    agent = make_agent(args.agent, env, map_cfg, args.checkpoint, localize=localize,
                       decision_every=args.decision_every, horizon=args.step_horizon,
                       planner=planner_overrides(args.planner), **goal_rule_overrides(args))
    return Setup(settings, env_cfg, env, map_cfg, scenes, params, agent)


def main(argv: list[str] | None = None) -> int:
    t_start = time.perf_counter()
    args = _parse(argv)
    try:
        setup = prepare(args)
    except (SceneError, ValueError, AgentUnavailableError) as e:
        return _fail(str(e))
    settings, env_cfg, env, map_cfg = setup.settings, setup.env_cfg, setup.env, setup.map_cfg
    scenes, params, agent = setup.scenes, setup.params, setup.agent

    batch = args.batch or min(args.episodes, 4)
    outs, timing = evaluate(env, agent, map_cfg, scenes, params, args.episodes, args.steps, args.every,
                            args.seed, batch)
    if not args.no_png:
        fig_dir = args.out / "episodes"
        fig_dir.mkdir(parents=True, exist_ok=True)
        for o in outs:
            scene = scenes[o.row["episode"] % len(scenes)]
            img = episode_figure(o.row, o.first_rgb, o.last_rgb, o.labels, o.pred_map, o.trajectory, o.center,
                                 scene, map_cfg)
            cv2.imwrite(str(fig_dir / f"ep{o.row['episode']:03d}_{scene.name}.png"), img)
    source = (f"scene {args.scene}" if args.scene else f"scenes in {args.scene_dir}" if args.scene_dir
              else f"split {args.split} ({args.min_rooms}-{args.max_rooms} rooms, {args.min_area:g}-"
                   f"{args.max_area:g} m2)")
    run_s = max(timing["run_s"], 1e-9)
    info = {
        "agent": args.agent, "checkpoint": str(args.checkpoint) if args.checkpoint else None,
        "split": None if (args.scene or args.scene_dir) else args.split, "scene_source": source,
        "scenes": [s.name for s in scenes], "episodes": args.episodes, "steps": args.steps,
        "every": args.every, "seed": args.seed, "batch": batch,
        "settings": {**settings, "noise_scale": args.noise_scale, "localize": args.localize or "default",
                     "decision_every": getattr(getattr(agent, "cfg", None), "local_steps", None),
                     "step_horizon": getattr(getattr(agent, "cfg", None), "horizon", None),
                     "goal_point": getattr(getattr(agent, "cfg", None), "goal_point", None),
                     "goal_until": getattr(getattr(agent, "cfg", None), "goal_until", None),
                     "planner": {k: getattr(agent.cfg, f) for k, f in PLANNER_FIELDS.items()}
                     if isinstance(agent, TVENetAgent) else None,
                     "max_geoms": env_cfg.max_geoms, "max_triangles": env_cfg.max_triangles,
                     "physics_slots": [env_cfg.physics.box_slots, env_cfg.physics.cylinder_slots,
                                       env_cfg.physics.sphere_slots]},
        "runtime": {**timing, "env_steps_per_s": args.episodes * args.steps / run_s,
                    "total_s": time.perf_counter() - t_start, "device": str(jax.devices()[0])},
        "iou_units": "fraction in [0, 1]",
    }
    report = write_outputs(args.out, outs, info, args.steps, args.every)
    print_summary(report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
