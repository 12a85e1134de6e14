"""What furniture goes in which room kind, placed under the scene's geom budget.

Rooms are furnished round-robin over their plan entries (every room gets its first entry before any room
gets its second), so a tight geom budget still leaves each room its main piece. An item that does not fit
the remaining budget is skipped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scenes.catalogue import KIND_CLASS, Item, Palette, make_item, place
from scenes.placement import RoomSpace, try_place, try_place_at
from scenes.spec import Primitive


@dataclass(frozen=True)
class Want:
    """Plan entry: `kind` with probability `prob`, count in [lo, hi]; `seats` adds chairs around it."""

    kind: str
    prob: float = 1.0
    lo: int = 1
    hi: int = 1
    seats: str = ""  # "" | "dining" | "desk"


PLANS: dict[str, tuple[Want, ...]] = {
    "studio": (
        Want("bed"),
        Want("table", 0.8, seats="dining"),
        Want("counter", 0.7),
        Want("rug", 0.8),
        Want("sofa", 0.5),
        Want("plant", 0.7, 1, 2),
        Want("lamp", 0.6),
        Want("bookcase", 0.5),
        Want("wardrobe", 0.4),
        Want("low_clutter", 0.7, 1, 2),
        Want("mid_clutter", 0.5),
        Want("wall_shelf", 0.3),
    ),
    "living": (
        Want("sofa"),
        Want("rug", 0.8),
        Want("coffee_table", 0.8),
        Want("bookcase", 0.6),
        Want("armchair", 0.5),
        Want("plant", 0.8, 1, 2),
        Want("lamp", 0.7),
        Want("shelf", 0.5),
        Want("side_table", 0.5),
        Want("low_clutter", 0.6, 1, 2),
        Want("mid_clutter", 0.5, 1, 2),
        Want("wall_shelf", 0.3),
        Want("table", 0.3, seats="dining"),
    ),
    "bedroom": (
        Want("bed"),
        Want("nightstand", 0.8, 1, 2),
        Want("wardrobe", 0.7),
        Want("rug", 0.6),
        Want("desk", 0.4, seats="desk"),
        Want("lamp", 0.5),
        Want("plant", 0.4),
        Want("low_clutter", 0.6, 1, 2),
        Want("mid_clutter", 0.4),
        Want("shelf", 0.3),
    ),
    "kitchen": (
        Want("counter", 1.0, 1, 2),
        Want("table", 0.8, seats="dining"),
        Want("cabinet", 0.5),
        Want("plant", 0.3),
        Want("mid_clutter", 0.5),
        Want("wall_shelf", 0.4),
        Want("low_clutter", 0.3),
    ),
    "bathroom": (
        Want("cabinet"),
        Want("mid_clutter", 0.6),
        Want("bath_mat", 0.6),
        Want("plant", 0.3),
        Want("low_clutter", 0.3),
    ),
    "study": (
        Want("desk", seats="desk"),
        Want("bookcase", 0.9, 1, 2),
        Want("lamp", 0.6),
        Want("plant", 0.5),
        Want("cabinet", 0.5),
        Want("rug", 0.4),
        Want("armchair", 0.3),
        Want("low_clutter", 0.5),
        Want("mid_clutter", 0.4),
    ),
    "corridor": (Want("runner", 0.5), Want("plant", 0.4), Want("cabinet", 0.3), Want("mid_clutter", 0.2)),
}


class Furnisher:
    """Places items into rooms, numbering parts per class and never exceeding `budget` geoms."""

    def __init__(self, rng: np.random.Generator, palette: Palette, budget: int, tries: int, spacing: float,
                 type_budget: dict[type, int] | None = None):
        self.rng, self.palette, self.budget, self.tries, self.spacing = rng, palette, budget, tries, spacing
        self.type_budget = type_budget or {}
        self.counters: dict[str, int] = {}
        self.prims: list[Primitive] = []

    def _build(self, kind: str) -> Item:
        return make_item(kind, self.rng, self.counters.get(KIND_CLASS[kind], 0), self.palette)

    def _accept(self, item: Item, pose) -> None:
        self.counters[item.cls] = self.counters.get(item.cls, 0) + 1
        self.prims.extend(place(item, *pose))

    def _room_left(self, item: Item) -> bool:
        if len(self.prims) + len(item.parts) > self.budget:
            return False
        for kind, cap in self.type_budget.items():
            used = sum(isinstance(p, kind) for p in self.prims)
            if used + sum(isinstance(p, kind) for p in item.parts) > cap:
                return False
        return True

    def add(self, kind: str, space: RoomSpace, seats: str = "", resamples: int = 3) -> bool:
        """Place one `kind` (re-drawing its dimensions up to `resamples` times); False when it never fits."""
        for _ in range(resamples):
            item = self._build(kind)
            if not self._room_left(item):
                continue
            pose = try_place(self.rng, item, space, max(1, self.tries // resamples), self.spacing)
            if pose is not None:
                break
        else:
            return False
        self._accept(item, pose)
        if seats:
            self._seat(item, pose, space, seats)
        return True

    def _seat(self, table: Item, pose, space: RoomSpace, style: str) -> None:
        """Chairs facing the table / desk, tucked 5 cm off its edge."""
        x, y, yaw = pose
        hx, hy = table.half
        if style == "desk":
            slots = [(0.0, 1.0, math.pi)]
            wanted = 1
        else:
            along = [0.0] if hx < 0.6 else [-0.5 * hx, 0.5 * hx]
            slots = [(a, s, math.pi if s > 0 else 0.0) for s in (1.0, -1.0) for a in along]
            slots += [(1.0, 0.0, 0.5 * math.pi), (-1.0, 0.0, -0.5 * math.pi)]
            wanted = int(self.rng.integers(2, 5))
        order = self.rng.permutation(len(slots))
        placed = 0
        c, s = math.cos(yaw), math.sin(yaw)
        for k in order:
            if placed >= wanted:
                break
            chair = self._build("chair")
            if not self._room_left(chair):
                return
            ax, ay, rel = slots[k]
            ch = chair.half[1]
            if ay != 0.0:
                lx, ly = ax + float(self.rng.normal(0, 0.03)), ay * (hy + ch + 0.05)
            else:
                lx, ly = ax * (hx + ch + 0.05), float(self.rng.normal(0, 0.03))
            cyaw = yaw + rel + float(self.rng.normal(0, 0.08))
            cx, cy = x + c * lx - s * ly, y + s * lx + c * ly
            if try_place_at(chair, space, cx, cy, cyaw):
                self._accept(chair, (cx, cy, cyaw))
                placed += 1


def furnish(
    rng: np.random.Generator,
    kinds: list[str],
    spaces: list[RoomSpace],
    palette: Palette,
    budget: int,
    tries: int,
    spacing: float = 0.0,
    type_budget: dict[type, int] | None = None,
) -> list[Primitive]:
    """Furniture for rooms of the given kinds: at most `budget` geoms (and `type_budget[cls]` primitives of each
    class), `spacing` m between items."""
    f = Furnisher(rng, palette, budget, tries, spacing, type_budget)
    queues: list[list[tuple[str, str]]] = []
    for kind in kinds:
        q = []
        for w in PLANS[kind]:
            if rng.random() < w.prob:
                q.extend([(w.kind, w.seats)] * int(rng.integers(w.lo, w.hi + 1)))
        queues.append(q)
    for step in range(max((len(q) for q in queues), default=0)):
        for room, q in enumerate(queues):
            if step < len(q):
                f.add(q[step][0], spaces[room], q[step][1])
    return f.prims
