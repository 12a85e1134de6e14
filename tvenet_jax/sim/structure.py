"""Structure of a scene from its geometry: floors, walls, ceiling, obstacles; names only refine the class.

`infer(items)` gives every static geom of a scene a structural role and a semantic class, with the reason, from its
world-space shape alone:

- floor:    the horizontal plane at z = 0, or an upright box whose top is at z = 0 (within 1 cm) and which extends
            below it (a slab under the room; a rug lying *on* the floor is not a floor);
- wall:     an upright box that is thin (at most 0.25 m thick), at least 3x as long as thick and reaches 1.8 m or
            higher over at least 0.3 m of height (walls, wall pieces between doors, lintels);
- ceiling:  an upright box, at most 0.3 m thick, at least 1 m x 1 m, entirely above 1.8 m;
- obstacle: anything else overlapping the ground-truth height band (0.2 m, 1.5 m);
- low:      below the band (free in the ground truth: rugs, low toys);
- overhead: above the band (lamps, shelves on walls above 1.5 m).

The semantic class (segmentation, the Aux head) is the name's prefix when it is one of `SEMANTIC_CLASSES`
(`bed_0_frame` -> bed), else the role's class (floor, wall, ceiling) or the fallback `clutter`. A floor is a floor
whatever its name (the maps need it); a geom *named* floor that is not one is an error.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from tvenet_jax.constants import CLASS_ID, OBSTACLE_HIGH_M, OBSTACLE_LOW_M, SEMANTIC_CLASSES

FALLBACK_CLASS = "clutter"
FLOOR_TOL_M = 0.01  # floor tops within this of z = 0
WALL_MAX_THICK_M = 0.25
WALL_MIN_RATIO = 3.0
WALL_TOP_M = 1.8
WALL_MIN_HEIGHT_M = 0.3
CEILING_MAX_THICK_M = 0.3
CEILING_MIN_SIDE_M = 1.0
ROLES = ("floor", "wall", "ceiling", "obstacle", "low", "overhead")


@dataclasses.dataclass(frozen=True)
class Item:
    """One static geom as the structure rules see it (world frame, metres).

    kind: MuJoCo type name ('box', 'plane', ...); upright: its local z axis is vertical; half_xy: horizontal half
    extents in its own yaw frame (boxes: size[:2]); lo, hi: world axis-aligned bounds (planes: z only).
    """

    name: str  # "" when unnamed
    kind: str
    upright: bool
    half_xy: tuple[float, float]
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]


@dataclasses.dataclass(frozen=True)
class Inferred:
    role: str
    cls: int  # semantic class id
    why: str  # the reason, for `scenes.validate`
    named: bool  # the class came from the name


def name_class(name: str) -> int | None:
    """Class id of a name whose prefix (before the first '_' or ':') is a semantic class, else None."""
    if not name:
        return None
    head = name.replace(":", "_").split("_", 1)[0].lower()
    return CLASS_ID.get(head) if head not in ("none", FALLBACK_CLASS) else None


def _role(it: Item) -> tuple[str, str]:
    z0, z1 = it.lo[2], it.hi[2]
    if it.kind == "plane":
        return "floor", "the horizontal plane at z = 0"
    box = it.kind == "box" and it.upright
    if box and abs(z1) <= FLOOR_TOL_M and z0 < -1e-3:
        return "floor", f"box with its top at z = {z1:+.3f} m extending below it"
    thick, long = sorted((2 * it.half_xy[0], 2 * it.half_xy[1]))
    if (
        box
        and thick <= WALL_MAX_THICK_M
        and long >= WALL_MIN_RATIO * thick
        and z1 >= WALL_TOP_M
        and z1 - z0 >= WALL_MIN_HEIGHT_M
    ):
        return "wall", f"upright box {thick:.2f} m thick, {long:.2f} m long, z {z0:.2f}..{z1:.2f} m"
    if box and z0 >= WALL_TOP_M and z1 - z0 <= CEILING_MAX_THICK_M and thick >= CEILING_MIN_SIDE_M:
        return "ceiling", f"horizontal slab {long:.1f} x {thick:.1f} m at z {z0:.2f}..{z1:.2f} m"
    if z1 <= OBSTACLE_LOW_M:
        return "low", f"below the {OBSTACLE_LOW_M} m band (top at {z1:.2f} m)"
    if z0 >= OBSTACLE_HIGH_M:
        return "overhead", f"above the {OBSTACLE_HIGH_M} m band (bottom at {z0:.2f} m)"
    return "obstacle", f"in the {OBSTACLE_LOW_M}-{OBSTACLE_HIGH_M} m band (z {z0:.2f}..{z1:.2f} m)"


def infer(items: list[Item], where: str) -> list[Inferred]:
    """Role and class of every item (see the module doc). Raises ValueError for a geom named 'floor...' that is not
    a floor by its geometry."""
    out = []
    for it in items:
        role, why = _role(it)
        by_name = name_class(it.name)
        if by_name == CLASS_ID["floor"] and role != "floor":
            raise ValueError(
                f"{where}: geom {it.name!r} is named as a floor but is not one: a floor is the horizontal plane at "
                f"z = 0 or a box with its top at z = 0 extending below it (its top is at z = {it.hi[2]:.3f} m); "
                "set pos z = -half height, or rename it"
            )
        if role == "floor":
            cls, named = CLASS_ID["floor"], by_name == CLASS_ID["floor"]
        elif by_name is not None:
            cls, named = by_name, True
        else:
            cls = CLASS_ID[role] if role in ("wall", "ceiling") else CLASS_ID[FALLBACK_CLASS]
            named = False
        out.append(Inferred(role=role, cls=cls, why=why, named=named))
    return out


def describe(items: list[Item], inferred: list[Inferred], limit: int = 6) -> list[str]:
    """Human-readable lines: per role the geoms and why, then the classes (named vs. fallback)."""
    lines = []
    for role in ROLES:
        members = [(it, inf) for it, inf in zip(items, inferred, strict=True) if inf.role == role]
        if not members:
            continue
        lines.append(f"  {role:<9}{len(members):>4}: " + "; ".join(
            f"{it.name or '(unnamed ' + it.kind + ')'} ({inf.why})" for it, inf in members[:limit]
        ) + (f"; ... {len(members) - limit} more" if len(members) > limit else ""))
    named = sum(inf.named for inf in inferred)
    counts: dict[str, int] = {}
    for inf in inferred:
        counts[SEMANTIC_CLASSES[inf.cls]] = counts.get(SEMANTIC_CLASSES[inf.cls], 0) + 1
    lines.append(
        f"  classes       {named} of {len(inferred)} from names (prefix = class), the rest from the role "
        f"(floor/wall/ceiling) or '{FALLBACK_CLASS}'"
    )
    return lines


def item_bounds(pos: np.ndarray, half: np.ndarray) -> tuple[tuple[float, ...], tuple[float, ...]]:
    lo, hi = pos - half, pos + half
    return tuple(float(v) for v in lo), tuple(float(v) for v in hi)
