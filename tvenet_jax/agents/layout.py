"""OccAnt's evaluation ground truth, the "environment layout": what a camera can see from the navigable floor.

OccAnt (`generate_environment_layouts.py` of its code) builds the map its IoU is measured against by registering
the depth ground-truth ego maps of views taken at every 1 m grid point of the navigable area, 6 headings each.
Its occupied cells are therefore the obstacle surfaces visible from where the robot can go; wall interiors, the
outside of outer walls and the inside of solid furniture stay unknown and are left out of the IoU.
`base.gt_labels` (this project's default measure) marks every obstacle footprint instead, so about half of its
occupied cells can never be seen (tests/test_layout.py) and its occupied IoU is capped far below 1 even for a
perfect mapper. `train.evaluate` reports both.

Here: the spawn point nearest the centre of every `spacing`-metre cell that holds one (spawn points are the
reachable floor: `sim.spawn`), `headings` yaws each, a level camera at the robot's nominal height and field of
view; each view's depth becomes the smoothed ego map the mapper is trained on (`base.depth_ego_map`), registered
at the true pose. A cell is known if any view explored it, and occupied if more than half of the views that
explored it saw an obstacle there.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from tvenet_jax.agents import base
from tvenet_jax.agents.rollout import EnvKey
from tvenet_jax.maps.ground_truth import FREE, OCCUPIED, UNKNOWN
from tvenet_jax.maps.metrics import map_metrics
from tvenet_jax.maps.registration import ego_to_allocentric_window
from tvenet_jax.sim.env import EnvParams, JetbotEnv

SPACING_M = 1.0  # OccAnt: one view point per metre
HEADINGS = 6  # OccAnt: -pi to pi in steps of pi / 3
CHUNK = 16  # views rendered together
# a final map's IoU against the layout, as train.evaluate and the end-of-run report name them
LAYOUT_METRICS = ("layout_iou_mean", "layout_iou_free", "layout_iou_occ")


def viewpoints(params: EnvParams, spacing: float = SPACING_M, headings: int = HEADINGS) -> np.ndarray:
    """World poses float32[N, 3] of one scene's layout views (numpy `params` of one env): the spawn point nearest
    the centre of each `spacing` cell that holds one, in cell order, times `headings` yaws from -pi."""
    n = int(params.spawn_count)
    xy = np.asarray(params.spawn_xy, np.float64)[:n]
    if n == 0:
        raise ValueError("the scene has no spawn points (no reachable floor): nothing to view the layout from")
    cell = np.floor(xy / spacing).astype(np.int64)
    dist = np.linalg.norm(xy - (cell + 0.5) * spacing, axis=1)
    best: dict[tuple[int, int], int] = {}
    for i, c in enumerate(map(tuple, cell)):
        if c not in best or dist[i] < dist[best[c]]:
            best[c] = i
    pts = xy[[best[c] for c in sorted(best)]]
    yaws = -math.pi + 2 * math.pi * np.arange(headings) / headings
    poses = np.concatenate([np.repeat(pts, headings, 0), np.tile(yaws, len(pts))[:, None]], axis=1)
    return poses.astype(np.float32)


def _layout(env_key: EnvKey, map_cfg: base.MapConfig, params: EnvParams, poses, valid):
    """uint8[M, M] (UNKNOWN / FREE / OCCUPIED, in the env's map frame) of one env from the views poses float32[N, 3]
    (N a multiple of CHUNK; views with `valid` False count for nothing)."""
    env = env_key.env
    cfg, w, m = env.cfg, map_cfg.ego.window, map_cfg.map_size
    app = env.sample_appearance(params, jax.random.PRNGKey(0))
    app = app.replace(cam_height=jnp.float32(cfg.robot.cam_height),
                      hfov=jnp.float32(math.radians(cfg.robot.hfov_deg)))  # the nominal camera

    def view(pose):
        depth = env.render(params, pose, app, outputs="depth_seg").depth
        ego = base.depth_ego_map(map_cfg, depth, app, cfg.robot.cam_forward, cfg.far, smooth=True)
        win, (i0, j0) = ego_to_allocentric_window(ego, base.to_map_frame(pose, params), map_cfg.mapg, map_cfg.ego)
        explored = win[..., 1] > 0.5
        return jnp.stack([explored, explored & (win[..., 0] > 0.5)], -1).astype(jnp.int32), jnp.stack([i0, j0])

    def add(counts, x):
        seen, corner, ok = x
        old = jax.lax.dynamic_slice(counts, (corner[0], corner[1], 0), (w, w, 2))
        return jax.lax.dynamic_update_slice(counts, old + ok * seen, (corner[0], corner[1], 0)), None

    def chunk(counts, x):
        p, ok = x
        seen, corner = jax.vmap(view)(p)
        return jax.lax.scan(add, counts, (seen, corner, ok))[0], None

    n = poses.shape[0]
    xs = (poses.reshape(n // CHUNK, CHUNK, 3), valid.reshape(n // CHUNK, CHUNK))
    counts = jax.lax.scan(chunk, jnp.zeros((m, m, 2), jnp.int32), xs)[0]
    explored, occupied = counts[..., 0] > 0, 2 * counts[..., 1] > counts[..., 0]
    return jnp.where(explored, jnp.where(occupied, OCCUPIED, FREE), UNKNOWN).astype(jnp.uint8)


# Equal envs and map layouts share the compiled program (as the rollouts do: `rollout.EnvKey`).
_layout_static = jax.jit(_layout, static_argnums=(0, 1))


def layout_labels(env: JetbotEnv, map_cfg: base.MapConfig, params: list[EnvParams]) -> list[np.ndarray]:
    """The environment layout uint8[M, M] of each scene (numpy `params`, one per scene); every scene's views are
    padded to one count, so the program compiles once."""
    key = EnvKey(env)
    views = [viewpoints(p) for p in params]
    n = -(-max(len(v) for v in views) // CHUNK) * CHUNK
    out = []
    for p, v in zip(params, views, strict=True):
        poses = np.zeros((n, 3), np.float32)
        poses[: len(v)] = v
        poses[len(v):] = v[0]  # padding views repeat a real one and count for nothing
        valid = np.arange(n) < len(v)
        out.append(np.asarray(_layout_static(key, map_cfg, p, poses, valid)))
    return out


def layout_scores(pred_map: np.ndarray, layout: np.ndarray, res: float) -> dict[str, float]:
    """LAYOUT_METRICS of a predicted map float[M, M, 2] against a scene's layout uint8[M, M]."""
    m = map_metrics(pred_map, layout, res)
    return {k: float(getattr(m, k.removeprefix("layout_"))) for k in LAYOUT_METRICS}
