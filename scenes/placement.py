"""Placing catalogue items in one room without overlaps, clear of doorways, keeping the free floor connected.

A `RoomSpace` holds the room interior, door keep-out zones, the footprints placed so far and a 5 cm
occupancy grid. A candidate footprint is accepted when it lies inside the interior, overlaps no placed
footprint (rugs only check other rugs) or keep-out zone, keeps the furniture fill below the cap, and the
room's free space -- shrunk by half the minimum passage width -- stays one region that links every doorway.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from scenes.catalogue import Item
from scenes.layout import Opening, Rect
from scenes.spec import rect_corners

Poly = np.ndarray  # float[N, 2] convex polygon, counter-clockwise
MIN_REACHABLE = 0.9  # share of the room's (shrunk) free space that must stay in the doorways' region


def _aabb(p: Poly) -> tuple[float, float, float, float]:
    return float(p[:, 0].min()), float(p[:, 1].min()), float(p[:, 0].max()), float(p[:, 1].max())


def convex_overlap(p: Poly, q: Poly) -> bool:
    """True when two convex polygons share interior (separating-axis test; touching is not overlap)."""
    for poly in (p, q):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.stack([-edges[:, 1], edges[:, 0]], axis=1)
        pp, qq = p @ normals.T, q @ normals.T
        if np.any((pp.max(0) <= qq.min(0) + 1e-9) | (qq.max(0) <= pp.min(0) + 1e-9)):
            return False
    return True


@dataclass
class Footprint:
    poly: Poly
    box: tuple[float, float, float, float]


def footprint(x: float, y: float, yaw: float, half: tuple[float, float]) -> Footprint:
    poly = np.asarray(rect_corners(x, y, half[0], half[1], yaw))
    return Footprint(poly, _aabb(poly))


def _hits(a: Footprint, others: list[Footprint]) -> bool:
    ax0, ay0, ax1, ay1 = a.box
    for b in others:
        bx0, by0, bx1, by1 = b.box
        if ax0 < bx1 and bx0 < ax1 and ay0 < by1 and by0 < ay1 and convex_overlap(a.poly, b.poly):
            return True
    return False


@dataclass
class RoomSpace:
    """Placement state of one room (mutable while furnishing)."""

    inner: Rect
    keepouts: list[Footprint]
    anchors: list[tuple[int, int]]
    res: float
    kernel: np.ndarray
    occ: np.ndarray
    max_fill_area: float
    placed: list[Footprint] = field(default_factory=list)
    rugs: list[Footprint] = field(default_factory=list)
    filled: float = 0.0

    def cell(self, x: float, y: float) -> tuple[int, int]:
        """(row, col) of the grid cell containing (x, y); rows grow with y."""
        r = int((y - self.inner.y0) / self.res)
        c = int((x - self.inner.x0) / self.res)
        return min(max(r, 0), self.occ.shape[0] - 1), min(max(c, 0), self.occ.shape[1] - 1)

    def _raster(self, fp: Footprint, occ: np.ndarray) -> None:
        pts = (fp.poly - (self.inner.x0, self.inner.y0)) / self.res
        cv2.fillConvexPoly(occ, np.round(pts * 16).astype(np.int32), 1, lineType=cv2.LINE_8, shift=4)

    def _connected(self, occ: np.ndarray) -> bool:
        free = (cv2.dilate(occ, self.kernel) == 0).astype(np.uint8)
        n, labels = cv2.connectedComponents(free, connectivity=4)
        if n <= 1:
            return False
        sizes = np.bincount(labels.ravel(), minlength=n)
        sizes[0] = 0
        if self.anchors:
            ids = {int(labels[r, c]) for r, c in self.anchors}
            if len(ids) != 1 or 0 in ids:
                return False
            main = ids.pop()
        else:
            main = int(np.argmax(sizes))
        return sizes[main] >= MIN_REACHABLE * sizes.sum()

    def fits(self, fp: Footprint, item: Item, probe: Footprint | None = None) -> bool:
        """Whether `item` can go at footprint `fp`; `probe` (default fp) is tested against other items."""
        probe = probe or fp
        x0, y0, x1, y1 = fp.box
        r = self.inner
        if x0 < r.x0 - 1e-9 or y0 < r.y0 - 1e-9 or x1 > r.x1 + 1e-9 or y1 > r.y1 + 1e-9:
            return False
        if not item.blocks:
            return not _hits(fp, self.rugs)
        if (
            self.filled + item.area > self.max_fill_area
            or _hits(probe, self.placed)
            or _hits(fp, self.keepouts)
        ):
            return False
        occ = self.occ.copy()
        self._raster(fp, occ)
        return self._connected(occ)

    def commit(self, fp: Footprint, item: Item) -> None:
        if not item.blocks:
            self.rugs.append(fp)
            return
        self.placed.append(fp)
        self.filled += item.area
        self._raster(fp, self.occ)


def make_space(
    room: Rect,
    openings: list[Opening],
    wall_thickness: float,
    door_clearance: float,
    min_passage: float,
    max_fill: float,
    res: float = 0.05,
) -> RoomSpace:
    """Placement state of an empty room; `openings` are the doorways in its walls."""
    t = 0.5 * wall_thickness + 0.01
    inner = Rect(room.x0 + t, room.y0 + t, room.x1 - t, room.y1 - t)
    shape = (max(1, int(math.ceil(inner.h / res))), max(1, int(math.ceil(inner.w / res))))
    rad = max(1, int(round(0.5 * min_passage / res)))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * rad + 1, 2 * rad + 1))
    space = RoomSpace(inner, [], [], res, kernel, np.zeros(shape, np.uint8), max_fill * inner.area)
    depth = 0.5 * wall_thickness + door_clearance
    probe = 0.5 * wall_thickness + 0.5 * min_passage + 2 * res
    for o in openings:
        along = 0.5 * o.width + door_clearance
        if o.axis == "x":
            space.keepouts.append(footprint(o.x, o.y, 0.0, (along, depth)))
            inside = 1.0 if o.y <= room.y0 + 1e-6 else -1.0
            space.anchors.append(space.cell(o.x, o.y + inside * probe))
        else:
            space.keepouts.append(footprint(o.x, o.y, 0.0, (depth, along)))
            inside = 1.0 if o.x <= room.x0 + 1e-6 else -1.0
            space.anchors.append(space.cell(o.x + inside * probe, o.y))
    return space


# Yaw putting an item's back (local -y) against the south, north, west, east wall.
_WALL_YAW = {"S": 0.0, "N": math.pi, "W": -0.5 * math.pi, "E": 0.5 * math.pi}


def sample_pose(
    rng: np.random.Generator, item: Item, space: RoomSpace, placement: str | None = None
) -> tuple[float, float, float]:
    """A candidate (x, y, yaw) for `item` in the room, following its placement style."""
    r = space.inner
    hx, hy = item.half
    placement = placement or item.placement
    if placement in ("wall", "corner"):
        side = "SNWE"[int(rng.choice(4, p=np.array([r.w, r.w, r.h, r.h]) / (2 * (r.w + r.h))))]
        gap = 0.0 if item.kind == "wall_shelf" else float(rng.uniform(0.0, 0.03))
        lo_x, hi_x = r.x0 + hx, r.x1 - hx
        lo_y, hi_y = r.y0 + hx, r.y1 - hx
        if side in "SN":
            lo, hi = lo_x, hi_x
        else:
            lo, hi = lo_y, hi_y
        if hi < lo:
            return math.nan, math.nan, 0.0
        if placement == "corner":
            t = lo + gap if rng.random() < 0.5 else hi - gap
        else:
            t = float(rng.uniform(lo, hi))
        if side == "S":
            return t, r.y0 + hy + gap, _WALL_YAW[side]
        if side == "N":
            return t, r.y1 - hy - gap, _WALL_YAW[side]
        if side == "W":
            return r.x0 + hy + gap, t, _WALL_YAW[side]
        return r.x1 - hy - gap, t, _WALL_YAW[side]
    if placement == "centre":
        yaw = 0.5 * math.pi * int(rng.integers(2)) + (
            float(rng.normal(0, 0.05)) if rng.random() < 0.3 else 0.0
        )
        cx, cy = 0.5 * (r.x0 + r.x1), 0.5 * (r.y0 + r.y1)
        return cx + float(rng.normal(0, 0.15 * r.w)), cy + float(rng.normal(0, 0.15 * r.h)), yaw
    rad = math.hypot(hx, hy)
    return (
        float(rng.uniform(r.x0 + rad, r.x1 - rad)),
        float(rng.uniform(r.y0 + rad, r.y1 - rad)),
        float(rng.uniform(-math.pi, math.pi)),
    )


def try_place(
    rng: np.random.Generator,
    item: Item,
    space: RoomSpace,
    tries: int,
    spacing: float = 0.0,
    placement: str | None = None,
) -> tuple[float, float, float] | None:
    """Sample up to `tries` poses; commit and return the first that fits, `spacing` m clear of other items."""
    for _ in range(tries):
        x, y, yaw = sample_pose(rng, item, space, placement)
        if math.isnan(x) or math.isnan(y):
            continue
        fp = footprint(x, y, yaw, item.half)
        probe = footprint(x, y, yaw, (item.half[0] + spacing, item.half[1] + spacing)) if spacing > 0 else fp
        if space.fits(fp, item, probe):
            space.commit(fp, item)
            return x, y, yaw
    return None


def try_place_at(item: Item, space: RoomSpace, x: float, y: float, yaw: float) -> bool:
    """Commit `item` at exactly this pose if it fits."""
    fp = footprint(x, y, yaw, item.half)
    if space.fits(fp, item):
        space.commit(fp, item)
        return True
    return False
