"""Map matching: correct the pose estimate by aligning the new ego map with the global map built so far.

Odometry drifts (the LoCoBot sensor noise is sigma = 1 cm and 0.01 rad per step, so after 500 steps the heading
is typically off by ~13 degrees) and every view registered at a drifted pose smears the map. Before a view is
registered, `match_pose` searches small corrections of the estimate (robot frame, a few centimetres and
hundredths of a radian) for the one under which the view's explored cells agree best with the map's explored
cells: on a grid of (heading, x, y) corrections scored on every `coarse_stride`-th ego cell, then on a grid half
as fine around the best, scored on all cells. The cost of a candidate is the mean squared difference of the
occupied probabilities over the cells both have explored (occupied cells counted `occupied_weight` times, as
they carry the shape). A correction must lower that cost relative to the uncorrected estimate's by `step_cost`
per grid step squared (a prior towards no correction, so noisy learned maps do not push the pose around: without
it the learned agent's map IoU fell by 0.05 against odometry alone), and none is made while the two overlap in
fewer than `min_overlap` cells.

An addition to the paper's agent (which corrects odometry with its learned pose estimator alone), off by default
(`localize.enabled`, `train.evaluate --localize on`); docs/RESULTS.md measures it.

Array-generic (numpy for the robot runtime, jax.numpy under jit for the agent), like `core.frames`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from tvenet_jax.core.frames import (
    EgoGeometry,
    MapGeometry,
    array_namespace,
    body_to_world,
    compose,
    ego_cell_centers,
    world_to_cell,
)
from tvenet_jax.core.sampling import sample_bilinear

EXPLORED, OCCUPIED = 1, 0  # map channels


@dataclass(frozen=True)
class LocalizeConfig:
    """Map-matching settings (metres, radians, cells); `enabled` False (the default, the paper's agent) registers
    the pose estimate as it is."""

    enabled: bool = False
    yaw_step: float = 0.01
    yaw_steps: int = 3  # heading candidates -yaw_steps..yaw_steps times yaw_step
    xy_step: float = 0.02
    xy_steps: int = 2  # position candidates -xy_steps..xy_steps times xy_step, per axis
    occupied_weight: float = 4.0
    step_cost: float = 0.03  # relative cost a correction pays per grid step squared (a prior towards none)
    min_overlap: int = 200  # cells explored in both before any correction
    coarse_stride: int = 2  # the first grid scores every coarse_stride-th ego cell per axis (the fine grid all)
    # Commanded odometry only (`match_motion`, the robot runtime without wheel encoders): a shorter move than
    # commanded is taken when its cost is this much lower, relative to the full command's.
    motion_margin: float = 0.1

    def __post_init__(self):
        for name in ("yaw_step", "xy_step"):
            if not getattr(self, name) > 0:
                raise ValueError(f"LocalizeConfig.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("yaw_steps", "xy_steps", "coarse_stride", "min_overlap"):
            if int(getattr(self, name)) != getattr(self, name) or getattr(self, name) < (name == "coarse_stride"):
                raise ValueError(f"LocalizeConfig.{name} must be a non-negative int (coarse_stride >= 1), "
                                 f"got {getattr(self, name)!r}")
        if not self.step_cost >= 0.0:
            raise ValueError(f"LocalizeConfig.step_cost must be >= 0, got {self.step_cost!r}")
        if not 0.0 <= self.motion_margin < 1.0:
            raise ValueError(f"LocalizeConfig.motion_margin must be in [0, 1), got {self.motion_margin!r}")


def with_localize(cfg, enabled: bool | None):
    """`cfg` (any config with a `localize: LocalizeConfig` field) with map matching switched on or off; `cfg`
    itself for None."""
    if enabled is None:
        return cfg
    return replace(cfg, localize=replace(cfg.localize, enabled=enabled))


def _grid(steps: int, step: float, xp):
    return xp.arange(-steps, steps + 1, dtype=xp.float32) * step


def match_costs(global_map, ego_map, poses, mapg: MapGeometry, ego: EgoGeometry, cfg: LocalizeConfig, s: int = 1):
    """(cost float32[K], overlap float32[K]) of registering ego_map float[V, V, 2] at each of poses float[K, 3]
    against global_map float[M, M, 2]: weighted mean squared occupied difference over the cells explored in both,
    and that overlap in cells; every s-th ego cell per axis."""
    xp = array_namespace(global_map, ego_map, poses)
    pts = ego_cell_centers(ego, xp)[::s, ::s].reshape(-1, 2)  # [N, 2] body frame
    e = ego_map[::s, ::s].reshape(-1, 2).astype(xp.float32)
    w_e = (e[:, EXPLORED] > 0.5).astype(xp.float32)
    world = body_to_world(poses[:, None, :], pts[None])  # [K, N, 2]
    g = sample_bilinear(global_map.astype(xp.float32), world_to_cell(world, mapg))  # [K, N, 2]
    both = w_e[None] * (g[..., EXPLORED] > 0.5)
    occ_e = e[None, :, OCCUPIED]
    occ_g = g[..., OCCUPIED]
    weight = both * (1.0 + (cfg.occupied_weight - 1.0) * xp.maximum(occ_e, occ_g))
    overlap = both.sum(-1)
    cost = (weight * (occ_e - occ_g) ** 2).sum(-1) / xp.maximum(weight.sum(-1), 1e-6)
    return cost, overlap


def match_pose(global_map, ego_map, pose, mapg: MapGeometry, ego: EgoGeometry, cfg: LocalizeConfig):
    """The pose float32[3] (world x, y, yaw) at which to register ego_map: `pose` corrected by map matching
    (module doc), or `pose` itself when no candidate is clearly better."""
    xp = array_namespace(global_map, ego_map, pose)
    pose = xp.asarray(pose, dtype=xp.float32)
    steps = xp.asarray([cfg.xy_step, cfg.xy_step, cfg.yaw_step], xp.float32)

    def grid(yaw_steps, yaw_step, xy_steps, xy_step):
        yy, gx, gy = xp.meshgrid(_grid(yaw_steps, yaw_step, xp), _grid(xy_steps, xy_step, xp),
                                 _grid(xy_steps, xy_step, xp), indexing="ij")
        return xp.stack([gx.reshape(-1), gy.reshape(-1), yy.reshape(-1)], axis=-1)

    def costs(candidates, stride=1):
        return match_costs(global_map, ego_map, compose(pose[None], candidates), mapg, ego, cfg, stride)

    # A joint grid of corrections (its first entry: none), then a grid half as fine around the best. A
    # correction's score is its cost relative to none's plus step_cost per grid step squared.
    zero = xp.zeros((1, 3), xp.float32)
    cands = xp.concatenate([zero, grid(cfg.yaw_steps, cfg.yaw_step, cfg.xy_steps, cfg.xy_step)])

    def pick(cands, cost):
        score = cost / xp.maximum(cost[0], 1e-6) + cfg.step_cost * ((cands / steps) ** 2).sum(-1)
        return cands[xp.argmin(score)]

    d = pick(cands, costs(cands, cfg.coarse_stride)[0])
    # the fine grid's first entries: no correction (the reference cost) and the coarse choice
    cands = xp.concatenate([zero, d[None], d[None] + grid(1, cfg.yaw_step / 2, 1, cfg.xy_step / 2)])
    cost, overlap = costs(cands)
    d = pick(cands, cost)
    return xp.where(overlap[0] >= cfg.min_overlap, compose(pose, d), pose).astype(xp.float32)


MOTION_FRACTIONS = (1.0, 0.5, 0.0)  # of a commanded translation; the first, the full command, is the reference


def match_motion(global_map, ego_map, pose, delta, mapg: MapGeometry, ego: EgoGeometry, cfg: LocalizeConfig,
                 fractions=MOTION_FRACTIONS):
    """The body-frame motion float32[3] to compose onto `pose` for a commanded motion `delta` float[3] whose
    execution nobody measured (a Jetbot without wheel encoders): delta with its translation scaled by the one of
    `fractions` under which ego_map agrees best with global_map (`match_costs`), so that a FORWARD into a wall,
    which moved the robot by nothing, is not registered 0.25 m further on. The full command stays unless another
    fraction's cost is lower by `motion_margin` relative to its, or while the view and the map overlap in fewer
    than `min_overlap` cells; the rotation is kept (in-place turns are not blocked)."""
    xp = array_namespace(global_map, ego_map, pose)
    pose = xp.asarray(pose, dtype=xp.float32)
    delta = xp.asarray(delta, dtype=xp.float32)
    f = xp.asarray(fractions, dtype=xp.float32)
    cands = xp.stack([delta[0] * f, delta[1] * f, xp.zeros_like(f) + delta[2]], axis=-1)  # [K, 3]
    cost, overlap = match_costs(global_map, ego_map, compose(pose[None], cands), mapg, ego, cfg)
    score = cost / xp.maximum(cost[0], 1e-6) + xp.where(xp.arange(f.shape[0]) == 0, -cfg.motion_margin, 0.0)
    best = cands[xp.argmin(score)]
    return xp.where(overlap[0] >= cfg.min_overlap, best, cands[0]).astype(xp.float32)
