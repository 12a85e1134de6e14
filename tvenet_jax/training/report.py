"""End-of-training report: the trained agent vs the untrained mapper and the frontier baseline on val scenes,
plus an episode video (RGB | ego map | global map with trajectory) and top-down PNGs."""

from __future__ import annotations

import time

import cv2
import jax
import jax.numpy as jnp
import numpy as np

from tvenet_jax.agents.base import gt_ego_map, to_map_frame
from tvenet_jax.agents.frontier import FrontierAgent
from tvenet_jax.agents.rollout import make_rollout
from tvenet_jax.agents.tvenet import TVENetAgent, agent_step, init_state
from tvenet_jax.maps.metrics import classify, iou
from tvenet_jax.sim.batch import stack_params
from tvenet_jax.training.checkpoint import write_json

EVERY = 25
METRICS = ("iou_mean", "iou_free", "iou_occ", "acc_m2", "coverage_m2")


def _cycled(val_params, n: int):
    """Stacked env params of n envs cycling through the val scenes."""
    return jax.tree_util.tree_map(jnp.asarray, stack_params([val_params[i % len(val_params)] for i in range(n)]))


def _final(metrics) -> dict[str, float]:
    return {k: float(np.mean(np.asarray(getattr(metrics, k))[-1])) for k in METRICS}


def evaluate_and_report(session) -> dict:
    cfg = session.cfg
    t0 = time.time()
    _, val_params = session._scene_params("val", cfg.scenes.val_count, randomize=False)
    n = cfg.eval.episodes
    params = _cycled(val_params, n)
    keys = jax.random.split(jax.random.PRNGKey(10_000 + cfg.seed), n)
    acfg, nets = session.trainer.acfg, session.trainer.nets  # the ones the training program used
    trained = jax.tree_util.tree_map(np.asarray, session.runner.variables)
    agents = {
        "tvenet (trained)": TVENetAgent(acfg, nets, trained),
        "tvenet (untrained mapper)": TVENetAgent(
            acfg, nets, {**trained, "mapper": session.untrained_variables["mapper"]}
        ),
        "frontier (GT depth)": FrontierAgent(cfg.maps, cfg.env.robot.cam_forward, cfg.env.far),
    }
    results = {}
    for name, agent in agents.items():
        run = make_rollout(session.env, agent, cfg.maps, cfg.eval.steps, every=EVERY)
        out = run(params, keys)
        results[name] = _final(out.metrics)
        results[name]["curve_iou_mean"] = np.asarray(out.metrics.iou_mean).mean(axis=1).tolist()
    frames = ego_map_scores(
        session, val_params, {"trained": trained["mapper"], "untrained": session.untrained_variables["mapper"]}
    )
    write_json(
        session.workdir / "eval.json",
        {"episodes": n, "steps": cfg.eval.steps, "results": results, "mapper_frames": frames},
    )
    print(f"\nEvaluation on {n} held-out val episodes x {cfg.eval.steps} steps ({time.time() - t0:.0f} s):")
    print(f"{'agent':28s} " + " ".join(f"{k:>11s}" for k in METRICS))
    for name, r in results.items():
        print(f"{name:28s} " + " ".join(f"{r[k]:11.3f}" for k in METRICS))
    print(f"mapper alone on {FRAMES} held-out val views (egocentric map IoU vs the depth ground truth):")
    for name, r in frames.items():
        print(f"  {name + ' mapper':18s} free {r['ego_iou_free']:.3f}  occupied {r['ego_iou_occ']:.3f}")
    if cfg.video:
        path = write_episode_video(session, val_params[0], trained, session.workdir / "episode.mp4")
        print(f"episode video: {path}")
    return results


FRAMES = 64


def ego_map_scores(session, val_params, mappers: dict, frames: int = FRAMES) -> dict[str, dict[str, float]]:
    """Pooled egocentric-map IoU (free, occupied) of each mapper's prediction vs the depth ground truth on the
    same `frames` views (random spawns and headings in the val scenes): the mapper alone, no policy involved."""
    cfg, env, nets = session.cfg, session.env, session.trainer.nets
    params = _cycled(val_params, frames)
    states = jax.jit(jax.vmap(env.reset))(params, jax.random.split(jax.random.PRNGKey(20_000 + cfg.seed), frames))
    gt = jax.vmap(lambda s: gt_ego_map(cfg.maps, s, cfg.env.robot.cam_forward, cfg.env.far))(states)
    rgb = states.obs.rgb.astype(jnp.float32) / 255.0
    gt_free, gt_occ = classify(gt)

    @jax.jit
    def score(variables):
        free, occ = classify(nets.mapper.apply(variables, rgb).probs)
        return {"ego_iou_free": iou(jnp, free, gt_free), "ego_iou_occ": iou(jnp, occ, gt_occ)}

    return {name: {k: float(x) for k, x in score(mv).items()} for name, mv in mappers.items()}


def write_episode_video(session, params_np, variables, path, steps: int | None = None):
    """Roll out the trained agent in one val scene and write RGB | ego map | global map frames + a top-down PNG."""
    from tvenet_jax.render.video import ego_to_rgb, map_to_rgb, write_video

    cfg = session.cfg
    steps = steps or min(cfg.eval.steps, 100)
    acfg, nets = session.trainer.acfg, session.trainer.nets  # the ones the training program used
    env = session.env
    params = jax.tree_util.tree_map(jnp.asarray, params_np)

    @jax.jit
    def step(variables, state, ast, prev_true, key):  # weights as arguments: not folded into the program
        action, ast, _ = agent_step(acfg, nets, variables, params, state, ast, key, prev_true)
        return env.step(params, state, action), ast, to_map_frame(state.pose, params)

    state = env.reset(params, jax.random.PRNGKey(7))
    ast = init_state(acfg, params, state)
    prev_true = to_map_frame(state.pose, params)
    frames, traj = [], []
    size = 256
    for t in range(steps):
        state, ast, prev_true = step(variables, state, ast, prev_true, jax.random.PRNGKey(t))
        traj.append(np.asarray(ast.maps.pose[:2]))
        if t % 2 == 0 or t == steps - 1:
            rgb = cv2.resize(np.asarray(state.obs.rgb), (size, size), interpolation=cv2.INTER_NEAREST)
            ego = cv2.resize(ego_to_rgb(np.asarray(ast.prev_ego)), (size, size), interpolation=cv2.INTER_NEAREST)
            gmap = map_to_rgb(np.asarray(ast.maps.global_map), trajectory=_cells(cfg, traj))
            gmap = cv2.resize(gmap, (size, size), interpolation=cv2.INTER_NEAREST)
            frames.append(np.concatenate([rgb, ego, gmap], axis=1))
    out = write_video(np.stack(frames), path, fps=10)
    cv2.imwrite(str(path.with_suffix(".png")), frames[-1][..., ::-1])
    return out


def _cells(cfg, traj):
    mapg = cfg.maps.mapg
    xy = np.asarray(traj)
    return np.stack([(xy[:, 1] - mapg.origin[1]) / mapg.res, (xy[:, 0] - mapg.origin[0]) / mapg.res], -1)
