import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tvenet_jax.constants import CLASS_ID
from tvenet_jax.maps.frames import EgoGeometry, MapGeometry
from tvenet_jax.maps.ground_truth import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    allocentric_gt,
    depth_to_body_points,
    ego_map_from_depth,
    update_seen,
)
from tvenet_jax.sim.geoms import BOX, CYLINDER, PLANE, SPHERE, empty_geoms

S, HFOV, CAM_H, CAM_F, FAR = 64, math.pi / 2, 0.21, 0.05, 10.0
EGO = EgoGeometry(64, 0.05)


def _ray_z():
    f = (S / 2) / math.tan(HFOV / 2)
    return -(np.arange(S) + 0.5 - S / 2) / f  # vertical ray component per image row


def _floor_depth():
    rz = _ray_z()[:, None]
    with np.errstate(divide="ignore"):
        t = np.where(rz < 0, CAM_H / -rz, FAR)
    return np.broadcast_to(np.minimum(t, FAR), (S, S)).astype(np.float32)


def _ego(depth, **kw):
    fn = jax.jit(functools.partial(
        ego_map_from_depth, hfov=HFOV, cam_height=CAM_H, cam_forward=CAM_F, ego=EGO, far=FAR, **kw
    ))
    return np.asarray(fn(jnp.asarray(depth)))


def test_back_projection_camera_model():
    depth = np.full((S, S), 2.0, np.float32)
    pts = np.asarray(depth_to_body_points(jnp.asarray(depth), HFOV, CAM_H, CAM_F))
    f = S / 2
    # pixel (v, u) = (0, 0): ray (1, -(0.5 - 32)/f, -(0.5 - 32)/f) -> up and to the left
    np.testing.assert_allclose(pts[0, 0], [CAM_F + 2.0, 2.0 * 31.5 / f, CAM_H + 2.0 * 31.5 / f], rtol=1e-6)
    np.testing.assert_allclose(
        pts[S - 1, S - 1], [CAM_F + 2.0, -2.0 * 31.5 / f, CAM_H - 2.0 * 31.5 / f], rtol=1e-6
    )


def test_wall_and_floor():
    wall_x = 1.01  # body-frame x of a fronto-parallel wall: inside ego row floor(64 - 20.2) = 43
    depth = np.minimum(_floor_depth(), wall_x - CAM_F)  # planar depth of a fronto-parallel wall is constant
    m = _ego(depth)
    occ, exp = m[..., 0] > 0.5, m[..., 1] > 0.5
    rows, cols = np.nonzero(occ)
    assert set(rows) == {43}
    # wall seen laterally over |y| <= 0.96 * 31.5/32 = 0.945 m -> columns floor(32 -+ 18.9) = 13 .. 50
    np.testing.assert_array_equal(np.unique(cols), np.arange(13, 51))
    free = exp & ~occ
    assert free.any() and np.nonzero(free)[0].min() > 43  # free only before the wall
    assert free[52, 32]  # x = 0.5876 m straight ahead
    assert not exp[:43].any()  # nothing seen behind the wall
    assert not exp[59:].any()  # nearest visible floor at x = 0.05 + 0.21 * 32/31.5 = 0.263 m (row 58)
    assert exp[58, 32]
    assert np.all(exp[occ])


def test_floor_only_and_no_hit():
    m = _ego(_floor_depth())
    assert m[..., 0].max() == 0.0 and m[..., 1].sum() > 100
    assert _ego(np.full((S, S), FAR, np.float32)).max() == 0.0


def test_ceiling_and_points_above_high_are_not_explored():
    # A wall 2.55 m ahead seen only above 1.5 m: neither occupied nor explored.
    depth = np.full((S, S), FAR, np.float32)
    rz = _ray_z()
    rows = CAM_H + 2.5 * rz > 1.5
    depth[rows] = 2.5
    assert rows.any()
    assert _ego(depth).max() == 0.0


def test_smooth_dilates_obstacles():
    depth = np.full((S, S), FAR, np.float32)
    depth[20, 32] = 1.0  # one wall pixel at height 0.21 + 11.5/32 = 0.57 m
    raw, sm = _ego(depth), _ego(depth, smooth=True)
    (i,), (j,) = np.nonzero(raw[..., 0])
    assert raw[..., 0].sum() == 1
    expect = np.zeros((64, 64), bool)
    expect[i - 1 : i + 2, j - 1 : j + 2] = True
    np.testing.assert_array_equal(sm[..., 0] > 0.5, expect)
    np.testing.assert_array_equal(sm[..., 1] > 0.5, expect)


# ------------------------------------------------------------------------------------------ allocentric


def _rot_z(yaw):
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], np.float32)


def _rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], np.float32)


class _Scene:
    def __init__(self, capacity=16):
        self.g = empty_geoms(capacity)
        self.n = 0

    def add(self, gtype, pos, size, seg="clutter", rot=None, valid=True):
        k = self.n
        self.g.type[k] = gtype
        self.g.pos[k] = pos
        self.g.size[k] = size
        self.g.rot[k] = np.eye(3) if rot is None else rot
        self.g.seg[k] = CLASS_ID[seg]
        self.g.valid[k] = valid
        self.n += 1


MAPG = MapGeometry(40, 0.05, (0.0, 0.0))
_gt = jax.jit(functools.partial(allocentric_gt, mapg=MAPG, chunk=4))


def _centres():
    c = (np.arange(40) + 0.5) * 0.05
    return np.meshgrid(c, c, indexing="xy")  # X[i, j] = x of column j, Y[i, j] = y of row i


def _in_convex(px, py, corners):
    """Point-in-convex-polygon by cross products (independent of the footprint code)."""
    inside = np.ones(px.shape, bool)
    sign = None
    for k in range(len(corners)):
        (ax, ay), (bx, by) = corners[k], corners[(k + 1) % len(corners)]
        cross = (bx - ax) * (py - ay) - (by - ay) * (px - ax)
        s = cross >= 0
        sign = s if sign is None else sign
        inside &= s == sign
    return inside


def test_allocentric_boxes_heights_and_rotation():
    sc = _Scene()
    sc.add(BOX, (0.9, 1.0, -0.05), (0.9, 1.0, 0.05), seg="floor")  # floor x in [0, 1.8], y in [0, 2]
    sc.add(BOX, (0.5, 0.5, 0.4), (0.1, 0.15, 0.4))  # obstacle x [0.4, 0.6], y [0.35, 0.65]
    sc.add(BOX, (1.5, 0.5, 0.05), (0.1, 0.1, 0.05), seg="rug")  # low box, top at 0.1 m -> free
    sc.add(BOX, (0.5, 1.5, 0.7), (0.2, 0.2, 0.02), seg="table")  # table top at 0.7 m
    sc.add(BOX, (1.2, 1.5, 0.5), (0.3, 0.05, 0.5), rot=_rot_z(math.pi / 4))  # yaw-rotated thin box
    sc.add(BOX, (0.5, 1.0, 2.6), (0.3, 0.3, 0.05), seg="ceiling")  # above the band
    sc.add(BOX, (1.0, 0.2, 0.5), (0.1, 0.1, 0.5), valid=False)  # unused slot
    labels = np.asarray(_gt(sc.g))
    assert labels.dtype == np.uint8 and labels.shape == (40, 40)
    X, Y = _centres()

    box = (np.abs(X - 0.5) <= 0.1) & (np.abs(Y - 0.5) <= 0.15)
    assert box.sum() == 4 * 6
    np.testing.assert_array_equal(np.nonzero(box[:, 9])[0], np.arange(7, 13))  # rows 7..12, cols 8..11
    table = (np.abs(X - 0.5) <= 0.2) & (np.abs(Y - 1.5) <= 0.2)
    u = np.array([math.cos(math.pi / 4), math.sin(math.pi / 4)])
    v = np.array([-u[1], u[0]])
    c = np.array([1.2, 1.5])
    corners = [c + a * 0.3 * u + b * 0.05 * v for a, b in ((1, 1), (-1, 1), (-1, -1), (1, -1))]
    rotated = _in_convex(X, Y, corners)
    expect_occ = box | table | rotated
    np.testing.assert_array_equal(labels == OCCUPIED, expect_occ)
    floor = X <= 1.8
    np.testing.assert_array_equal(labels == FREE, floor & ~expect_occ)
    np.testing.assert_array_equal(labels == UNKNOWN, ~floor & ~expect_occ)
    # the rotated footprint is not its bounding box: a cell inside the AABB but off the diagonal stays free
    assert labels[30, 26] == FREE and labels[32, 26] == OCCUPIED  # x=1.325: y=1.525 off, y=1.625 on the bar
    assert labels[10, 30] == FREE  # under the low box


def test_allocentric_cylinder_sphere_tilted_and_plane_floor():
    sc = _Scene()
    sc.add(PLANE, (1.0, 1.0, 0.0), (0.0, 0.0, 1.0), seg="floor")
    for pos, size in (((1.0, 0.1, 1.0), (1.0, 0.1, 1.0)), ((1.0, 1.9, 1.0), (1.0, 0.1, 1.0)),
                      ((0.1, 1.0, 1.0), (0.1, 1.0, 1.0)), ((1.9, 1.0, 1.0), (0.1, 1.0, 1.0))):
        sc.add(BOX, pos, size, seg="wall")  # walls enclose x, y in [0, 2] (outer), [0.2, 1.8] (inner)
    sc.add(CYLINDER, (0.6, 0.6, 0.3), (0.12, 0.3, 0.0))
    sc.add(SPHERE, (1.4, 0.6, 1.6), (0.2, 0.0, 0.0))  # spans z [1.4, 1.8]: overlaps the band
    sc.add(BOX, (1.0, 1.4, 0.5), (0.2, 0.05, 0.05), rot=_rot_x(math.pi / 4))  # tilted: AABB footprint
    small = MapGeometry(48, 0.05, (-0.2, -0.2))  # map x, y in [-0.2, 2.2]
    labels = np.asarray(jax.jit(functools.partial(allocentric_gt, mapg=small))(sc.g))
    c = (np.arange(48) + 0.5) * 0.05 - 0.2
    X, Y = np.meshgrid(c, c, indexing="xy")
    walls = ((X >= 0) & (X <= 2) & (Y >= 0) & (Y <= 2)) & ~((X > 0.2) & (X < 1.8) & (Y > 0.2) & (Y < 1.8))
    cyl = (X - 0.6) ** 2 + (Y - 0.6) ** 2 <= 0.12**2
    sph = (X - 1.4) ** 2 + (Y - 0.6) ** 2 <= 0.2**2
    half_y = 0.05 * math.cos(math.pi / 4) + 0.05 * math.sin(math.pi / 4)
    tilted = (np.abs(X - 1.0) <= 0.2) & (np.abs(Y - 1.4) <= half_y)
    occ = walls | cyl | sph | tilted
    np.testing.assert_array_equal(labels == OCCUPIED, occ)
    inside = (X >= 0) & (X <= 2) & (Y >= 0) & (Y <= 2)
    np.testing.assert_array_equal(labels == FREE, inside & ~occ)
    assert cyl.sum() > 10 and sph.sum() > 40 and tilted.sum() > 10


def test_allocentric_large_map_jits():
    sc = _Scene(256)
    sc.add(BOX, (0.0, 0.0, -0.05), (10.0, 10.0, 0.05), seg="floor")
    sc.add(BOX, (1.0, 2.0, 0.5), (0.5, 0.5, 0.5))
    mapg = MapGeometry.centered(480, 0.05, (0.0, 0.0))
    labels = np.asarray(jax.jit(functools.partial(allocentric_gt, mapg=mapg))(sc.g))
    assert (labels == OCCUPIED).sum() == 20 * 20
    assert (labels == FREE).sum() == 400 * 400 - 400


# ------------------------------------------------------------------------------------------ seen map


def test_update_seen_registers_with_true_pose():
    ego = EgoGeometry(8, 0.05)
    gt = np.zeros((8, 8, 2), np.float32)
    gt[2, 5, 1] = 1.0
    gt[7, 0, :] = 1.0
    mapg = MapGeometry(40, 0.05, (0.0, 0.0))
    pose = jnp.array([20 * 0.05, 20 * 0.05, 0.0])  # at a cell corner: ego cells align with map cells
    upd = jax.jit(functools.partial(update_seen, mapg=mapg, ego=ego))
    seen = upd(jnp.zeros((40, 40), bool), gt, pose)
    assert seen.dtype == jnp.bool_
    # yaw 0: ego (i, j) -> global (20 + V/2 - j - 1, 20 + V - i - 1)
    np.testing.assert_array_equal(np.argwhere(np.asarray(seen)), [[18, 25], [23, 20]])
    seen2 = upd(seen.astype(jnp.float32), gt, pose.at[0].add(0.05))
    assert seen2.dtype == jnp.float32 and int(seen2.sum()) == 4


@pytest.mark.parametrize("bad", [np.zeros((S, S + 1), np.float32), np.zeros((S,), np.float32)])
def test_bad_depth_shape(bad):
    with pytest.raises(ValueError, match="depth"):
        ego_map_from_depth(jnp.asarray(bad), HFOV, CAM_H, CAM_F, EGO)
