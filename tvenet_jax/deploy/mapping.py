"""NumPy port of the agent's map bookkeeping (poses, registration, global-policy view) for the robot.

Same conventions and formulas as `tvenet_jax.maps.frames`, `tvenet_jax.maps.registration`,
`tvenet_jax.agents.tvenet.global_input` / `goal_mask` and `tvenet_jax.agents.frontier.frontier_cells`
(docs/CONVENTIONS.md), without jax: the allocentric map is centred on
the map frame's origin, the robot starts at (0, 0, yaw 0). Registration is a bilinear spatial transformer over
a W x W window around the robot (W = 2 ceil(1.15 V) + 2), so its cost does not grow with M.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np

from tvenet_jax.core.modes import GOAL_MASKS

EXPLORED = 1  # channel of the explored probability


def wrap_angle(a):
    return np.arctan2(np.sin(a), np.cos(a))


def rotate(xy: np.ndarray, yaw) -> np.ndarray:
    """Rotate points xy[..., 2] counter-clockwise by yaw."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * xy[..., 0] - s * xy[..., 1], s * xy[..., 0] + c * xy[..., 1]], axis=-1)


def compose(pose: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Pose reached by moving delta (dx, dy, dyaw), in the body frame of pose, from pose (x, y, yaw)."""
    pose, delta = np.asarray(pose, np.float64), np.asarray(delta, np.float64)
    xy = pose[..., :2] + rotate(delta[..., :2], pose[..., 2])
    return np.concatenate([xy, wrap_angle(pose[..., 2] + delta[..., 2])[..., None]], axis=-1)


def relative(p_from: np.ndarray, p_to: np.ndarray) -> np.ndarray:
    """Body-frame delta with compose(p_from, relative(p_from, p_to)) == p_to."""
    p_from, p_to = np.asarray(p_from, np.float64), np.asarray(p_to, np.float64)
    dxy = rotate(p_to[..., :2] - p_from[..., :2], -p_from[..., 2])
    return np.concatenate([dxy, wrap_angle(p_to[..., 2] - p_from[..., 2])[..., None]], axis=-1)


@dataclasses.dataclass(frozen=True)
class MapLayout:
    """Allocentric M x M map of `res` m cells centred on the map-frame origin, and the V x V ego map."""

    size: int
    ego_size: int
    res: float = 0.05

    @property
    def origin(self) -> tuple[float, float]:
        half = self.size * self.res / 2.0
        return (-half, -half)

    @property
    def window(self) -> int:
        return 2 * math.ceil(1.15 * self.ego_size) + 2

    def cell_index(self, xy: np.ndarray) -> np.ndarray:
        """Integer cell (i, j) int64[..., 2] containing world points xy[..., 2] (may lie outside the map)."""
        ox, oy = self.origin
        return np.stack(
            [np.floor((xy[..., 1] - oy) / self.res), np.floor((xy[..., 0] - ox) / self.res)], axis=-1
        ).astype(np.int64)

    def cell_center(self, ij: np.ndarray) -> np.ndarray:
        """World xy of (integer or continuous) cells (i, j)[..., 2]."""
        ox, oy = self.origin
        ij = np.asarray(ij, np.float64)
        return np.stack([ox + (ij[..., 1] + 0.5) * self.res, oy + (ij[..., 0] + 0.5) * self.res], axis=-1)

    def body_to_ego_cell(self, xy_body: np.ndarray) -> np.ndarray:
        """Continuous ego cells (i, j)[..., 2] of body-frame points (cell centres at integers)."""
        v = self.ego_size
        return np.stack(
            [v - 0.5 - xy_body[..., 0] / self.res, v / 2 - 0.5 - xy_body[..., 1] / self.res], axis=-1
        )

    def ego_cell_centers(self) -> np.ndarray:
        """Body-frame xy float64[V, V, 2] of the ego cell centres."""
        v = self.ego_size
        ii, jj = np.meshgrid(np.arange(v, dtype=np.float64), np.arange(v, dtype=np.float64), indexing="ij")
        return np.stack([(v - ii - 0.5) * self.res, (v / 2 - jj - 0.5) * self.res], axis=-1)


def sample_bilinear(img: np.ndarray, ij: np.ndarray) -> np.ndarray:
    """Bilinear samples float32[..., C] of img[H, W, C] at continuous cells ij[..., 2]; outside taps are 0."""
    h, w = img.shape[:2]
    i0, j0 = np.floor(ij[..., 0]), np.floor(ij[..., 1])
    fi, fj = (ij[..., 0] - i0).astype(np.float32), (ij[..., 1] - j0).astype(np.float32)
    i0, j0 = i0.astype(np.int64), j0.astype(np.int64)
    out = np.zeros(ij.shape[:-1] + img.shape[2:], np.float32)
    for di, wi in ((0, 1.0 - fi), (1, fi)):
        for dj, wj in ((0, 1.0 - fj), (1, fj)):
            ii, jj = i0 + di, j0 + dj
            ok = (ii >= 0) & (ii < h) & (jj >= 0) & (jj < w)
            weight = np.where(ok, wi * wj, 0.0).astype(np.float32)
            out += weight[..., None] * img[np.clip(ii, 0, h - 1), np.clip(jj, 0, w - 1)]
    return out


def ego_window(
    ego_map: np.ndarray, pose: np.ndarray, layout: MapLayout
) -> tuple[np.ndarray, tuple[int, int]]:
    """ego_map float[V, V, C] seen from map-frame pose warped into the allocentric W x W window around the
    robot; returns (window float32[W, W, C], (i0, j0)): window cell (a, b) is global cell (i0 + a, j0 + b)."""
    v, w, m = layout.ego_size, layout.window, layout.size
    if ego_map.ndim != 3 or ego_map.shape[:2] != (v, v):
        raise ValueError(f"ego_map must be float[V, V, C] with V={v}, got shape {ego_map.shape}")
    if w > m:
        raise ValueError(f"registration window W={w} exceeds map_size M={m}; use a larger map")
    pose = np.asarray(pose, np.float64)
    corner = np.clip(layout.cell_index(pose[:2]) - w // 2, 0, m - w)
    a = np.arange(w)
    ii, jj = np.meshgrid(corner[0] + a, corner[1] + a, indexing="ij")
    xy = layout.cell_center(np.stack([ii, jj], axis=-1))
    body = rotate(xy - pose[:2], -pose[2])
    return sample_bilinear(ego_map.astype(np.float32), layout.body_to_ego_cell(body)), (
        int(corner[0]),
        int(corner[1]),
    )


def register(
    global_map: np.ndarray,
    ego_map: np.ndarray,
    pose: np.ndarray,
    layout: MapLayout,
    mode: str = "avg",
    beta: float = 0.9,
    explored_threshold: float = 0.6,
) -> np.ndarray:
    """Aggregate ego_map float[V, V, C] into global_map float32[M, M, C] *in place* (and return it).

    'max' (ANS): elementwise max. 'avg' (OccAnt): where the new view observes (explored > explored_threshold),
    the other channels become beta * old + (1 - beta) * new on cells explored before (> 0.5) and new elsewhere;
    explored = max. Defaults: `MapConfig`'s ('avg', 0.9, 0.6); the runtime passes its settings.
    """
    m = layout.size
    if global_map.shape != (m, m, ego_map.shape[-1]):
        raise ValueError(
            f"global_map must be float[M, M, C] = {(m, m, ego_map.shape[-1])}, got {global_map.shape}"
        )
    if mode not in ("max", "avg"):
        raise ValueError(f"register mode must be 'max' or 'avg', got {mode!r}")
    win, (i0, j0) = ego_window(ego_map, pose, layout)
    w = win.shape[0]
    old = global_map[i0 : i0 + w, j0 : j0 + w]
    if mode == "max":
        np.maximum(old, win, out=old)
    else:
        observed = win[..., EXPLORED : EXPLORED + 1] > np.float32(explored_threshold)
        seen_before = old[..., EXPLORED : EXPLORED + 1] > 0.5
        explored = np.maximum(old[..., EXPLORED], win[..., EXPLORED])
        avg = np.where(seen_before, np.float32(beta) * old + np.float32(1.0 - beta) * win, win)
        old[...] = np.where(observed, avg, old)
        old[..., EXPLORED] = explored
    return global_map


def warp_ego_by_delta(prev_ego: np.ndarray, delta: np.ndarray, layout: MapLayout) -> np.ndarray:
    """The previous ego map float[V, V, C] in the current ego frame; delta = body-frame motion from the
    previous pose to the current one (zero where nothing maps)."""
    delta = np.asarray(delta, np.float64)
    pts = layout.ego_cell_centers()
    prev_xy = delta[:2] + rotate(pts, delta[2])
    return sample_bilinear(prev_ego.astype(np.float32), layout.body_to_ego_cell(prev_xy))


def mark_visited(visited: np.ndarray, pose: np.ndarray, layout: MapLayout) -> None:
    i, j = np.clip(layout.cell_index(np.asarray(pose, np.float64)[:2]), 0, layout.size - 1)
    visited[i, j] = 1.0


def global_input(
    global_map: np.ndarray,
    visited: np.ndarray,
    pose: np.ndarray,
    layout: MapLayout,
    g: int,
    marker_radius: float = 2.0,
) -> np.ndarray:
    """The Global Policy's view float32[G, G, 4]: obstacles (max-pooled), explored (mean), current position (a
    disk of `marker_radius` G cells around the robot's map cell / k, as `agents.tvenet.global_input`), visited
    (max), from M x M maps pooled by k = M / G."""
    m = layout.size
    k = m // g
    occ = global_map[..., 0] * (global_map[..., 1] > 0.5)
    # float32 like the JAX agent, so cells on the disk's rim fall on the same side
    ij = layout.cell_index(np.asarray(pose, np.float64)[:2]).astype(np.float32) / np.float32(k)
    c = np.arange(g, dtype=np.float32) + np.float32(0.5)
    half = np.float32(0.5)
    d2 = (c[:, None] - ij[0] - half) ** 2 + (c[None, :] - ij[1] - half) ** 2
    here = (d2 <= np.float32(marker_radius**2)).astype(np.float32)
    return np.stack(
        [
            occ.reshape(g, k, g, k).max(axis=(1, 3)),
            global_map[..., 1].reshape(g, k, g, k).mean(axis=(1, 3)),
            here,
            visited.reshape(g, k, g, k).max(axis=(1, 3)),
        ],
        axis=-1,
    ).astype(np.float32)


def box_count(mask: np.ndarray, size: int) -> np.ndarray:
    """uint16[H, W]: True cells of mask bool[H, W] in the size x size window centred on each cell (odd size;
    outside the map counts as False), as `jax.lax.reduce_window(..., 'SAME')` of `agents.frontier`."""
    return cv2.boxFilter(
        np.asarray(mask, np.uint8), cv2.CV_16U, (size, size), normalize=False, borderType=cv2.BORDER_CONSTANT
    )


def frontier_cells(global_map: np.ndarray, min_unknown: int = 8) -> np.ndarray:
    """bool[M, M] frontier of the map: explored free cells with at least `min_unknown` unexplored cells in their
    5 x 5 window (`agents.frontier.frontier_cells(global_map, 1, min_unknown, 1)`)."""
    explored = global_map[..., 1] > 0.5
    free = explored & (global_map[..., 0] <= 0.5)
    return free & (box_count(~explored, 5) >= min_unknown)


def goal_mask(global_map: np.ndarray, grid: int, mode: str = "frontier", min_unknown: int = 8) -> np.ndarray:
    """bool[grid * grid] long-term goal cells the agent may choose (`agents.tvenet.goal_mask`): mode
    'frontier' keeps the goal cells holding frontier of its map (every cell while there is none), 'none' all."""
    if mode == "none":
        return np.ones(grid * grid, bool)
    if mode not in GOAL_MASKS:
        raise ValueError(f"goal_mask must be one of {GOAL_MASKS}, got {mode!r}")
    m = global_map.shape[0]
    if not 1 <= grid <= m:
        raise ValueError(f"goal grid {grid} must be in [1, map_size={m}]")
    frontier = frontier_cells(global_map, min_unknown)
    # goal cell (r, c) spans map rows [r * m / grid, (r + 1) * m / grid): pool by cell-centre membership
    starts = np.flatnonzero(np.diff((np.arange(m) * grid) // m, prepend=-1))  # grid <= m: every cell has rows
    pooled = np.logical_or.reduceat(np.logical_or.reduceat(frontier, starts, axis=0), starts, axis=1)
    mask = pooled.reshape(-1)
    return mask if mask.any() else np.ones_like(mask)


def goal_cell_of(index: int, map_size: int, grid: int) -> tuple[int, int]:
    """Map cell (i, j) at the centre of goal-grid cell `index` (row-major)."""
    cell = map_size / grid
    return int((index // grid + 0.5) * cell), int((index % grid + 0.5) * cell)


def goal_polar(pose: np.ndarray, goal_xy: np.ndarray) -> tuple[float, float]:
    """Distance rho and bearing phi (relative to the heading) from pose (x, y, yaw) to goal_xy."""
    d = np.asarray(goal_xy, np.float64) - np.asarray(pose, np.float64)[:2]
    return float(np.hypot(d[0], d[1])), float(wrap_angle(np.arctan2(d[1], d[0]) - pose[2]))
