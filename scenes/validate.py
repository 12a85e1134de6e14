"""Check a scene MJCF and print what was inferred from its geometry, and why.

    python -m scenes.validate FILE.xml [FILE.xml ...]

Any MJCF apartment: names are optional. Prints the scene's bounding box, the floors, walls, ceiling, obstacles and
low/overhead geoms found from the geometry (with the reason for each), the semantic classes (from names where a
name's prefix is a class, else the structural fallback), the navigable and free floor area, the geom-table capacity
the scene needs, and the lights MuJoCo's OpenGL renderer uses - or a clear error naming the file, the geom / field
and the fix (exit code 1). Conventions: docs/CONVENTIONS.md.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import mujoco
import numpy as np

from tvenet_jax.constants import MAP_RES_M, OBSTACLE_HIGH_M, OBSTACLE_LOW_M, SEMANTIC_CLASSES
from tvenet_jax.sim import geoms as G
from tvenet_jax.sim import scene_loader as L
from tvenet_jax.sim import structure as S
from tvenet_jax.sim.scene_loader import SceneError, non_finite_field

MIN_FREE_M2 = 1.0
FLOOR_TOP_TOL_M = S.FLOOR_TOL_M
__all__ = ["SceneError", "SceneSummary", "FreeMap", "validate_scene", "free_space_map", "largest_free_component"]


@dataclass(frozen=True)
class SceneSummary:
    path: str
    name: str
    bbox_min: tuple[float, float, float]
    bbox_max: tuple[float, float, float]
    floor_area_m2: float
    num_rooms: int
    free_area_m2: float
    largest_free_m2: float
    num_geoms: int
    num_lights: int
    class_counts: dict[str, int]
    type_counts: dict[str, int]
    role_counts: dict[str, int] = field(default_factory=dict)
    capacity: int = 16  # smallest geom-table capacity (a multiple of 16) that holds the scene
    slots: dict[str, int] = field(default_factory=dict)  # table slots used per slot type
    triangles: int = 0  # mesh triangles
    triangle_capacity: int = 0  # the smallest triangle table that holds them (env.max_triangles)
    inferred: tuple[str, ...] = ()  # what was inferred, and why
    notes: tuple[str, ...] = ()  # what MuJoCo's renderer (and so the JAX one) leaves out

    def format(self) -> str:
        lo = ", ".join(f"{v:.2f}" for v in self.bbox_min)
        hi = ", ".join(f"{v:.2f}" for v in self.bbox_max)
        classes = ", ".join(f"{k} {v}" for k, v in self.class_counts.items())
        types = ", ".join(f"{k} {v}" for k, v in self.type_counts.items())
        slots = ", ".join(f"{k} {v}" for k, v in self.slots.items())
        return "\n".join(
            [
                f"scene {self.name!r} ({self.path})",
                f"  bounding box   ({lo}) .. ({hi}) m",
                f"  floor area     {self.floor_area_m2:.2f} m2 in {self.num_rooms} room(s) (floor geoms)",
                f"  free floor     {self.free_area_m2:.2f} m2 "
                f"(largest connected {self.largest_free_m2:.2f} m2)",
                f"  geoms          {self.num_geoms}; lights {self.num_lights}",
                f"  by class       {classes}",
                f"  by type        {types}",
                f"  capacity       fits a geom table of {self.capacity} or more (env.max_geoms / --max-geoms); "
                f"slots {slots}",
                *([f"  meshes         {self.type_counts.get('mesh', 0)} mesh geoms, {self.triangles} triangles: a "
                   f"triangle table of {self.triangle_capacity} or more (env.max_triangles / "
                   "--max-triangles); they collide as the box or cylinder round their hull"] if self.triangles else []),
                "  inferred from the geometry (names are optional):",
                *self.inferred,
                *(f"  note: {n}" for n in self.notes),
            ]
        )


@dataclass(frozen=True)
class FreeMap:
    """Rasterised floor at `res` m: cell (i, j) centre is (ox + (j + 0.5) res, oy + (i + 0.5) res).

    floor:    bool[H, W] navigable floor (floor boxes, or what obstacles enclose on a plane floor)
    occupied: bool[H, W] covered by geometry in the obstacle band
    free:     bool[H, W] floor and not occupied
    """

    floor: np.ndarray
    occupied: np.ndarray
    free: np.ndarray
    origin: tuple[float, float]
    res: float

    def cell(self, x: float, y: float) -> tuple[int, int]:
        return int((y - self.origin[1]) / self.res), int((x - self.origin[0]) / self.res)


def load_model(path: str | Path) -> mujoco.MjModel:
    """Compile the MJCF file, turning MuJoCo's errors into a `SceneError` that names the file."""
    path = Path(path)
    if not path.is_file():
        raise SceneError(f"{path}: file not found; pass the path of a scene .xml file")
    try:
        return mujoco.MjModel.from_xml_path(str(path))
    except ValueError as e:
        raise SceneError(
            f"{path}: MuJoCo could not load the scene: {' '.join(str(e).split())} -- fix the XML there"
        ) from e


def _convert(model: mujoco.MjModel, source: str):
    """The loader's table (at the smallest capacity that holds the scene), used slots, the inferred structure and
    that capacity."""
    table, n, _, structure, _ = L.convert(model, None, source)
    return table, n, structure, table.capacity


def check_model(model: mujoco.MjModel, source: str) -> None:
    """Structural checks: finite numbers, static (no joints), supported geom types/poses, a floor (SceneError)."""
    bad = non_finite_field(model)
    if bad:
        raise SceneError(f"{source}: {bad} is NaN or infinite; give finite numbers in the XML")
    L.check_static(model, source)
    table, _, structure, _ = _convert(model, source)
    if not any(inf.role == "floor" for _, inf in structure):
        raise SceneError(
            f"{source}: no floor geoms: add a plane at z = 0 inside walls, or thin boxes with their top at z = 0 "
            "(one per room, e.g. pos z = -half height); any names"
        )


def fill_convex(grid: np.ndarray, xy: np.ndarray, origin, res: float) -> None:
    """Set the cells of `grid` whose centres lie inside the convex hull of the points `xy` (float[N, 2])."""
    hull = cv2.convexHull(xy.astype(np.float32)).reshape(-1, 2).astype(np.float64)
    if len(hull) < 3:
        return
    d = np.roll(hull, -1, axis=0)
    if np.sum(hull[:, 0] * d[:, 1] - d[:, 0] * hull[:, 1]) < 0:  # make it counter-clockwise
        hull = hull[::-1]
    j0, i0 = np.floor((hull.min(0) - origin) / res).astype(int)
    j1, i1 = np.ceil((hull.max(0) - origin) / res).astype(int)
    j0, i0 = max(j0, 0), max(i0, 0)
    j1, i1 = min(j1, grid.shape[1]), min(i1, grid.shape[0])
    if j1 <= j0 or i1 <= i0:
        return
    cx = origin[0] + (np.arange(j0, j1) + 0.5) * res
    cy = origin[1] + (np.arange(i0, i1) + 0.5) * res
    inside = np.ones((i1 - i0, j1 - j0), bool)
    for a, b in zip(hull, np.roll(hull, -1, axis=0), strict=True):
        e = b - a
        inside &= (e[0] * (cy[:, None] - a[1]) - e[1] * (cx[None, :] - a[0])) >= -1e-9
    grid[i0:i1, j0:j1] |= inside.astype(grid.dtype)


def _free_map(table: G.SceneGeoms, res: float) -> FreeMap:
    floor, occ, mapg = L.floor_region(table, res)
    return FreeMap(floor, occ, floor & ~occ, mapg.origin, res)


def free_space_map(
    model: mujoco.MjModel,
    res: float = MAP_RES_M,
    band: tuple[float, float] = (OBSTACLE_LOW_M, OBSTACLE_HIGH_M),
    source: str = "scene",
) -> FreeMap:
    """Navigable floor minus footprints of geometry inside the height band, rasterised at `res` - the ground-truth
    map's rule (`maps.ground_truth.floor_and_occupancy`, on the loader's geom table)."""
    if tuple(band) != (OBSTACLE_LOW_M, OBSTACLE_HIGH_M):
        raise ValueError(f"band {band}: the ground truth uses ({OBSTACLE_LOW_M}, {OBSTACLE_HIGH_M})")
    table, _, _, _ = _convert(model, source)
    return _free_map(table, res)


def largest_free_component(free: np.ndarray) -> np.ndarray:
    """bool mask of the largest 4-connected component of `free` (all False when there is none)."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(free.astype(np.uint8), connectivity=4)
    if n <= 1:
        return np.zeros_like(free, bool)
    return labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))


def summarise(model: mujoco.MjModel, source: str) -> SceneSummary:
    """Run every check on a compiled model and return its summary (raises SceneError)."""
    check_model(model, source)
    table, _, structure, cap = _convert(model, source)
    fm = _free_map(table, MAP_RES_M)
    cell = fm.res**2
    if not fm.floor.any():
        has_plane = any(it.kind == "plane" for it, _ in structure)
        raise SceneError(
            f"{source}: no enclosed free floor: "
            + (
                "the plane floor is not enclosed by walls or furniture (the outside leaks in through a gap in the "
                f"{OBSTACLE_LOW_M}-{OBSTACLE_HIGH_M} m band); close the walls around the rooms, or add floor boxes"
                if has_plane
                else "the floor boxes are all covered"
            )
        )
    largest = float(largest_free_component(fm.free).sum()) * cell
    if largest < MIN_FREE_M2:
        raise SceneError(
            f"{source}: no connected free floor of at least {MIN_FREE_M2} m2 (largest {largest:.2f} m2): the "
            f"floor is covered by geometry between {OBSTACLE_LOW_M} and {OBSTACLE_HIGH_M} m; move or shrink "
            "furniture, or enlarge the floor"
        )
    items = [it for it, _ in structure]
    inferred = [inf for _, inf in structure]
    classes = [SEMANTIC_CLASSES[inf.cls] for inf in inferred]
    class_counts = {c: classes.count(c) for c in SEMANTIC_CLASSES if c in classes}
    kinds = [it.kind for it in items]
    type_counts = {k: kinds.count(k) for k in ("box", "cylinder", "capsule", "sphere", "ellipsoid", "mesh", "plane")
                   if k in kinds}
    roles = [inf.role for inf in inferred]
    role_counts = {r: roles.count(r) for r in S.ROLES if r in roles}
    finite = [it for it in items if it.kind != "plane"]
    lo = np.min([it.lo for it in finite], axis=0) if finite else np.zeros(3)
    hi = np.max([it.hi for it in finite], axis=0) if finite else np.zeros(3)
    typ = np.asarray(table.type)[np.asarray(table.valid)]
    slots = {G.GEOM_TYPE_NAMES[t]: int(np.sum(np.vectorize(L.slot_type)(typ) == t))
             for t in (G.BOX, G.CYLINDER, G.SPHERE) if typ.size}
    lights = L.extract_lights(model)
    notes = list(L.unsupported_lights(model))
    n_spot = int(np.sum(np.asarray(lights.valid) & ~np.asarray(lights.directional)))
    n_dir = int(np.sum(np.asarray(lights.valid) & np.asarray(lights.directional)))
    light_line = (f"  lights        {n_spot} spot, {n_dir} directional"
                  + (", headlight on" if model.vis.headlight.active else ", headlight off")
                  + " (a <light> without a type is a spotlight: cutoff 45 deg, exponent 10)")
    shadows = int(np.sum(np.asarray(lights.castshadow) & np.asarray(lights.valid)))
    if shadows:
        notes.append(f"{shadows} light(s) cast shadows in MuJoCo's OpenGL renderer; the JAX renderer draws no shadows "
                     "(set castshadow=\"false\" for an exact match)")
    if np.any(model.mat_reflectance > 0):
        notes.append("reflective materials (reflectance > 0) are drawn without reflections by the JAX renderer")
    hidden = sum(1 for g in range(model.ngeom) if model.geom_rgba[g, 3] <= 0 or model.geom_group[g] >= 3)
    if hidden:
        notes.append(f"{hidden} geom(s) are invisible (alpha 0 or group >= 3): not drawn, mapped or collided with")
    floors = [it for it, inf in structure if inf.role == "floor"]
    model_name = bytes(model.names).split(b"\0", 1)[0].decode()  # the model name comes first in names
    return SceneSummary(
        path=source,
        name=model_name or Path(source).stem,
        bbox_min=tuple(float(v) for v in lo),
        bbox_max=tuple(float(v) for v in hi),
        floor_area_m2=float(fm.floor.sum()) * cell,
        num_rooms=len(floors),
        free_area_m2=float(fm.free.sum()) * cell,
        largest_free_m2=largest,
        num_geoms=len(items),
        num_lights=int(model.nlight),
        class_counts=class_counts,
        type_counts=type_counts,
        role_counts=role_counts,
        capacity=cap,
        slots=slots,
        triangles=0 if table.mesh is None else int(np.sum(np.asarray(table.mesh.valid))),
        triangle_capacity=table.triangle_capacity,
        inferred=tuple(S.describe(items, inferred) + [light_line]),
        notes=tuple(notes),
    )


def validate_scene(path: str | Path) -> SceneSummary:
    """Load and check a scene file; return its summary or raise SceneError."""
    return summarise(load_model(path), str(path))


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if not args or args[0] in ("-h", "--help"):
        print(__doc__.strip())
        return 0 if args else 2
    status = 0
    for path in args:
        try:
            print(validate_scene(path).format())
        except SceneError as e:
            print(f"error: {e}", file=sys.stderr)
            status = 1
    return status


if __name__ == "__main__":
    sys.exit(main())
