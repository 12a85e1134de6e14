"""Ground-truth maps: egocentric from depth (paper IV.C.2), allocentric from scene geometry, "seen" coverage.

Label convention of allocentric ground truth: `UNKNOWN = 0`, `FREE = 1`, `OCCUPIED = 2`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from tvenet_jax.constants import CLASS_ID, OBSTACLE_HIGH_M, OBSTACLE_LOW_M
from tvenet_jax.maps.frames import EgoGeometry, MapGeometry, cell_centers
from tvenet_jax.maps.registration import ego_to_allocentric_window
from tvenet_jax.sim.geoms import BOX, CYLINDER, PLANE, SPHERE, SceneGeoms, aabb_half_extents

UNKNOWN, FREE, OCCUPIED = 0, 1, 2
_UPRIGHT_TOL = 1e-4  # |R[2,2]| above 1 - tol: the geom's z axis is vertical (exact rotated footprint)


# ------------------------------------------------------------------------------------- ego from depth


def depth_to_body_points(depth, hfov, cam_height, cam_forward: float):
    """Back-project planar depth float32[S, S] to body-frame points float32[S, S, 3] (camera model of
    docs/CONVENTIONS.md: ray (1, -(u + 0.5 - S/2)/f, -(v + 0.5 - S/2)/f) scaled by the planar depth)."""
    s = depth.shape[-1]
    if depth.ndim != 2 or depth.shape[0] != s:
        raise ValueError(f"depth must be a square float[S, S] image, got shape {depth.shape}")
    f = (s / 2.0) / jnp.tan(hfov / 2.0)  # hfov and cam_height may be traced (domain randomisation)
    c = (jnp.arange(s, dtype=jnp.float32) + 0.5 - s / 2.0) / f
    ry = -c[None, :]  # column u -> lateral (left positive)
    rz = -c[:, None]  # row v -> vertical (up positive)
    x = cam_forward + depth
    y = depth * ry
    z = cam_height + depth * rz
    return jnp.stack([x, jnp.broadcast_to(y, depth.shape), z], axis=-1)


def _dilate3(m):
    return jax.lax.reduce_window(m, -jnp.inf, jax.lax.max, (3, 3), (1, 1), "SAME")


def _erode3(m):
    return jax.lax.reduce_window(m, jnp.inf, jax.lax.min, (3, 3), (1, 1), "SAME")


def ego_map_from_depth(
    depth,
    hfov: float,
    cam_height: float,
    cam_forward: float,
    ego: EgoGeometry,
    low: float = OBSTACLE_LOW_M,
    high: float = OBSTACLE_HIGH_M,
    far: float = 10.0,
    smooth: bool = False,
):
    """Ground-truth egocentric map float32[V, V, 2] (occupied, explored) from one planar depth image.

    depth: float32[S, S] planar depth in metres; pixels >= `far` (no hit), <= 0 or non-finite are dropped.
    A cell is occupied if some back-projected point over it has height in (low, high), explored if it is
    occupied or some point over it has height < low. Points outside the V x V window are dropped.
    smooth: OccAnt-style post-processing (3x3 dilation of obstacles, 3x3 closing of both channels,
            explored |= occupied).
    """
    v = ego.size
    pts = depth_to_body_points(depth, hfov, cam_height, cam_forward).reshape(-1, 3)
    d = depth.reshape(-1)
    hit = (d > 0) & (d < far)
    i = jnp.floor(v - pts[:, 0] / ego.res).astype(jnp.int32)
    j = jnp.floor(v / 2 - pts[:, 1] / ego.res).astype(jnp.int32)
    inside = hit & (i >= 0) & (i < v) & (j >= 0) & (j < v)
    z = pts[:, 2]
    occ = inside & (z > low) & (z < high)
    free = inside & (z < low)
    flat = jnp.where(inside, i * v + j, v * v)  # out-of-window points land in a dump slot
    occ_map = jnp.zeros(v * v + 1, jnp.float32).at[flat].max(occ.astype(jnp.float32))[: v * v]
    exp_map = jnp.zeros(v * v + 1, jnp.float32).at[flat].max((occ | free).astype(jnp.float32))[: v * v]
    ego_map = jnp.stack([occ_map.reshape(v, v), exp_map.reshape(v, v)], axis=-1)
    return smooth_ego_map(ego_map) if smooth else ego_map


def smooth_ego_map(ego_map):
    """OccAnt's post-processing of a ground-truth ego map float32[V, V, 2]: 3x3 dilation of obstacles, 3x3 closing
    of both channels, explored |= occupied."""
    occ_map = _dilate3(ego_map[..., 0])
    occ_map = _erode3(_dilate3(occ_map))
    exp_map = jnp.maximum(_erode3(_dilate3(ego_map[..., 1])), occ_map)
    return jnp.stack([occ_map, exp_map], axis=-1)


# ------------------------------------------------------------------------------ allocentric from geoms


def _footprint_params(geoms: SceneGeoms):
    """Per-geom horizontal footprint: (centre[G,2], axis_u[G,2], axis_v[G,2], half[G,2], is_disk[G], r2[G]).

    Upright boxes use their rotated rectangle, spheres and upright cylinders a disk, everything else its
    world axis-aligned bounding box (a rectangle with axes x, y).
    """
    gtype, rot, size = geoms.type, geoms.rot, geoms.size
    upright = jnp.abs(rot[:, 2, 2]) > 1.0 - _UPRIGHT_TOL
    aabb = aabb_half_extents(gtype, rot, size)
    rect_box = upright & (gtype == BOX)
    disk = (gtype == SPHERE) | (upright & (gtype == CYLINDER))
    ex = jnp.broadcast_to(jnp.array([1.0, 0.0], jnp.float32), (gtype.shape[0], 2))
    ey = jnp.broadcast_to(jnp.array([0.0, 1.0], jnp.float32), (gtype.shape[0], 2))
    # Columns of rot are the geom axes in the world; their xy parts span the footprint of an upright box.
    au = jnp.where(rect_box[:, None], rot[:, :2, 0], ex)
    av = jnp.where(rect_box[:, None], rot[:, :2, 1], ey)
    half = jnp.where(rect_box[:, None], size[:, :2], aabb[:, :2])
    r2 = jnp.where(disk, size[:, 0] ** 2, 0.0)
    return geoms.pos[:, :2], au, av, half, disk, r2


def _inside(px, py, centre, au, av, half, disk, r2):
    """bool[g, N]: cell centres (px, py float[N]) inside each of g footprints."""
    dx = px[None, :] - centre[:, 0:1]
    dy = py[None, :] - centre[:, 1:2]
    lu = jnp.abs(dx * au[:, 0:1] + dy * au[:, 1:2])
    lv = jnp.abs(dx * av[:, 0:1] + dy * av[:, 1:2])
    in_rect = (lu <= half[:, 0:1]) & (lv <= half[:, 1:2])
    in_disk = dx * dx + dy * dy <= r2[:, None]
    return jnp.where(disk[:, None], in_disk, in_rect)


def allocentric_gt(
    geoms: SceneGeoms,
    mapg: MapGeometry,
    low: float = OBSTACLE_LOW_M,
    high: float = OBSTACLE_HIGH_M,
    chunk: int = 16,
):
    """Ground-truth labels uint8[M, M] (UNKNOWN / FREE / OCCUPIED) of one scene.

    Occupied: the cell centre lies in the horizontal footprint of a valid, non-plane geom whose vertical
    extent overlaps (low, high). Free: not occupied and inside a floor footprint (class `floor` boxes; for a
    `plane` floor, or any valid plane, the xy bounding box of the wall geoms). Geoms are processed `chunk` at
    a time under `lax.scan`, so memory is O(M^2 * chunk).
    """
    g = geoms.capacity
    n_chunks = -(-g // chunk)
    pad = n_chunks * chunk - g
    zmin, zmax = geoms.vertical_extent()
    valid = geoms.valid.astype(bool)
    is_plane = geoms.type == PLANE
    is_floor = geoms.seg == CLASS_ID["floor"]
    solid = valid & ~is_plane & (zmin < high) & (zmax > low)
    floor_fp = valid & is_floor & ~is_plane
    centre, au, av, half, disk, r2 = _footprint_params(geoms)

    # Plane floors: the navigable area is the xy bounding box of the walls.
    aabb = aabb_half_extents(geoms.type, geoms.rot, geoms.size)
    walls = valid & (geoms.seg == CLASS_ID["wall"])
    lo = jnp.min(jnp.where(walls[:, None], geoms.pos[:, :2] - aabb[:, :2], jnp.inf), axis=0)
    hi = jnp.max(jnp.where(walls[:, None], geoms.pos[:, :2] + aabb[:, :2], -jnp.inf), axis=0)
    has_plane_floor = jnp.any(valid & is_plane)

    pts = cell_centers(mapg).reshape(-1, 2)

    def padded(a, fill):
        return jnp.concatenate([a, jnp.full((pad,) + a.shape[1:], fill, a.dtype)]).reshape(
            (n_chunks, chunk) + a.shape[1:]
        )

    xs = (
        padded(centre, 0.0), padded(au, 0.0), padded(av, 0.0), padded(half, 0.0), padded(disk, False),
        padded(r2, 0.0), padded(solid, False), padded(floor_fp, False),
    )

    def body(carry, x):
        occ, flo = carry
        c, u, w, h, dk, rr, so, fl = x
        ins = _inside(pts[:, 0], pts[:, 1], c, u, w, h, dk, rr)
        occ = occ | jnp.any(ins & so[:, None], axis=0)
        flo = flo | jnp.any(ins & fl[:, None], axis=0)
        return (occ, flo), None

    n = pts.shape[0]
    (occ, flo), _ = jax.lax.scan(body, (jnp.zeros(n, bool), jnp.zeros(n, bool)), xs)
    in_walls = jnp.all((pts >= lo[None]) & (pts <= hi[None]), axis=1)
    flo = flo | (has_plane_floor & in_walls)
    labels = jnp.where(occ, OCCUPIED, jnp.where(flo, FREE, UNKNOWN)).astype(jnp.uint8)
    return labels.reshape(mapg.size, mapg.size)


# ------------------------------------------------------------------------------------------ coverage


def update_seen(seen, ego_gt, true_pose, mapg: MapGeometry, ego: EgoGeometry, window: int | None = None):
    """Add the explored cells of a ground-truth ego map float[V, V, 2], registered with the TRUE pose, to the
    episode's ground-truth "seen so far" map seen bool/float[M, M] (same dtype returned)."""
    w = ego.window if window is None else window
    win, (i0, j0) = ego_to_allocentric_window(ego_gt[..., 1:2], true_pose, mapg, ego, w)
    new = win[..., 0] > 0.5
    old = jax.lax.dynamic_slice(seen, (i0, j0), (w, w))
    merged = (old.astype(bool) | new).astype(seen.dtype)
    return jax.lax.dynamic_update_slice(seen, merged, (i0, j0))
