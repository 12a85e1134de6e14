"""Apartment floor plans: axis-aligned rooms tiling a rectangle, doorways on shared walls, wall segments.

Two plan families: a binary space partition (any room count) and, for >= 4 rooms, a corridor with rooms on
both sides and an optional end room. Doors are placed on a random spanning tree of the room adjacency graph
(corridor edges first) plus a few extra edges, so every room is reachable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scenes.config import GenConfig

EPS = 1e-6


@dataclass(frozen=True)
class Rect:
    x0: float
    y0: float
    x1: float
    y1: float

    @property
    def w(self) -> float:
        return self.x1 - self.x0

    @property
    def h(self) -> float:
        return self.y1 - self.y0

    @property
    def area(self) -> float:
        return self.w * self.h


@dataclass(frozen=True)
class Opening:
    """Door opening centred at (x, y) on a wall line; axis 'x' means the wall runs along x."""

    x: float
    y: float
    axis: str
    width: float
    rooms: tuple[int, int]


@dataclass(frozen=True)
class Plan:
    rooms: tuple[Rect, ...]
    kinds: tuple[str, ...]
    openings: tuple[Opening, ...]


def target_area(rng: np.random.Generator, n: int, cfg: GenConfig) -> float:
    lo = max(cfg.min_area, n * cfg.room_area[0])
    hi = min(cfg.max_area, n * cfg.room_area[1])
    if lo > hi:
        lo = hi = min(max(n * cfg.room_area[0], cfg.min_area), cfg.max_area)
    return float(rng.uniform(lo, hi))


def _bsp(rng, n: int, area: float, cfg: GenConfig) -> list[Rect] | None:
    aspect = rng.uniform(1.0, 1.7)
    w = math.sqrt(area * aspect)
    leaves = [Rect(0.0, 0.0, w, area / w)]
    m = cfg.min_room_side
    while len(leaves) < n:
        order = sorted(range(len(leaves)), key=lambda i: -leaves[i].area)
        for i in order:
            r = leaves[i]
            along_x = r.w >= r.h
            side = r.w if along_x else r.h
            if side >= 2 * m:
                f = rng.uniform(max(0.35, m / side), min(0.65, 1 - m / side))
                if along_x:
                    c = r.x0 + f * r.w
                    parts = [Rect(r.x0, r.y0, c, r.y1), Rect(c, r.y0, r.x1, r.y1)]
                else:
                    c = r.y0 + f * r.h
                    parts = [Rect(r.x0, r.y0, r.x1, c), Rect(r.x0, c, r.x1, r.y1)]
                leaves[i : i + 1] = parts
                break
        else:
            return None
    return leaves


def _split_widths(rng, total: float, k: int, m: float) -> list[float]:
    spare = total - k * m
    return list(m + spare * rng.dirichlet(np.full(k, 3.0)))


def _corridor(rng, n: int, area: float, cfg: GenConfig) -> tuple[list[Rect], int] | None:
    """Rooms on both sides of a corridor along x; returns (rects, index of the corridor)."""
    m = cfg.min_room_side
    c = rng.uniform(*cfg.corridor_width)
    end = n >= 5 and rng.random() < 0.5
    k = n - 1 - int(end)
    kt = k // 2 + (k % 2) * int(rng.random() < 0.5)
    kb = k - kt
    dt, db = rng.uniform(2.6, 4.2), rng.uniform(2.6, 4.2)
    h = dt + c + db
    we = rng.uniform(3.0, 4.5) if end else 0.0
    length = max((area - we * h) / h, max(kt, kb) * m, 2.0)
    rects: list[Rect] = []
    for count, y0, y1 in ((kt, db + c, h), (kb, 0.0, db)):
        x = 0.0
        for width in _split_widths(rng, length, count, m):
            rects.append(Rect(x, y0, x + width, y1))
            x += width
        if count:
            rects[-1] = Rect(rects[-1].x0, y0, length, y1)  # close the row exactly at the corridor end
    corridor = len(rects)
    rects.append(Rect(0.0, db, length, db + c))
    if end:
        rects.append(Rect(length, 0.0, length + we, h))
    return rects, corridor


def _transform(rng, rects: list[Rect], grid: float) -> list[Rect]:
    """Random transpose / mirror, centre the plan on the origin and snap coordinates to the grid."""
    swap, flip_x, flip_y = rng.random() < 0.5, rng.random() < 0.5, rng.random() < 0.5
    out = []
    for r in rects:
        x0, y0, x1, y1 = (r.y0, r.x0, r.y1, r.x1) if swap else (r.x0, r.y0, r.x1, r.y1)
        if flip_x:
            x0, x1 = -x1, -x0
        if flip_y:
            y0, y1 = -y1, -y0
        out.append((x0, y0, x1, y1))
    xs = [v for q in out for v in (q[0], q[2])]
    ys = [v for q in out for v in (q[1], q[3])]
    cx, cy = 0.5 * (min(xs) + max(xs)), 0.5 * (min(ys) + max(ys))

    def snap(v: float) -> float:
        return round(round(v / grid) * grid, 6)

    return [Rect(snap(q[0] - cx), snap(q[1] - cy), snap(q[2] - cx), snap(q[3] - cy)) for q in out]


def adjacency(rooms: list[Rect] | tuple[Rect, ...], min_len: float):
    """Shared wall pieces: list of (i, j, axis, line coordinate, s0, s1) with length s1 - s0 >= min_len."""
    out = []
    for i, a in enumerate(rooms):
        for j in range(i + 1, len(rooms)):
            b = rooms[j]
            for ax, bx in ((a.x1, b.x0), (a.x0, b.x1)):
                if abs(ax - bx) < EPS:
                    s0, s1 = max(a.y0, b.y0), min(a.y1, b.y1)
                    if s1 - s0 >= min_len:
                        out.append((i, j, "y", ax, s0, s1))
            for ay, by in ((a.y1, b.y0), (a.y0, b.y1)):
                if abs(ay - by) < EPS:
                    s0, s1 = max(a.x0, b.x0), min(a.x1, b.x1)
                    if s1 - s0 >= min_len:
                        out.append((i, j, "x", ay, s0, s1))
    return out


def _find(parent: list[int], i: int) -> int:
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


def _doors(rng, rooms, corridor: int | None, cfg: GenConfig) -> list[Opening] | None:
    margin = cfg.door_margin
    edges = adjacency(rooms, cfg.door_width[1] + 2 * margin)
    keys = [rng.random() - (1.0 if corridor in (e[0], e[1]) else 0.0) for e in edges]
    parent = list(range(len(rooms)))
    chosen = []
    for k in np.argsort(keys, kind="stable"):
        i, j = edges[k][0], edges[k][1]
        ri, rj = _find(parent, i), _find(parent, j)
        if ri != rj:
            parent[ri] = rj
            chosen.append(edges[k])
        elif rng.random() < cfg.extra_door_prob:
            chosen.append(edges[k])
    if len({_find(parent, i) for i in range(len(rooms))}) > 1:
        return None
    out = []
    g = cfg.grid
    for i, j, axis, line, s0, s1 in chosen:
        w = round(round(rng.uniform(*cfg.door_width) / g) * g, 6)
        lo, hi = s0 + margin + 0.5 * w, s1 - margin - 0.5 * w
        centre = round(math.floor(rng.uniform(lo, hi) / g) * g, 6)
        centre = min(max(centre, lo), hi)
        x, y = (centre, line) if axis == "x" else (line, centre)
        out.append(Opening(x, y, axis, w, (i, j)))
    return out


def _kinds(rooms: list[Rect], corridor: int | None, rng) -> list[str]:
    n = len(rooms)
    if n == 1:
        return ["studio"]
    kinds = [""] * n
    others = [i for i in range(n) if i != corridor]
    if corridor is not None:
        kinds[corridor] = "corridor"
    others.sort(key=lambda i: -rooms[i].area)
    kinds[others[0]] = "living"
    rest = others[1:]
    if len(rest) >= 2:
        kinds[rest.pop()] = "bathroom"
    pool = [
        "bedroom",
        "kitchen",
        "study",
        "bedroom",
        "bedroom",
        "study",
        "bedroom",
        "kitchen",
        "bedroom",
        "study",
    ]
    if rng.random() < 0.3:
        pool[0], pool[1] = pool[1], pool[0]
    for i, kind in zip(rest, pool, strict=False):
        kinds[i] = kind
    return kinds


def sample_plan(rng: np.random.Generator, n: int, cfg: GenConfig, tries: int = 50) -> Plan:
    """Rooms, kinds and door openings of an apartment with `n` rooms (area from cfg)."""
    for _ in range(tries):
        area = target_area(rng, n, cfg)
        corridor = None
        if n >= 4 and rng.random() < cfg.corridor_prob:
            rects, corridor = _corridor(rng, n, area, cfg)
        else:
            rects = _bsp(rng, n, area, cfg)
            if rects is None:
                continue
        rects = _transform(rng, rects, cfg.grid)
        total = sum(r.area for r in rects)
        if not (cfg.min_area - 1e-6 <= total <= cfg.max_area + 1e-6):
            continue
        if min(min(r.w, r.h) for r in rects) < min(cfg.min_room_side, cfg.corridor_width[0]) - cfg.grid:
            continue
        doors = _doors(rng, rects, corridor, cfg) if n > 1 else []
        if doors is None:
            continue
        return Plan(tuple(rects), tuple(_kinds(rects, corridor, rng)), tuple(doors))
    raise ValueError(
        f"could not lay out {n} rooms within area [{cfg.min_area}, {cfg.max_area}] m^2 with min_room_side "
        f"{cfg.min_room_side} m after {tries} tries; widen the area range or lower the room count"
    )


def wall_segments(plan: Plan, thickness: float) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """Wall centre-line segments: the union of room edges per line, minus door openings.

    Segment ends away from doors are extended by half the thickness so corners close.
    """
    lines: dict[tuple[str, float], list[tuple[float, float]]] = {}
    for r in plan.rooms:
        for y in (r.y0, r.y1):
            lines.setdefault(("x", round(y, 6)), []).append((r.x0, r.x1))
        for x in (r.x0, r.x1):
            lines.setdefault(("y", round(x, 6)), []).append((r.y0, r.y1))
    half = 0.5 * thickness
    segs = []
    for axis, c in sorted(lines):
        merged: list[list[float]] = []
        for a, b in sorted(lines[(axis, c)]):
            if merged and a <= merged[-1][1] + EPS:
                merged[-1][1] = max(merged[-1][1], b)
            else:
                merged.append([a, b])
        cuts = sorted(
            ((o.x if axis == "x" else o.y) - 0.5 * o.width, (o.x if axis == "x" else o.y) + 0.5 * o.width)
            for o in plan.openings
            if o.axis == axis and abs((o.y if axis == "x" else o.x) - c) < EPS
        )
        for a, b in merged:
            pieces = []
            start, start_door = a, False
            for d0, d1 in cuts:
                if a - EPS <= d0 and d1 <= b + EPS:
                    pieces.append((start, d0, start_door, True))
                    start, start_door = d1, True
            pieces.append((start, b, start_door, False))
            for s0, s1, door0, door1 in pieces:
                s0 = s0 if door0 else s0 - half
                s1 = s1 if door1 else s1 + half
                if s1 - s0 > 1e-3:
                    segs.append(((s0, c), (s1, c)) if axis == "x" else ((c, s0), (c, s1)))
    return segs
