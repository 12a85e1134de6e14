"""End-of-training report: the trained agent, its diagnostics and the frontier baseline on held-out test scenes
(mean +- 95 % CI, per-episode rows), the mapper alone on held-out views, and an episode video (RGB | ego map |
global map with trajectory) with a top-down PNG."""

from __future__ import annotations

import functools
import time

import cv2
import jax
import jax.numpy as jnp
import numpy as np

from tvenet_jax.agents.base import gt_ego_map
from tvenet_jax.agents.layout import LAYOUT_METRICS, layout_labels, layout_scores
from tvenet_jax.agents.registry import frontier_on_gt_depth, learned_family
from tvenet_jax.agents.rollout import EnvKey, agent_maps, make_rollout
from tvenet_jax.agents.tvenet import TVENetAgent
from tvenet_jax.core.stats import mean_ci95, paired_diff_ci95
from tvenet_jax.maps.metrics import classify, iou
from tvenet_jax.sim.batch import stack_params
from tvenet_jax.training.checkpoint import write_json
from tvenet_jax.training.config import EVAL_EVERY

EVERY = EVAL_EVERY
METRICS = ("iou_mean", "iou_free", "iou_occ", "acc_m2", "coverage_m2")


def _cycled(params_list, n: int):
    """Stacked env params of n envs cycling through the given scenes."""
    return jax.tree_util.tree_map(jnp.asarray, stack_params([params_list[i % len(params_list)] for i in range(n)]))


def _rows(metrics) -> dict[str, list[float]]:
    """Per-episode final values of each metric."""
    return {k: np.asarray(getattr(metrics, k))[-1].astype(float).tolist() for k in METRICS}


def _layout_rows(global_maps, layouts: list, res: float) -> dict[str, list[float]]:
    """Per-episode IoU of the final maps float[n, M, M, 2] against the layouts of the scenes they cycle through."""
    scores = [layout_scores(m, layouts[i % len(layouts)], res) for i, m in enumerate(np.asarray(global_maps))]
    return {k: [sc[k] for sc in scores] for k in LAYOUT_METRICS}


def _inputs(session):
    """The held-out episodes of the table (cached on the session): (eval scene params list, stacked params [n],
    keys [n])."""
    if getattr(session, "_report_inputs", None) is None:
        cfg = session.cfg
        _, eval_params = session._scene_params(cfg.eval.split, cfg.eval.scenes, randomize=False)
        params = _cycled(eval_params, cfg.eval.episodes)
        keys = jax.random.split(jax.random.PRNGKey(10_000 + cfg.seed), cfg.eval.episodes)
        session._report_inputs = (eval_params, params, keys)
    return session._report_inputs


REPORTED = ("gtmap", "randomgoal", "randomgoal-any", "untrained", "frontier-learned", "frontier (GT depth)")


def report_agents(session, trained) -> dict:
    """The table's agents by name for trained variables `trained`: the trained agent, its diagnostics (ground-truth
    maps, random global policy over frontier cells and over every cell, untrained, frontier on its map) and the
    frontier baseline on ground-truth depth. They run in two compiled programs: one for the five TVENet agents, one
    for the two frontier agents."""
    cfg = session.cfg
    agent_cfg, nets = session.trainer.agent_cfg, session.trainer.nets  # the ones the training program used
    main = TVENetAgent(agent_cfg, nets, trained, name="tvenet (trained)")
    agents = learned_family(main, session.untrained_variables, cfg.maps, cfg.env.robot.cam_forward, cfg.env.far)
    agents["frontier (GT depth)"] = frontier_on_gt_depth(agents)  # FrontierAgent on depth, in the same program
    # The other diagnostics (greedy and teacher variants) are `train.evaluate`'s: a minute a row here.
    return {name: agent for name, agent in agents.items() if name in (main.name, *REPORTED)}


def evaluate_and_report(session) -> dict:
    """Every agent of the table on the same held-out episodes (same scenes, starts and noise): the trained
    agent, its diagnostics (ground-truth maps, random global policies, frontier on its map, fully untrained) and
    the frontier baseline on ground-truth depth. Prints mean +- 95 % CI and writes eval.json with per-episode rows."""
    cfg = session.cfg
    t0 = time.time()
    split, n, steps = cfg.eval.split, cfg.eval.episodes, cfg.eval.steps
    eval_params, params, keys = _inputs(session)
    trained = jax.tree_util.tree_map(np.asarray, session.runner.variables)
    agents = report_agents(session, trained)
    rows, curves, video = {}, {}, None
    frames = video_frames(cfg) if cfg.video else 0
    layouts = layout_labels(session.env, cfg.maps, eval_params)
    for name, agent in agents.items():
        # The TVENet agents record video frames (one program for all five); the trained one's first episode is
        # the episode video.
        run = make_rollout(session.env, agent, cfg.maps, steps, every=EVERY,
                           frames=frames if isinstance(agent, TVENetAgent) else 0)
        out = run(params, keys)
        rows[name] = {**_rows(out.metrics),
                      **_layout_rows(agent_maps(out.agent_state).global_map, layouts, cfg.maps.res)}
        curves[name] = np.asarray(out.metrics.iou_mean).mean(axis=1).tolist()
        if name == "tvenet (trained)" and out.frames is not None:
            video = jax.tree_util.tree_map(lambda x: np.asarray(x[:, 0]), out.frames)
        del out
    table = {name: {k: mean_ci95(v) for k, v in r.items()} for name, r in rows.items()}
    gain = paired_diff_ci95(rows["tvenet (trained)"]["iou_mean"], rows["untrained"]["iou_mean"])
    mapper_scores = ego_map_scores(
        session, eval_params, {"trained": trained["mapper"], "untrained": session.untrained_variables["mapper"]}
    )
    write_json(
        session.workdir / "eval.json",
        {
            "split": split,
            "scenes": cfg.eval.scenes,
            "episodes": n,
            "steps": steps,
            "results": {name: {k: {"mean": m, "ci95": c} for k, (m, c) in t.items()} for name, t in table.items()},
            "per_episode": rows,
            "curve_iou_mean": curves,
            "curve_steps": list(range(EVERY, steps + 1, EVERY)),
            "trained_minus_untrained_iou": {"mean": gain[0], "ci95": gain[1]},
            "mapper_frames": mapper_scores,
        },
    )
    print(
        f"\nEvaluation on {n} held-out {split} episodes ({cfg.eval.scenes} apartments) x {steps} steps "
        f"({time.time() - t0:.0f} s); mean +- 95 % CI over episodes:"
    )
    cols = METRICS + ("layout_iou_mean",)
    print(f"{'agent':22s} " + " ".join(f"{k:>15s}" for k in cols))
    for name, t in table.items():
        print(f"{name:22s} " + " ".join(f"{m:7.3f} +-{c:5.3f}" for m, c in (t[k] for k in cols)))
    print("(iou_*: against every obstacle footprint; layout_iou_mean: against OccAnt's environment layout, the "
          "surfaces visible from the floor)")
    print(f"trained - untrained mean IoU (paired, same episodes): {gain[0]:+.3f} +- {gain[1]:.3f}")
    print(
        f"mapper alone on {FRAMES} held-out {split} views (egocentric IoU vs the smoothed depth ground truth, "
        "cells it knows):"
    )
    for name, r in mapper_scores.items():
        print(f"  {name + ' mapper':18s} free {r['ego_iou_free']:.3f}  occupied {r['ego_iou_occ']:.3f}")
    if video is not None:
        path = write_episode_video(cfg, video, session.workdir / "episode.mp4")
        print(f"episode video (test episode 0 of the trained agent): {path}")
    elif cfg.video:
        print(f"no episode video: {n} episodes x {steps} steps of frames exceed {VIDEO_BYTES >> 20} MB")
    return table


VIDEO_FRAMES = 50  # per episode (every other step of the default's 100)
VIDEO_BYTES = 256 << 20  # frames of all recorded episodes of one rollout


def video_frames(cfg) -> int:
    """How many frames the report's TVENet rollouts record per episode: VIDEO_FRAMES, fewer where the frames of
    all its episodes would exceed VIDEO_BYTES (0: too many even at one frame; then no video)."""
    s, v, m = cfg.env.image_size, cfg.maps.ego_size, cfg.maps.map_size
    per_frame = cfg.eval.episodes * (3 * s * s + v * v + m * m + 12)
    return int(min(VIDEO_FRAMES, cfg.eval.steps, VIDEO_BYTES // per_frame))


FRAMES = 64


def _mapper_views(session, eval_params, frames: int = FRAMES):
    """(rgb float32[F, S, S, 3], gt float32[F, V, V, 2]) of `frames` random views of the held-out scenes."""
    cfg = session.cfg
    params = _cycled(eval_params, frames)
    keys = jax.random.split(jax.random.PRNGKey(20_000 + cfg.seed), frames)
    return _views_fn(EnvKey(session.env), cfg.maps, cfg.env.robot.cam_forward, cfg.env.far)(params, keys)


@functools.cache
def _views_fn(env_key, map_cfg, cam_forward: float, far: float):
    def views(params, keys):
        states = jax.vmap(env_key.env.reset)(params, keys)
        gt = jax.vmap(lambda s: gt_ego_map(map_cfg, s, cam_forward, far, smooth=True))(states)
        return states.obs.rgb.astype(jnp.float32) / 255.0, gt

    return jax.jit(views)


@functools.cache
def _score_fn(mapper):
    def score(variables, rgb, gt):
        gt_free, gt_occ = classify(gt)
        known = gt_free | gt_occ
        free, occ = classify(mapper.apply(variables, rgb).probs)
        return {"ego_iou_free": iou(jnp, free & known, gt_free), "ego_iou_occ": iou(jnp, occ & known, gt_occ)}

    return jax.jit(score)


def ego_map_scores(session, eval_params, mappers: dict, frames: int = FRAMES) -> dict[str, dict[str, float]]:
    """Pooled egocentric-map IoU (free, occupied) of each mapper's prediction vs the smoothed depth ground truth
    (the mapper's training target) on the same `frames` views (random spawns and headings in held-out scenes),
    over the cells the ground truth knows, as the allocentric IoU leaves unknown cells out: the mapper alone,
    no policy involved."""
    rgb, gt = _mapper_views(session, eval_params, frames)
    score = _score_fn(session.trainer.nets.mapper)
    return {name: {k: float(x) for k, x in score(mv, rgb, gt).items()} for name, mv in mappers.items()}


def write_episode_video(cfg, frames, path):
    """RGB | ego map | global map with the trajectory so far, one picture per recorded frame (`rollout.Frames` of
    one episode, leaves [F, ...]), as an mp4 and its last picture as a PNG."""
    from tvenet_jax.render.video import ego_to_rgb, map_to_rgb, write_video

    size = 256
    pictures = []
    for f in range(frames.rgb.shape[0]):
        rgb = cv2.resize(frames.rgb[f], (size, size), interpolation=cv2.INTER_NEAREST)
        ego = cv2.resize(ego_to_rgb(frames.ego[f]), (size, size), interpolation=cv2.INTER_NEAREST)
        gmap = map_to_rgb(frames.global_map[f], trajectory=_cells(cfg, frames.pose[: f + 1, :2]))
        gmap = cv2.resize(gmap, (size, size), interpolation=cv2.INTER_NEAREST)
        pictures.append(np.concatenate([rgb, ego, gmap], axis=1))
    out = write_video(np.stack(pictures), path, fps=10)
    cv2.imwrite(str(path.with_suffix(".png")), pictures[-1][..., ::-1])
    return out


def _cells(cfg, traj):
    mapg = cfg.maps.mapg
    xy = np.asarray(traj)
    return np.stack([(xy[:, 1] - mapg.origin[1]) / mapg.res, (xy[:, 0] - mapg.origin[0]) / mapg.res], -1)
