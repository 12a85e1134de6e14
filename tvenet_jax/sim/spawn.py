"""Reachable spawn points: free floor with clearance for the robot, in the largest connected free region."""

from __future__ import annotations

import math

import cv2
import jax
import numpy as np

from tvenet_jax.constants import CLASS_ID
from tvenet_jax.maps.frames import MapGeometry
from tvenet_jax.maps.ground_truth import FREE, allocentric_gt
from tvenet_jax.sim.geoms import BOX, CYLINDER, SceneGeoms
from tvenet_jax.sim.scene_loader import ROBOT_TOP_M, LoadedScene, SceneError, raster_size

SPAWN_RES = 0.05
_CLEARANCE_EXTRA = 0.05  # beyond the collision radius


_RASTER_FNS: dict = {}


def _raster_fn(size: int, res: float):
    """allocentric_gt on a `size`-cell map centred at the origin, compiled once per size (scenes are shifted to it)."""
    if (size, res) not in _RASTER_FNS:
        mapg = MapGeometry.centered(size, res, (0.0, 0.0))
        _RASTER_FNS[size, res] = jax.jit(
            lambda table: allocentric_gt(table, mapg, low=0.005, high=ROBOT_TOP_M)
        )
    return _RASTER_FNS[size, res]


def _collision_raster(table: SceneGeoms, bounds, res: float, meshes: tuple = ()) -> tuple[np.ndarray, MapGeometry]:
    """Free cells bool[M, M] where the robot body fits (robot-height obstacles removed), and the map layout.
    Mesh geoms block as what the physics collides with: their shapes (`LoadedScene.mesh_colliders`)."""
    x0, y0, x1, y1 = bounds
    size = raster_size(int(math.ceil(max(x1 - x0, y1 - y0) / res)) + 8, parity=True)
    center = (0.5 * (x0 + x1), 0.5 * (y0 + y1))
    mapg = MapGeometry.centered(size, res, center)
    floor = np.asarray(table.seg) == CLASS_ID["floor"]
    keep = np.asarray(table.valid) & (np.asarray(table.collide) | floor)
    # Grow obstacles by half a cell diagonal so thin ones (table legs) cover at least one cell centre.
    grow = np.where(floor[:, None], 0.0, np.array([res * 0.71, res * 0.71, 0.0], np.float32))
    grow[np.asarray(table.type) == BOX, 2] = 0.0
    pos = np.asarray(table.pos) - np.array([center[0], center[1], 0.0], np.float32)
    shifted = table.replace(valid=keep, size=np.asarray(table.size) + grow, pos=pos.astype(np.float32), mesh=None)
    labels = _raster_fn(size, res)(jax.tree_util.tree_map(np.asarray, shifted))
    free = np.asarray(labels) == FREE
    for gtype, m_pos, m_rot, m_size in meshes:  # the footprint, grown like the geoms' (half a cell diagonal)
        mask = np.zeros(free.shape, np.uint8)
        centre = (np.asarray(m_pos[:2]) - np.array(mapg.origin)) / res - 0.5  # pixel coordinates of cell centres
        if gtype == CYLINDER:
            radius = (float(m_size[0]) + res * 0.71) / res
            cv2.circle(mask, tuple(np.round(centre * 16).astype(int)), int(round(radius * 16)), 1, -1, shift=4)
        else:
            corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * (np.asarray(m_size[:2]) + res * 0.71)
            ij = centre + (corners @ np.asarray(m_rot)[:2, :2].T) / res
            cv2.fillPoly(mask, [np.round(ij * 16).astype(np.int32)], 1, shift=4)
        free &= mask == 0
    return free, mapg


def free_space(scene: LoadedScene, radius: float) -> tuple[np.ndarray, MapGeometry]:
    """Cells bool[M, M] where the robot centre can be, restricted to the largest connected region."""
    free, mapg = _collision_raster(scene.geoms, scene.bounds, SPAWN_RES, scene.mesh_colliders)
    r = int(math.ceil((radius + _CLEARANCE_EXTRA) / SPAWN_RES))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    clear = cv2.erode(free.astype(np.uint8), kernel, borderValue=0).astype(bool)
    n, comp = cv2.connectedComponents(clear.astype(np.uint8), connectivity=8)
    if n <= 1:
        raise SceneError(
            f"{scene.path}: no free floor where the robot (radius {radius:.2f} m) fits; leave open floor between "
            "furniture and walls (at least ~0.4 m wide passages)"
        )
    sizes = np.bincount(comp.ravel())[1:]
    largest = 1 + int(np.argmax(sizes))
    if sizes.max() * SPAWN_RES**2 < 0.25:
        raise SceneError(
            f"{scene.path}: largest free region is only {sizes.max() * SPAWN_RES**2:.2f} m²; need ≥ 0.25 m²"
        )
    return comp == largest, mapg


def spawn_points(scene: LoadedScene, radius: float, count: int, seed: int = 0) -> tuple[np.ndarray, int]:
    """float32[count, 2] spawn positions (padded by repetition) and how many are distinct."""
    region, mapg = free_space(scene, radius)
    ii, jj = np.nonzero(region)
    rng = np.random.default_rng(seed)
    pick = rng.permutation(len(ii))[:count]
    xy = np.stack([mapg.origin[0] + (jj[pick] + 0.5) * mapg.res, mapg.origin[1] + (ii[pick] + 0.5) * mapg.res], -1)
    n = len(pick)
    xy = np.resize(xy, (count, 2)) if n < count else xy
    return xy.astype(np.float32), n


def check_pose(scene: LoadedScene, pose, radius: float) -> None:
    """Raise SceneError if a user-given start pose collides or is not in the reachable free region."""
    region, mapg = free_space(scene, radius)
    j = int(np.floor((pose[0] - mapg.origin[0]) / mapg.res))
    i = int(np.floor((pose[1] - mapg.origin[1]) / mapg.res))
    inside = 0 <= i < mapg.size and 0 <= j < mapg.size
    if not inside or not region[i, j]:
        free, _ = _collision_raster(scene.geoms, scene.bounds, SPAWN_RES, scene.mesh_colliders)
        why = "collides with geometry" if inside and not free[i, j] else "is not in the reachable free floor"
        raise SceneError(
            f"{scene.path}: start pose (x={pose[0]:.2f}, y={pose[1]:.2f}) {why}; pick a point on open floor at least "
            f"{radius + _CLEARANCE_EXTRA:.2f} m from walls and furniture (or omit it to sample one)"
        )
