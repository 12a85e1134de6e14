"""End-of-training report: the trained agent, its diagnostics and the frontier baseline on held-out test scenes
(mean +- 95 % CI, per-episode rows), the mapper alone on held-out views, and an episode video (RGB | ego map |
global map with trajectory) with a top-down PNG."""

from __future__ import annotations

import time

import cv2
import jax
import jax.numpy as jnp
import numpy as np

from tvenet_jax.agents.base import gt_ego_map
from tvenet_jax.agents.frontier import FrontierAgent
from tvenet_jax.agents.registry import learned_family
from tvenet_jax.agents.rollout import make_rollout
from tvenet_jax.agents.tvenet import TVENetAgent, decide_goals, init_state, perceive, plan_and_act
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


def evaluate_and_report(session) -> dict:
    """Every agent of the table on the same held-out episodes (same scenes, starts and noise): the trained
    agent, its diagnostics (ground-truth maps, random global policy, frontier on its map, fully untrained) and
    the frontier baseline on ground-truth depth. Prints mean +- 95 % CI and writes eval.json with per-episode rows."""
    cfg = session.cfg
    t0 = time.time()
    split, n, steps = cfg.eval.split, cfg.eval.episodes, cfg.eval.steps
    _, eval_params = session._scene_params(split, cfg.eval.scenes, randomize=False)
    params = _cycled(eval_params, n)
    keys = jax.random.split(jax.random.PRNGKey(10_000 + cfg.seed), n)
    agent_cfg, nets = session.trainer.agent_cfg, session.trainer.nets  # the ones the training program used
    trained = jax.tree_util.tree_map(np.asarray, session.runner.variables)
    main = TVENetAgent(agent_cfg, nets, trained, name="tvenet (trained)")
    agents = learned_family(main, session.untrained_variables, cfg.maps, cfg.env.robot.cam_forward, cfg.env.far)
    agents["frontier (GT depth)"] = FrontierAgent(cfg.maps, cfg.env.robot.cam_forward, cfg.env.far)
    rows, curves = {}, {}
    for name, agent in agents.items():
        run = make_rollout(session.env, agent, cfg.maps, steps, every=EVERY)
        out = run(params, keys)
        rows[name] = _rows(out.metrics)
        curves[name] = np.asarray(out.metrics.iou_mean).mean(axis=1).tolist()
    table = {name: {k: mean_ci95(v) for k, v in r.items()} for name, r in rows.items()}
    gain = paired_diff_ci95(rows["tvenet (trained)"]["iou_mean"], rows["untrained"]["iou_mean"])
    frames = ego_map_scores(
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
            "mapper_frames": frames,
        },
    )
    print(
        f"\nEvaluation on {n} held-out {split} episodes ({cfg.eval.scenes} apartments) x {steps} steps "
        f"({time.time() - t0:.0f} s); mean +- 95 % CI over episodes:"
    )
    print(f"{'agent':22s} " + " ".join(f"{k:>15s}" for k in METRICS))
    for name, t in table.items():
        print(f"{name:22s} " + " ".join(f"{m:7.3f} +-{c:5.3f}" for m, c in (t[k] for k in METRICS)))
    print(f"trained - untrained mean IoU (paired, same episodes): {gain[0]:+.3f} +- {gain[1]:.3f}")
    print(
        f"mapper alone on {FRAMES} held-out {split} views (egocentric IoU vs the smoothed depth ground truth, "
        "cells it knows):"
    )
    for name, r in frames.items():
        print(f"  {name + ' mapper':18s} free {r['ego_iou_free']:.3f}  occupied {r['ego_iou_occ']:.3f}")
    if cfg.video:
        path = write_episode_video(session, eval_params[0], trained, session.workdir / "episode.mp4")
        print(f"episode video: {path}")
    return table


FRAMES = 64


def ego_map_scores(session, eval_params, mappers: dict, frames: int = FRAMES) -> dict[str, dict[str, float]]:
    """Pooled egocentric-map IoU (free, occupied) of each mapper's prediction vs the smoothed depth ground truth
    (the mapper's training target) on the same `frames` views (random spawns and headings in held-out scenes),
    over the cells the ground truth knows, as the allocentric IoU leaves unknown cells out: the mapper alone,
    no policy involved."""
    cfg, env, nets = session.cfg, session.env, session.trainer.nets
    params = _cycled(eval_params, frames)
    states = jax.jit(jax.vmap(env.reset))(params, jax.random.split(jax.random.PRNGKey(20_000 + cfg.seed), frames))
    gt = jax.vmap(lambda s: gt_ego_map(cfg.maps, s, cfg.env.robot.cam_forward, cfg.env.far, smooth=True))(states)
    rgb = states.obs.rgb.astype(jnp.float32) / 255.0
    gt_free, gt_occ = classify(gt)
    known = gt_free | gt_occ

    @jax.jit
    def score(variables):
        free, occ = classify(nets.mapper.apply(variables, rgb).probs)
        return {"ego_iou_free": iou(jnp, free & known, gt_free), "ego_iou_occ": iou(jnp, occ & known, gt_occ)}

    return {name: {k: float(x) for k, x in score(mv).items()} for name, mv in mappers.items()}


def write_episode_video(session, params_np, variables, path, steps: int | None = None):
    """Roll out the trained agent in one held-out scene and write RGB | ego map | global map frames + a PNG."""
    from tvenet_jax.render.video import ego_to_rgb, map_to_rgb, write_video

    cfg = session.cfg
    steps = steps or min(cfg.eval.steps, 100)
    agent_cfg, nets = session.trainer.agent_cfg, session.trainer.nets  # the ones the training program used
    env = session.env
    params = jax.tree_util.tree_map(jnp.asarray, params_np)

    @jax.jit
    def step(variables, state, agent_state, key):  # weights as arguments: not folded into the program
        k_goal, k_act = jax.random.split(key)
        agent_state, _ = perceive(agent_cfg, nets, variables, params, state, agent_state)
        batched = jax.tree_util.tree_map(lambda x: x[None], agent_state)
        decided, _ = decide_goals(agent_cfg, nets, variables, batched, k_goal)
        now = (agent_state.t % agent_cfg.local_steps) == 0
        agent_state = jax.tree_util.tree_map(lambda new, old: jnp.where(now, new[0], old), decided, agent_state)
        action, agent_state, _, _ = plan_and_act(agent_cfg, nets, variables, state, agent_state, k_act)
        return env.step(params, state, action), agent_state

    state = env.reset(params, jax.random.PRNGKey(7))
    agent_state = init_state(agent_cfg, params, state)
    frames, traj = [], []
    size = 256
    for t in range(steps):
        state, agent_state = step(variables, state, agent_state, jax.random.PRNGKey(t))
        traj.append(np.asarray(agent_state.maps.pose[:2]))
        if t % 2 == 0 or t == steps - 1:
            rgb = cv2.resize(np.asarray(state.obs.rgb), (size, size), interpolation=cv2.INTER_NEAREST)
            ego = ego_to_rgb(np.asarray(agent_state.prev_ego))
            ego = cv2.resize(ego, (size, size), interpolation=cv2.INTER_NEAREST)
            gmap = map_to_rgb(np.asarray(agent_state.maps.global_map), trajectory=_cells(cfg, traj))
            gmap = cv2.resize(gmap, (size, size), interpolation=cv2.INTER_NEAREST)
            frames.append(np.concatenate([rgb, ego, gmap], axis=1))
    out = write_video(np.stack(frames), path, fps=10)
    cv2.imwrite(str(path.with_suffix(".png")), frames[-1][..., ::-1])
    return out


def _cells(cfg, traj):
    mapg = cfg.maps.mapg
    xy = np.asarray(traj)
    return np.stack([(xy[:, 1] - mapg.origin[1]) / mapg.res, (xy[:, 0] - mapg.origin[0]) / mapg.res], -1)
