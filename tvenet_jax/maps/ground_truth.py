"""Ground-truth maps: egocentric from depth (paper IV.C.2), allocentric from scene geometry, "seen" coverage.

Label convention of allocentric ground truth: `UNKNOWN = 0`, `FREE = 1`, `OCCUPIED = 2`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from tvenet_jax.constants import CLASS_ID, OBSTACLE_HIGH_M, OBSTACLE_LOW_M
from tvenet_jax.maps.frames import EgoGeometry, MapGeometry, cell_centers
from tvenet_jax.maps.registration import ego_to_allocentric_window
from tvenet_jax.sim.geoms import (
    BOX,
    CYLINDER,
    ELLIPSOID,
    PLANE,
    SPHERE,
    SceneGeoms,
    SceneMeshes,
    aabb_half_extents,
    ellipsoid_radii,
)

UNKNOWN, FREE, OCCUPIED = 0, 1, 2
_UPRIGHT_TOL = 1e-4  # |R[2,2]| above 1 - tol: the geom's z axis is vertical (exact rotated footprint)


# ------------------------------------------------------------------------------------- ego from depth


def depth_to_body_points(depth, hfov, cam_height, cam_forward: float, rays=None):
    """Back-project planar depth float32[S, S] to body-frame points float32[S, S, 3] (camera model of
    docs/CONVENTIONS.md: ray (1, -(u + 0.5 - S/2)/f, -(v + 0.5 - S/2)/f) scaled by the planar depth).

    rays: optional float[S, S, 3] body-frame ray table of a calibrated camera (what the renderer was given,
    `core.camera.sim_ray_table`; forward > 0): each pixel's ray scaled to unit forward component, times the
    planar depth; hfov is then unused."""
    s = depth.shape[-1]
    if depth.ndim != 2 or depth.shape[0] != s:
        raise ValueError(f"depth must be a square float[S, S] image, got shape {depth.shape}")
    if rays is None:
        f = (s / 2.0) / jnp.tan(hfov / 2.0)  # hfov and cam_height may be traced (domain randomisation)
        c = (jnp.arange(s, dtype=jnp.float32) + 0.5 - s / 2.0) / f
        ry = -c[None, :]  # column u -> lateral (left positive)
        rz = -c[:, None]  # row v -> vertical (up positive)
    else:
        if rays.shape != (s, s, 3):
            raise ValueError(f"rays must be float[{s}, {s}, 3] like the depth image, got shape {rays.shape}")
        ry = rays[..., 1] / rays[..., 0]
        rz = rays[..., 2] / rays[..., 0]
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
    rays=None,
):
    """Ground-truth egocentric map float32[V, V, 2] (occupied, explored) from one planar depth image.

    depth: float32[S, S] planar depth in metres; pixels >= `far` (no hit), <= 0 or non-finite are dropped.
    A cell is occupied if some back-projected point over it has height in (low, high), explored if it is
    occupied or some point over it has height < low. Points outside the V x V window are dropped.
    smooth: OccAnt-style post-processing (3x3 dilation of obstacles, 3x3 closing of both channels,
            explored |= occupied).
    rays: the ray table of a calibrated camera (`depth_to_body_points`); None: the hfov pinhole.
    """
    v = ego.size
    pts = depth_to_body_points(depth, hfov, cam_height, cam_forward, rays).reshape(-1, 3)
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


def _footprint_params(geoms: SceneGeoms, grow: float = 0.0):
    """Per-geom horizontal footprint: (centre[G,2], axis_u[G,2], axis_v[G,2], half[G,2], is_ellipse[G], q[G,3]).

    Upright boxes use their rotated rectangle; spheres, ellipsoids (any rotation) and upright cylinders an ellipse
    x^T Q x <= 1 with Q = (q0, q1; q1, q2) (an ellipsoid's shadow: the Schur complement of its quadric, exact);
    everything else its world axis-aligned bounding box (a rectangle with axes x, y). `grow` (metres) widens
    every footprint (rectangles by `grow` per side, ellipses by `grow` on each radius).
    """
    gtype, rot, size = geoms.type, geoms.rot, geoms.size
    upright = jnp.abs(rot[:, 2, 2]) > 1.0 - _UPRIGHT_TOL
    aabb = aabb_half_extents(gtype, rot, size)
    rect_box = upright & (gtype == BOX)
    ell = (gtype == SPHERE) | (gtype == ELLIPSOID)
    disk = upright & (gtype == CYLINDER)
    ex = jnp.broadcast_to(jnp.array([1.0, 0.0], jnp.float32), (gtype.shape[0], 2))
    ey = jnp.broadcast_to(jnp.array([0.0, 1.0], jnp.float32), (gtype.shape[0], 2))
    # Columns of rot are the geom axes in the world; their xy parts span the footprint of an upright box.
    au = jnp.where(rect_box[:, None], rot[:, :2, 0], ex)
    av = jnp.where(rect_box[:, None], rot[:, :2, 1], ey)
    half = jnp.where(rect_box[:, None], size[:, :2], aabb[:, :2]) + grow
    # Ellipsoid x^T A x <= 1, A = R diag(1/r^2) R^T; its shadow on the floor: A_xy - a_xz a_xz^T / a_zz.
    radii = jnp.maximum(ellipsoid_radii(gtype, size), 1e-6)
    a = jnp.einsum("gik,gk,gjk->gij", rot, 1.0 / radii**2, rot)
    q_ell = a[:, :2, :2] - a[:, :2, 2:3] * a[:, 2:3, :2] / a[:, 2:3, 2:3]
    # grow the ellipse's semi-axes by `grow`: eigen-decompose the 2x2 form
    tr, det = q_ell[:, 0, 0] + q_ell[:, 1, 1], q_ell[:, 0, 0] * q_ell[:, 1, 1] - q_ell[:, 0, 1] ** 2
    disc = jnp.sqrt(jnp.maximum(0.25 * tr * tr - det, 0.0))
    lam1, lam2 = 0.5 * tr + disc, jnp.maximum(0.5 * tr - disc, 1e-12)
    v1 = jnp.stack([q_ell[:, 0, 1], lam1 - q_ell[:, 0, 0]], -1)
    v1 = jnp.where(jnp.abs(q_ell[:, 0, 1])[:, None] > 1e-9 * tr[:, None], v1,
                   jnp.where((q_ell[:, 0, 0] >= q_ell[:, 1, 1])[:, None], ex, ey))
    v1 = v1 / jnp.linalg.norm(v1, axis=-1, keepdims=True)
    v2 = jnp.stack([-v1[:, 1], v1[:, 0]], -1)
    l1 = 1.0 / (lam1 ** -0.5 + grow) ** 2
    l2 = 1.0 / (lam2 ** -0.5 + grow) ** 2
    q_ell = l1[:, None, None] * v1[:, :, None] * v1[:, None, :] + l2[:, None, None] * v2[:, :, None] * v2[:, None, :]
    r2 = 1.0 / (size[:, 0] + grow) ** 2
    q0 = jnp.where(ell, q_ell[:, 0, 0], r2)
    q1 = jnp.where(ell, q_ell[:, 0, 1], 0.0)
    q2 = jnp.where(ell, q_ell[:, 1, 1], r2)
    return geoms.pos[:, :2], au, av, half, ell | disk, jnp.stack([q0, q1, q2], -1)


def _inside(px, py, centre, au, av, half, is_ell, q):
    """bool[g, N]: cell centres (px, py float[N]) inside each of g footprints."""
    dx = px[None, :] - centre[:, 0:1]
    dy = py[None, :] - centre[:, 1:2]
    lu = jnp.abs(dx * au[:, 0:1] + dy * au[:, 1:2])
    lv = jnp.abs(dx * av[:, 0:1] + dy * av[:, 1:2])
    in_rect = (lu <= half[:, 0:1]) & (lv <= half[:, 1:2])
    in_ell = q[:, 0:1] * dx * dx + 2.0 * q[:, 1:2] * dx * dy + q[:, 2:3] * dy * dy <= 1.0
    return jnp.where(is_ell[:, None], in_ell, in_rect)


def _neighbours4(m):
    """bool[M, M]: cells with a 4-neighbour set in m."""
    f = jnp.zeros_like(m)
    return (
        f.at[1:].set(m[:-1]) | f.at[:-1].set(m[1:]) | f.at[:, 1:].set(m[:, :-1]) | f.at[:, :-1].set(m[:, 1:])
    )


def _flood(seed, passable):
    """bool[M, M]: the cells 4-connected to `seed` through `passable` cells (seed & passable included)."""

    def grow(out):
        for _ in range(8):  # a few steps per convergence check
            out = out | (_neighbours4(out) & passable)
        return out

    def body(c):
        out, _ = c
        new = grow(out)
        return new, jnp.any(new != out)

    start = seed & passable
    out, _ = jax.lax.while_loop(lambda c: c[1], body, (start, jnp.any(start)))
    return out


_PROBE = (1.37e-4, 2.71e-4)  # metres: triangle tests probe off the cell centre, so edges on grid lines never tie


def mesh_occupancy(mesh: SceneMeshes, px, py, low: float, high: float, chunk: int = 32):
    """bool[N]: the vertical lines through points (px, py float[N]) meet the triangles' material in (low, high).

    A line meets it when it crosses a triangle at a height in the band, or when the band lies inside a closed mesh:
    the triangles it crosses above the band wind +1 around it (net exits upwards: faces whose normal points up
    minus those pointing down, MuJoCo's counter-clockwise faces are outward) and those below the band -1 (net
    entries), so an open sheet above or below does not fill the band. Triangles are scanned `chunk` at a time:
    memory O(N * chunk), time O(N * T)."""
    t = mesh.capacity
    n_chunks = -(-t // chunk)
    pad = n_chunks * chunk - t
    vert = jnp.concatenate([mesh.vert, jnp.zeros((pad, 3, 3), mesh.vert.dtype)]).reshape(n_chunks, chunk, 3, 3)
    valid = jnp.concatenate([mesh.valid, jnp.zeros((pad,), bool)]).reshape(n_chunks, chunk)
    qx, qy = px + _PROBE[0], py + _PROBE[1]

    def body(carry, x):
        band, above, below = carry
        v, ok = x
        ax, ay, az = (v[:, 0, k][:, None] for k in range(3))
        bx, by, bz = (v[:, 1, k][:, None] for k in range(3))
        cx, cy, cz = (v[:, 2, k][:, None] for k in range(3))
        area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)  # [C, 1]: twice the signed projected area
        w0 = (bx - qx[None]) * (cy - qy[None]) - (by - qy[None]) * (cx - qx[None])  # [C, N] weight of a
        w1 = (cx - qx[None]) * (ay - qy[None]) - (cy - qy[None]) * (ax - qx[None])  # weight of b
        w2 = area - w0 - w1
        sgn = jnp.sign(area)
        inside = ok[:, None] & (jnp.abs(area) > 1e-12) & (w0 * sgn > 0) & (w1 * sgn > 0) & (w2 * sgn > 0)
        z = (w0 * az + w1 * bz + w2 * cz) / jnp.where(jnp.abs(area) > 1e-12, area, 1.0)
        band = band | jnp.any(inside & (z > low) & (z < high), axis=0)
        above = above + jnp.sum(jnp.where(inside & (z >= high), sgn, 0.0), axis=0)
        below = below - jnp.sum(jnp.where(inside & (z <= low), sgn, 0.0), axis=0)
        return (band, above, below), None

    n = px.shape[0]
    init = (jnp.zeros(n, bool), jnp.zeros(n, jnp.float32), jnp.zeros(n, jnp.float32))
    (band, above, below), _ = jax.lax.scan(body, init, (vert, valid))
    return band | ((above > 0.5) & (below > 0.5))


def floor_and_occupancy(
    geoms: SceneGeoms,
    mapg: MapGeometry,
    low: float = OBSTACLE_LOW_M,
    high: float = OBSTACLE_HIGH_M,
    chunk: int = 16,
):
    """(floor bool[M, M], occupied bool[M, M]) of one scene on `mapg` (see `allocentric_gt`)."""
    g = geoms.capacity
    n_chunks = -(-g // chunk)
    pad = n_chunks * chunk - g
    zmin, zmax = geoms.vertical_extent()
    valid = geoms.valid.astype(bool)
    is_plane = geoms.type == PLANE
    is_floor = geoms.seg == CLASS_ID["floor"]
    solid = valid & ~is_plane & (zmin < high) & (zmax > low)
    floor_fp = valid & is_floor & ~is_plane
    has_plane_floor = jnp.any(valid & is_plane)
    exact = _footprint_params(geoms)
    grown = _footprint_params(geoms, grow=mapg.res * 0.71)  # every cell a geom touches: watertight walls

    pts = cell_centers(mapg).reshape(-1, 2)

    def padded(a, fill):
        return jnp.concatenate([a, jnp.full((pad,) + a.shape[1:], fill, a.dtype)]).reshape(
            (n_chunks, chunk) + a.shape[1:]
        )

    xs = tuple(padded(a, f) for a, f in zip(exact + grown, (0.0, 0.0, 0.0, 0.0, False, 0.0) * 2, strict=True))
    xs = xs + (padded(solid, False), padded(floor_fp, False))

    def body(carry, x):
        occ, bar, flo = carry
        e, w, so, fl = x[:6], x[6:12], x[12], x[13]
        ins = _inside(pts[:, 0], pts[:, 1], *e)
        occ = occ | jnp.any(ins & so[:, None], axis=0)
        bar = bar | jnp.any(_inside(pts[:, 0], pts[:, 1], *w) & so[:, None], axis=0)
        flo = flo | jnp.any(ins & fl[:, None], axis=0)
        return (occ, bar, flo), None

    n = pts.shape[0]
    init = (jnp.zeros(n, bool), jnp.zeros(n, bool), jnp.zeros(n, bool))
    (occ, bar, flo), _ = jax.lax.scan(body, init, xs)
    m = mapg.size
    occ, bar, flo = occ.reshape(m, m), bar.reshape(m, m), flo.reshape(m, m)
    if geoms.mesh is not None:  # mesh geoms: their triangles in the band; every neighbouring cell counts as touched
        mocc = mesh_occupancy(geoms.mesh, pts[:, 0], pts[:, 1], low, high).reshape(m, m)
        occ = occ | mocc
        bar = bar | (_dilate3(mocc.astype(jnp.float32)) > 0.5)
    # A plane floor: the cells the obstacles enclose (not reachable from the map border around them); the grown
    # footprints close gaps finer than a cell, and the ring they add outside the walls is given back.
    border = jnp.zeros((m, m), bool).at[0].set(True).at[-1].set(True).at[:, 0].set(True).at[:, -1].set(True)
    outside = _flood(border & has_plane_floor, ~bar)
    inside = ~outside & ~(_neighbours4(outside) & ~occ)
    # the enclosed floor: the open cells no geometry touches and the geometry connected to them (walls, furniture) -
    # not a stray geom outside, nor a lone wall that encloses nothing
    region = _flood(inside & ~bar, inside)
    flo = flo | (has_plane_floor & region)
    return flo, occ


def allocentric_gt(
    geoms: SceneGeoms,
    mapg: MapGeometry,
    low: float = OBSTACLE_LOW_M,
    high: float = OBSTACLE_HIGH_M,
    chunk: int = 16,
):
    """Ground-truth labels uint8[M, M] (UNKNOWN / FREE / OCCUPIED) of one scene.

    Occupied: the cell centre lies in the horizontal footprint of a valid, non-plane geom whose vertical
    extent overlaps (low, high), or a mesh has material in (low, high) over it (`mesh_occupancy`).
    Free: not occupied and on the navigable floor: inside a floor box's footprint
    (class `floor`: `sim.structure`), or, with a plane floor, enclosed by obstacles (not 4-connected to the map's
    border through unoccupied cells; every cell an obstacle touches counts for that, so sub-cell gaps do not leak).
    Geoms are processed `chunk` at a time under `lax.scan`, so memory is O(M^2 * chunk).
    """
    flo, occ = floor_and_occupancy(geoms, mapg, low, high, chunk)
    return jnp.where(occ, OCCUPIED, jnp.where(flo, FREE, UNKNOWN)).astype(jnp.uint8)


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
