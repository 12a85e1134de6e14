"""Can the Global Policy's view express nearest-frontier exploration? A behaviour-cloning probe.

The learned Global Policy ties random goals in every run (docs/RESULTS.md) and, taught by the frontier teacher on
the GPU, agreed with it on half of its choices. This probe asks whether its view and network can represent that
choice at all, without RL or rendering: partially explored maps from ground-truth apartment maps (explored = a
geodesic ball of random radius around a random start, walls included; the robot at a random explored free cell),
each labelled with the teacher's goal cell (`agents.tvenet.frontier_goal_index`), the Global Policy trained
on them by cross-entropy, and its agreement with the teacher measured on other apartments — for the paper's
4-channel view and the 5-channel view with the robot's path nearness (`GlobalPolicyConfig.in_channels`).

    python -m train.probe_goals --config default --train-scenes 24 --val-scenes 8 --samples 96 --steps 400
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax

from train.run import load_config
from tvenet_jax.agents import base, tvenet
from tvenet_jax.core.config import agent_config
from tvenet_jax.core.frames import MapGeometry, cell_to_world
from tvenet_jax.maps.ground_truth import FREE, OCCUPIED, allocentric_gt
from tvenet_jax.networks import make_global_policy
from tvenet_jax.planning.distance_field import geodesic_distance
from tvenet_jax.sim.scene_loader import load_scene
from tvenet_jax.training.scene_set import ensure_scenes


def with_view(acfg, channels: int):
    gp = dataclasses.replace(acfg.nets.global_policy, in_channels=channels)
    return dataclasses.replace(acfg, nets=dataclasses.replace(acfg.nets, global_policy=gp))


def sample_maps(acfg, gt, key, min_r: float = 0.5, max_r: float = 4.0) -> base.MapState:
    """One partially explored map of a ground-truth label grid gt uint8[M, M] (in the agent's map frame)."""
    m = acfg.maps.map_size
    free, occ = gt == FREE, gt == OCCUPIED
    k1, k2, k3, k4 = jax.random.split(key, 4)
    flat = jnp.where(free.reshape(-1), 0.0, -jnp.inf)
    s = jax.random.categorical(k1, flat)
    start = jnp.stack([s // m, s % m]).astype(jnp.int32)
    radius = jax.random.uniform(k2, (), minval=min_r, maxval=max_r) / acfg.maps.res
    ball = geodesic_distance(free, start, m * m) <= radius
    near = jax.lax.reduce_window(ball.astype(jnp.float32), 0.0, jax.lax.max, (5, 5), (1, 1), "SAME") > 0
    explored = ball | (near & occ)
    r = jax.random.categorical(k3, jnp.where(ball.reshape(-1), 0.0, -jnp.inf))
    cell = jnp.stack([r // m, r % m]).astype(jnp.int32)
    xy = cell_to_world(cell, acfg.maps.mapg)
    yaw = jax.random.uniform(k4, (), minval=-math.pi, maxval=math.pi)
    gmap = jnp.stack([(occ & explored).astype(jnp.float32), explored.astype(jnp.float32)], axis=-1)
    return base.MapState(global_map=gmap, visited=jnp.zeros((m, m), jnp.float32),
                         pose=jnp.concatenate([xy, yaw[None]]).astype(jnp.float32), seen_gt=jnp.zeros((m, m), bool))


def make_dataset(acfg, gts, key, samples: int):
    """Views of both kinds, masks and teacher labels for `samples` maps of each ground-truth grid."""
    cfg4, cfg5 = with_view(acfg, 4), with_view(acfg, 5)

    @jax.jit
    def one(gt, k):
        ms = sample_maps(acfg, gt, k)
        mask = tvenet.goal_mask(acfg, ms)
        label = tvenet.frontier_goal_index(acfg, ms, mask)
        return tvenet.global_input(cfg4, ms), tvenet.global_input(cfg5, ms), mask, label

    out = [jax.vmap(one, in_axes=(None, 0))(gt, jax.random.split(jax.random.fold_in(key, i), samples))
           for i, gt in enumerate(gts)]
    v4, v5, mask, label = (np.concatenate([np.asarray(o[j]) for o in out]) for j in range(4))
    keep = label >= 0
    return {"4": v4[keep], "5": v5[keep]}, mask[keep], label[keep]


def train_probe(gp_cfg, views, mask, label, val, steps: int, batch: int, lr: float, seed: int) -> dict:
    """Cross-entropy training of a fresh Global Policy on (views, mask, label); agreement (argmax == label) on the
    training and held-out sets."""
    net = make_global_policy(gp_cfg)
    params = net.init(jax.random.key(seed), jnp.asarray(views[:1]))
    opt = optax.adam(lr)
    state = opt.init(params)

    def loss_fn(p, x, msk, y):
        logits = tvenet.masked_logits(net.apply(p, x)[0], msk)
        return -jnp.take_along_axis(jax.nn.log_softmax(logits), y[:, None], axis=-1).mean()

    @jax.jit
    def update(p, s, x, msk, y):
        loss, g = jax.value_and_grad(loss_fn)(p, x, msk, y)
        u, s = opt.update(g, s, p)
        return optax.apply_updates(p, u), s, loss

    @jax.jit
    def agree(p, x, msk, y):
        return jnp.argmax(tvenet.masked_logits(net.apply(p, x)[0], msk), axis=-1) == y

    rng = np.random.default_rng(seed)
    losses = []
    for _ in range(steps):
        idx = rng.integers(0, len(label), batch)
        params, state, loss = update(params, state, views[idx], mask[idx], label[idx])
        losses.append(float(loss))

    def rate(x, msk, y):
        hits = np.concatenate([np.asarray(agree(params, x[i:i + 256], msk[i:i + 256], y[i:i + 256]))
                               for i in range(0, len(y), 256)])
        return float(hits.mean()), ci95(hits)

    tr, tr_ci = rate(views, mask, label)
    va, va_ci = rate(*val)
    return {"train_agree": tr, "train_ci95": tr_ci, "val_agree": va, "val_ci95": va_ci,
            "loss_first": float(np.mean(losses[:20])), "loss_last": float(np.mean(losses[-20:]))}


def ci95(hits: np.ndarray) -> float:
    return float(1.96 * np.sqrt(max(hits.mean() * (1 - hits.mean()), 1e-12) / max(len(hits), 1)))


def ground_truth_grids(cfg, split: str, count: int, cache: Path) -> list[np.ndarray]:
    acfg = agent_config(cfg)
    m, res = acfg.maps.map_size, acfg.maps.res
    grids = []
    for path in ensure_scenes(cfg.scenes, split, count, cache, cfg.env.max_geoms):
        scene = load_scene(path, capacity=cfg.env.max_geoms)
        x0, y0, x1, y1 = scene.bounds
        mapg = MapGeometry.centered(m, res, ((x0 + x1) / 2, (y0 + y1) / 2))  # the apartment in the map's middle
        geoms = jax.tree_util.tree_map(jnp.asarray, scene.geoms)
        grids.append(np.asarray(allocentric_gt(geoms, mapg)))
    return grids


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", default="default")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--train-scenes", type=int, default=24)
    p.add_argument("--val-scenes", type=int, default=8)
    p.add_argument("--samples", type=int, default=96, help="maps per apartment")
    p.add_argument("--steps", type=int, default=400)
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("runs/probe_goals"))
    args = p.parse_args(argv)
    cfg = load_config(args.config, args.set)
    acfg = agent_config(cfg)
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    key = jax.random.key(args.seed)
    train = make_dataset(acfg, ground_truth_grids(cfg, "train", args.train_scenes, args.out / "scenes"),
                         jax.random.fold_in(key, 0), args.samples)
    val = make_dataset(acfg, ground_truth_grids(cfg, "val", args.val_scenes, args.out / "scenes"),
                       jax.random.fold_in(key, 1), args.samples)
    chance = float(np.mean(1.0 / val[1].sum(axis=1)))
    print(f"{len(train[2])} training and {len(val[2])} held-out maps with a teacher label "
          f"({time.time() - t0:.0f} s); chance agreement on held-out {chance:.3f}")
    result = {"chance_val": chance, "train_maps": int(len(train[2])), "val_maps": int(len(val[2])),
              "args": {k: str(v) for k, v in vars(args).items()}}
    for ch in ("4", "5"):
        gp = with_view(acfg, int(ch)).nets.global_policy
        r = train_probe(gp, train[0][ch], train[1], train[2], (val[0][ch], val[1], val[2]), args.steps,
                        args.batch, args.lr, args.seed)
        result[f"view{ch}"] = r
        print(f"{ch}-channel view: agreement with the teacher train {r['train_agree']:.3f} +- {r['train_ci95']:.3f}, "
              f"held-out {r['val_agree']:.3f} +- {r['val_ci95']:.3f}; loss {r['loss_first']:.3f} -> "
              f"{r['loss_last']:.3f}")
    (args.out / "probe.json").write_text(json.dumps(result, indent=2))
    print(f"wrote {args.out / 'probe.json'} ({time.time() - t0:.0f} s)")
    return result


if __name__ == "__main__":
    main()
