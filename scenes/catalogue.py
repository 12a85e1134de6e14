"""Furniture catalogue: composite items built from boxes, cylinders and spheres with randomised dimensions.

Every maker has the signature `make_<kind>(rng, idx, palette) -> Item`. Parts are given in the item's local
frame: origin at the centre of the footprint on the floor (z = 0), width along x, depth along y, the item's
*back* at -y (headboard, sofa back, bookcase back) and its front facing +y. Part names are
`<class>_<idx>_<part>`; `idx` counts items per semantic class within a scene (a desk is a `table`, a
bookcase a `shelf`).

Heights covered: rugs (< 2 cm) and low clutter (< 0.2 m, free in ground truth), furniture in the 0.2-1.5 m
band, tall items above it (bookcases, wardrobes, lamps) and overhangs (table/desk tops, chair seats, lamp
shades, wall-mounted shelves).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from scenes.spec import Box, Cylinder, Primitive, Sphere, check_name

Palette = Mapping[str, tuple[str, ...]]
"""Material names available per role: wood, fabric, bedding, metal, leaf, pot, shade, rug, clutter, stone."""

PLACEMENTS = ("wall", "corner", "centre", "free")


@dataclass(frozen=True)
class Item:
    """One catalogue item in its local frame.

    half:      (hx, hy) footprint half extents covering every part
    parts:     primitives in the local frame
    placement: preferred placement, one of PLACEMENTS (`wall`: back against a wall)
    blocks:    occupies floor for navigation (False for rugs)
    """

    kind: str
    cls: str
    half: tuple[float, float]
    parts: tuple[Primitive, ...]
    placement: str
    blocks: bool = True

    @property
    def height(self) -> float:
        return max(p.z_range[1] for p in self.parts)

    @property
    def area(self) -> float:
        return 4.0 * self.half[0] * self.half[1]


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def _pick(rng: np.random.Generator, palette: Palette, role: str) -> str:
    names = palette.get(role, ())
    if not names:
        raise ValueError(
            f"palette has no material for role {role!r}; add at least one material name under that key"
        )
    return names[int(rng.integers(len(names)))]


class _Parts:
    """Collects named parts of one item."""

    def __init__(self, cls: str, idx: int):
        self.prefix = f"{cls}_{idx}"
        self.cls = cls
        self.items: list[Primitive] = []

    def _name(self, part: str) -> str:
        return check_name(f"{self.prefix}_{part}", self.cls)

    def box(self, part, x, y, z0, hx, hy, h, mat):
        """Box with footprint centre (x, y), half extents (hx, hy), from z0 up by h."""
        self.items.append(Box(self._name(part), (x, y, z0 + 0.5 * h), (hx, hy, 0.5 * h), mat))

    def cyl(self, part, x, y, z0, r, h, mat):
        self.items.append(Cylinder(self._name(part), (x, y, z0 + 0.5 * h), r, 0.5 * h, mat))

    def sphere(self, part, x, y, zc, r, mat):
        self.items.append(Sphere(self._name(part), (x, y, zc), r, mat))


def make_bed(rng, idx, palette) -> Item:
    w, length = _u(rng, 0.9, 1.8), _u(rng, 1.9, 2.15)
    hx, hy = 0.5 * w, 0.5 * length
    frame_h, mattress_h, head_h = _u(rng, 0.2, 0.35), _u(rng, 0.15, 0.25), _u(rng, 0.8, 1.2)
    wood, bedding = _pick(rng, palette, "wood"), _pick(rng, palette, "bedding")
    p = _Parts("bed", idx)
    p.box("frame", 0, 0.02, 0, hx, hy - 0.02, frame_h, wood)
    p.box("headboard", 0, -hy + 0.03, 0, hx, 0.03, head_h, wood)
    p.box("mattress", 0, 0.04, frame_h, hx - 0.03, hy - 0.08, mattress_h, bedding)
    p.box("pillow", 0, -hy + 0.3, frame_h + mattress_h, hx - 0.12, 0.17, 0.1, _pick(rng, palette, "fabric"))
    return Item("bed", "bed", (hx, hy), tuple(p.items), "wall")


def _table(rng, idx, palette, kind, w, d, h, placement) -> Item:
    t, r, inset = _u(rng, 0.03, 0.05), _u(rng, 0.018, 0.035), _u(rng, 0.04, 0.14)
    top_mat = _pick(rng, palette, "wood" if rng.random() < 0.75 else "stone")
    leg_mat = top_mat if rng.random() < 0.5 else _pick(rng, palette, "metal")
    hx, hy = 0.5 * w, 0.5 * d
    p = _Parts("table", idx)
    p.box("top", 0, 0, h - t, hx, hy, t, top_mat)
    lx, ly = hx - inset - r, hy - inset - r
    for k, (sx, sy) in enumerate(((-1, -1), (1, -1), (1, 1), (-1, 1))):
        p.cyl(f"leg{k}", sx * lx, sy * ly, 0, r, h - t, leg_mat)
    return Item(kind, "table", (hx, hy), tuple(p.items), placement)


def make_table(rng, idx, palette) -> Item:
    """Dining table: top on four inset legs (an overhang)."""
    return _table(
        rng, idx, palette, "table", _u(rng, 0.8, 1.6), _u(rng, 0.7, 1.0), _u(rng, 0.72, 0.78), "centre"
    )


def make_coffee_table(rng, idx, palette) -> Item:
    return _table(
        rng,
        idx,
        palette,
        "coffee_table",
        _u(rng, 0.8, 1.2),
        _u(rng, 0.45, 0.7),
        _u(rng, 0.38, 0.48),
        "centre",
    )


def make_side_table(rng, idx, palette) -> Item:
    s = _u(rng, 0.4, 0.6)
    return _table(rng, idx, palette, "side_table", s, s * _u(rng, 0.8, 1.0), _u(rng, 0.5, 0.65), "corner")


def make_desk(rng, idx, palette) -> Item:
    """Desk (class table): top over a side panel and a drawer pedestal, with a modesty panel at the back."""
    w, d, h, t = _u(rng, 1.0, 1.6), _u(rng, 0.55, 0.75), _u(rng, 0.72, 0.76), _u(rng, 0.025, 0.04)
    hx, hy = 0.5 * w, 0.5 * d
    top, body = _pick(rng, palette, "wood"), _pick(rng, palette, "wood")
    ped = _u(rng, 0.35, 0.45)
    side = 1.0 if rng.random() < 0.5 else -1.0
    p = _Parts("table", idx)
    p.box("top", 0, 0, h - t, hx, hy, t, top)
    p.box("panel", -side * (hx - 0.02), 0, 0, 0.02, hy - 0.02, h - t, body)
    p.box("pedestal", side * (hx - 0.5 * ped), 0, 0, 0.5 * ped, hy - 0.03, h - t, body)
    p.box("modesty", 0, -hy + 0.03, 0.35, hx - 0.04, 0.01, h - t - 0.35, body)
    return Item("desk", "table", (hx, hy), tuple(p.items), "wall")


def make_chair(rng, idx, palette) -> Item:
    """Chair: seat on four legs with a back at -y (the sitter faces +y)."""
    s, hs, ts = _u(rng, 0.4, 0.5), _u(rng, 0.42, 0.48), _u(rng, 0.03, 0.06)
    hb, tb, r = _u(rng, 0.8, 0.95), _u(rng, 0.03, 0.05), _u(rng, 0.012, 0.022)
    frame = _pick(rng, palette, "wood" if rng.random() < 0.6 else "metal")
    seat = frame if rng.random() < 0.5 else _pick(rng, palette, "fabric")
    hx = hy = 0.5 * s
    p = _Parts("chair", idx)
    p.box("seat", 0, 0, hs - ts, hx, hy, ts, seat)
    for k, (sx, sy) in enumerate(((-1, -1), (1, -1), (1, 1), (-1, 1))):
        p.cyl(f"leg{k}", sx * (hx - r - 0.02), sy * (hy - r - 0.02), 0, r, hs - ts, frame)
    p.box("back", 0, -hy + 0.5 * tb, hs, hx, 0.5 * tb, hb - hs, frame)
    return Item("chair", "chair", (hx, hy), tuple(p.items), "free")


def _sofa(rng, idx, palette, kind, w) -> Item:
    d, hbase, hback = _u(rng, 0.8, 1.0), _u(rng, 0.38, 0.45), _u(rng, 0.75, 0.9)
    arm_w, arm_h, back_t = _u(rng, 0.12, 0.2), _u(rng, 0.55, 0.65), _u(rng, 0.15, 0.25)
    fabric = _pick(rng, palette, "fabric")
    hx, hy = 0.5 * w, 0.5 * d
    p = _Parts("sofa", idx)
    p.box("base", 0, 0.5 * back_t, 0, hx - arm_w, hy - 0.5 * back_t, hbase, fabric)
    p.box("back", 0, -hy + 0.5 * back_t, 0, hx - arm_w, 0.5 * back_t, hback, fabric)
    p.box("arm0", -hx + 0.5 * arm_w, 0, 0, 0.5 * arm_w, hy, arm_h, fabric)
    p.box("arm1", hx - 0.5 * arm_w, 0, 0, 0.5 * arm_w, hy, arm_h, fabric)
    return Item(kind, "sofa", (hx, hy), tuple(p.items), "wall")


def make_sofa(rng, idx, palette) -> Item:
    return _sofa(rng, idx, palette, "sofa", _u(rng, 1.5, 2.4))


def make_armchair(rng, idx, palette) -> Item:
    return _sofa(rng, idx, palette, "armchair", _u(rng, 0.8, 1.0))


def _shelving(rng, idx, palette, kind, height, n_shelves) -> Item:
    w, d = _u(rng, 0.6, 1.2), _u(rng, 0.25, 0.4)
    t, tb = _u(rng, 0.018, 0.03), 0.012
    hx, hy = 0.5 * w, 0.5 * d
    wood = _pick(rng, palette, "wood")
    p = _Parts("shelf", idx)
    p.box("side0", -hx + 0.5 * t, 0, 0, 0.5 * t, hy, height, wood)
    p.box("side1", hx - 0.5 * t, 0, 0, 0.5 * t, hy, height, wood)
    p.box("back", 0, -hy + 0.5 * tb, 0, hx - t, 0.5 * tb, height, wood)
    p.box("top", 0, 0, height - t, hx - t, hy, t, wood)
    p.box("bottom", 0, 0, 0, hx - t, hy, 0.06, wood)
    gap = (height - 0.06 - t) / (n_shelves + 1)
    for k in range(n_shelves):
        p.box(f"board{k}", 0, 0.5 * tb, 0.06 + (k + 1) * gap - 0.5 * t, hx - t, hy - 0.5 * tb, t, wood)
    if rng.random() < 0.6:
        bw = _u(rng, 0.25, 0.6) * (hx - t)
        p.box(
            "books",
            _u(rng, -1, 1) * (hx - t - bw),
            0.5 * tb,
            0.06 + gap + 0.5 * t,
            bw,
            0.8 * (hy - tb),
            min(0.25, 0.8 * gap),
            _pick(rng, palette, "clutter"),
        )
    return Item(kind, "shelf", (hx, hy), tuple(p.items), "wall")


def make_bookcase(rng, idx, palette) -> Item:
    """Tall bookcase (class shelf): sides, back, top, plinth and 2-4 boards."""
    return _shelving(rng, idx, palette, "bookcase", _u(rng, 1.5, 2.1), int(rng.integers(2, 5)))


def make_shelf(rng, idx, palette) -> Item:
    """Low open shelf (class shelf), 0.7-1.1 m high."""
    return _shelving(rng, idx, palette, "shelf", _u(rng, 0.7, 1.1), int(rng.integers(1, 3)))


def make_wall_shelf(rng, idx, palette) -> Item:
    """A single board mounted on a wall at 0.9-1.4 m: an overhang with nothing below."""
    w, d, t, z = _u(rng, 0.6, 1.2), _u(rng, 0.2, 0.3), _u(rng, 0.025, 0.04), _u(rng, 0.9, 1.4)
    p = _Parts("shelf", idx)
    p.box("board", 0, 0, z, 0.5 * w, 0.5 * d, t, _pick(rng, palette, "wood"))
    return Item("wall_shelf", "shelf", (0.5 * w, 0.5 * d), tuple(p.items), "wall")


def _cabinet(rng, idx, palette, kind, w, d, h, placement="wall") -> Item:
    hx, hy = 0.5 * w, 0.5 * d
    body = _pick(rng, palette, "wood")
    top = body if rng.random() < 0.5 else _pick(rng, palette, "stone")
    tt = _u(rng, 0.02, 0.04)
    p = _Parts("cabinet", idx)
    p.box("body", 0, -0.01, 0, hx - 0.01, hy - 0.02, h - tt, body)
    p.box("top", 0, 0, h - tt, hx, hy, tt, top)
    hz = min(h - tt - 0.1, _u(rng, 0.5, 0.9) * h)
    p.box("handle", 0, hy - 0.015, hz - 0.01, min(0.08, 0.3 * hx), 0.012, 0.02, _pick(rng, palette, "metal"))
    return Item(kind, "cabinet", (hx, hy), tuple(p.items), placement)


def make_cabinet(rng, idx, palette) -> Item:
    return _cabinet(rng, idx, palette, "cabinet", _u(rng, 0.5, 1.2), _u(rng, 0.4, 0.6), _u(rng, 0.6, 1.0))


def make_nightstand(rng, idx, palette) -> Item:
    return _cabinet(
        rng, idx, palette, "nightstand", _u(rng, 0.4, 0.55), _u(rng, 0.35, 0.45), _u(rng, 0.4, 0.6)
    )


def make_wardrobe(rng, idx, palette) -> Item:
    return _cabinet(rng, idx, palette, "wardrobe", _u(rng, 0.8, 1.6), _u(rng, 0.55, 0.65), _u(rng, 1.8, 2.2))


def make_counter(rng, idx, palette) -> Item:
    """Kitchen counter run (class cabinet)."""
    return _cabinet(rng, idx, palette, "counter", _u(rng, 1.2, 2.4), _u(rng, 0.58, 0.65), _u(rng, 0.86, 0.92))


def make_plant(rng, idx, palette) -> Item:
    """Pot cylinder, optional stem and a foliage sphere."""
    pr, ph = _u(rng, 0.12, 0.22), _u(rng, 0.2, 0.4)
    fr = _u(rng, max(0.15, pr), 0.4)
    stem = _u(rng, 0.0, 0.5) if rng.random() < 0.6 else 0.0
    p = _Parts("plant", idx)
    p.cyl("pot", 0, 0, 0, pr, ph, _pick(rng, palette, "pot"))
    if stem > 0.05:
        p.cyl("stem", 0, 0, ph, 0.02, stem + 0.5 * fr, _pick(rng, palette, "wood"))
    p.sphere("foliage", 0, 0, ph + stem + 0.85 * fr, fr, _pick(rng, palette, "leaf"))
    r = max(pr, fr)
    return Item("plant", "plant", (r, r), tuple(p.items), "corner")


def make_rug(rng, idx, palette) -> Item:
    """Thin rug (< 2 cm): below the obstacle band and non-colliding."""
    w, d, t = _u(rng, 1.2, 2.6), _u(rng, 0.8, 1.8), _u(rng, 0.005, 0.015)
    p = _Parts("rug", idx)
    p.box("mat", 0, 0, 0, 0.5 * w, 0.5 * d, t, _pick(rng, palette, "rug"))
    return Item("rug", "rug", (0.5 * w, 0.5 * d), tuple(p.items), "centre", blocks=False)


def make_runner(rng, idx, palette) -> Item:
    """Long narrow rug for corridors."""
    w, d, t = _u(rng, 1.5, 3.0), _u(rng, 0.6, 0.8), _u(rng, 0.005, 0.012)
    p = _Parts("rug", idx)
    p.box("mat", 0, 0, 0, 0.5 * w, 0.5 * d, t, _pick(rng, palette, "rug"))
    return Item("runner", "rug", (0.5 * w, 0.5 * d), tuple(p.items), "centre", blocks=False)


def make_bath_mat(rng, idx, palette) -> Item:
    """Small thin mat (class rug)."""
    w, d, t = _u(rng, 0.5, 0.9), _u(rng, 0.4, 0.6), _u(rng, 0.005, 0.012)
    p = _Parts("rug", idx)
    p.box("mat", 0, 0, 0, 0.5 * w, 0.5 * d, t, _pick(rng, palette, "rug"))
    return Item("bath_mat", "rug", (0.5 * w, 0.5 * d), tuple(p.items), "free", blocks=False)


def make_lamp(rng, idx, palette) -> Item:
    """Floor lamp: base disc, pole, and a shade that overhangs the base (partly above the band)."""
    br, bh, height = _u(rng, 0.12, 0.18), _u(rng, 0.02, 0.04), _u(rng, 1.4, 1.75)
    sr, sh = _u(rng, 0.14, 0.25), _u(rng, 0.2, 0.3)
    metal = _pick(rng, palette, "metal")
    p = _Parts("lamp", idx)
    p.cyl("base", 0, 0, 0, br, bh, metal)
    p.cyl("pole", 0, 0, bh, _u(rng, 0.012, 0.02), height - bh - 0.5 * sh, metal)
    p.cyl("shade", 0, 0, height - sh, sr, sh, _pick(rng, palette, "shade"))
    r = max(br, sr)
    return Item("lamp", "lamp", (r, r), tuple(p.items), "corner")


def make_low_clutter(rng, idx, palette) -> Item:
    """Something below 0.2 m: footrest / stool, toy box, floor cushion or a pile of books."""
    mat = _pick(rng, palette, "clutter")
    p = _Parts("clutter", idx)
    style = int(rng.integers(4))
    if style == 0:  # footrest
        s, h = _u(rng, 0.3, 0.5), _u(rng, 0.1, 0.18)
        p.box("footrest", 0, 0, 0, 0.5 * s, 0.5 * s * _u(rng, 0.7, 1.0), h, mat)
        half = (0.5 * s, 0.5 * s)
    elif style == 1:  # toy box with a lid
        w, d, h = _u(rng, 0.35, 0.6), _u(rng, 0.25, 0.4), _u(rng, 0.1, 0.16)
        p.box("box", 0, 0, 0, 0.5 * w, 0.5 * d, h, mat)
        p.box("lid", 0, 0, h, 0.5 * w + 0.01, 0.5 * d + 0.01, 0.02, _pick(rng, palette, "clutter"))
        half = (0.5 * w + 0.01, 0.5 * d + 0.01)
    elif style == 2:  # floor cushion
        r, h = _u(rng, 0.2, 0.32), _u(rng, 0.08, 0.15)
        p.cyl("cushion", 0, 0, 0, r, h, _pick(rng, palette, "fabric"))
        half = (r, r)
    else:  # pile of books
        z, hx, hy = 0.0, _u(rng, 0.1, 0.16), _u(rng, 0.14, 0.2)
        for k in range(int(rng.integers(2, 4))):
            h = _u(rng, 0.03, 0.05)
            p.box(f"book{k}", 0, 0, z, hx - 0.01 * k, hy - 0.01 * k, h, _pick(rng, palette, "clutter"))
            z += h
        half = (hx, hy)
    return Item("low_clutter", "clutter", half, tuple(p.items), "free")


def make_mid_clutter(rng, idx, palette) -> Item:
    """Something 0.2-1.0 m tall: laundry basket, stacked boxes, floor speaker or a ball."""
    mat = _pick(rng, palette, "clutter")
    p = _Parts("clutter", idx)
    style = int(rng.integers(4))
    if style == 0:
        r, h = _u(rng, 0.15, 0.25), _u(rng, 0.35, 0.6)
        p.cyl("basket", 0, 0, 0, r, h, mat)
        half = (r, r)
    elif style == 1:
        z, hx, hy = 0.0, _u(rng, 0.2, 0.3), _u(rng, 0.15, 0.25)
        for k in range(int(rng.integers(2, 4))):
            h = _u(rng, 0.2, 0.35)
            p.box(
                f"box{k}",
                0.02 * (k % 2),
                0,
                z,
                hx - 0.03 * k,
                hy - 0.02 * k,
                h,
                _pick(rng, palette, "clutter"),
            )
            z += h
        half = (hx + 0.02, hy)
    elif style == 2:
        s, h = _u(rng, 0.2, 0.3), _u(rng, 0.7, 1.0)
        p.box("speaker", 0, 0, 0, 0.5 * s, 0.5 * s, h, _pick(rng, palette, "metal"))
        half = (0.5 * s, 0.5 * s)
    else:
        r = _u(rng, 0.12, 0.2)
        p.sphere("ball", 0, 0, r, r, mat)
        half = (r, r)
    return Item("mid_clutter", "clutter", half, tuple(p.items), "free")


MAKERS: dict[str, Callable[[np.random.Generator, int, Palette], Item]] = {
    "bed": make_bed,
    "table": make_table,
    "coffee_table": make_coffee_table,
    "side_table": make_side_table,
    "desk": make_desk,
    "chair": make_chair,
    "sofa": make_sofa,
    "armchair": make_armchair,
    "bookcase": make_bookcase,
    "shelf": make_shelf,
    "wall_shelf": make_wall_shelf,
    "cabinet": make_cabinet,
    "nightstand": make_nightstand,
    "wardrobe": make_wardrobe,
    "counter": make_counter,
    "plant": make_plant,
    "rug": make_rug,
    "runner": make_runner,
    "bath_mat": make_bath_mat,
    "lamp": make_lamp,
    "low_clutter": make_low_clutter,
    "mid_clutter": make_mid_clutter,
}

KIND_CLASS: dict[str, str] = {
    "bed": "bed",
    "table": "table",
    "coffee_table": "table",
    "side_table": "table",
    "desk": "table",
    "chair": "chair",
    "sofa": "sofa",
    "armchair": "sofa",
    "bookcase": "shelf",
    "shelf": "shelf",
    "wall_shelf": "shelf",
    "cabinet": "cabinet",
    "nightstand": "cabinet",
    "wardrobe": "cabinet",
    "counter": "cabinet",
    "plant": "plant",
    "rug": "rug",
    "runner": "rug",
    "bath_mat": "rug",
    "lamp": "lamp",
    "low_clutter": "clutter",
    "mid_clutter": "clutter",
}


def make_item(kind: str, rng: np.random.Generator, idx: int, palette: Palette) -> Item:
    """Build catalogue item `kind` (a key of MAKERS) with class index `idx`."""
    if kind not in MAKERS:
        raise ValueError(f"unknown catalogue kind {kind!r}; use one of {sorted(MAKERS)}")
    return MAKERS[kind](rng, idx, palette)


def place(item: Item, x: float, y: float, yaw: float) -> tuple[Primitive, ...]:
    """World primitives of `item` with its local origin at (x, y) on the floor, rotated by `yaw`."""
    c, s = math.cos(yaw), math.sin(yaw)
    out: list[Primitive] = []
    for part in item.parts:
        px, py, pz = part.pos
        pos = (x + c * px - s * py, y + s * px + c * py, pz)
        if isinstance(part, Box):
            out.append(Box(part.name, pos, part.size, part.material, yaw=_wrap(part.yaw + yaw)))
        elif isinstance(part, Cylinder):
            out.append(Cylinder(part.name, pos, part.radius, part.half_height, part.material))
        else:
            out.append(Sphere(part.name, pos, part.radius, part.material))
    return tuple(out)


def _wrap(a: float) -> float:
    """Angle in (-pi, pi], with values within 1e-9 of 0 snapped to 0."""
    a = math.remainder(a, 2 * math.pi)
    return 0.0 if abs(a) < 1e-9 else a
