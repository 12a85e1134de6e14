"""Check a scene MJCF against docs/CONVENTIONS.md and summarise it.

    python -m scenes.validate FILE.xml [FILE.xml ...]

Prints name, bounding box, floor area, rooms (floor geoms), free floor area and geom counts, or a clear error
naming the file, the geom / field and the fix (exit code 1).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import cv2
import mujoco
import numpy as np

from tvenet_jax.constants import (
    MAP_RES_M,
    OBSTACLE_HIGH_M,
    OBSTACLE_LOW_M,
    SEMANTIC_CLASSES,
    semantic_class_of,
)

SUPPORTED = {
    int(mujoco.mjtGeom.mjGEOM_BOX): "box",
    int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
    int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere",
    int(mujoco.mjtGeom.mjGEOM_PLANE): "plane",
}
MIN_FREE_M2 = 1.0
FLOOR_TOP_TOL_M = 0.01


class SceneError(ValueError):
    """A scene file breaking the scene conventions; the message names the file, the geom/field and the fix."""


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

    def format(self) -> str:
        lo = ", ".join(f"{v:.2f}" for v in self.bbox_min)
        hi = ", ".join(f"{v:.2f}" for v in self.bbox_max)
        classes = ", ".join(f"{k} {v}" for k, v in self.class_counts.items())
        types = ", ".join(f"{k} {v}" for k, v in self.type_counts.items())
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
            ]
        )


@dataclass(frozen=True)
class FreeMap:
    """Rasterised floor at `res` m: cell (i, j) centre is (ox + (j + 0.5) res, oy + (i + 0.5) res).

    floor:    bool[H, W] navigable floor footprint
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


def _name(model: mujoco.MjModel, obj: mujoco.mjtObj, i: int) -> str:
    return mujoco.mj_id2name(model, obj, i) or f"#{i} (unnamed)"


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


def non_finite_field(model: mujoco.MjModel) -> str | None:
    """'geom 'name' pos' (etc.) of the first geom or light with a NaN/inf coordinate, size or orientation."""
    for kind, obj, n, fields in (
        ("geom", mujoco.mjtObj.mjOBJ_GEOM, model.ngeom, ("geom_pos", "geom_size", "geom_quat", "geom_rgba")),
        ("light", mujoco.mjtObj.mjOBJ_LIGHT, model.nlight, ("light_pos", "light_dir", "light_diffuse")),
    ):
        for field in fields:
            values = np.asarray(getattr(model, field, np.zeros((n, 0))))
            bad = np.flatnonzero(~np.isfinite(values.reshape(n, -1)).all(axis=1)) if n else []
            if len(bad):
                return f"{kind} {_name(model, obj, int(bad[0]))!r} {field.split('_', 1)[1]}"
    return None


def check_model(model: mujoco.MjModel, source: str) -> None:
    """Structural checks: finite numbers, geom types, no bodies/joints, materials, floors (raises SceneError)."""
    bad = non_finite_field(model)
    if bad:
        raise SceneError(f"{source}: {bad} is NaN or infinite; give finite numbers in the XML")
    if model.nbody > 1 or model.njnt > 0:
        bodies = ", ".join(repr(_name(model, mujoco.mjtObj.mjOBJ_BODY, i)) for i in range(1, model.nbody))
        raise SceneError(
            f"{source}: found {model.nbody - 1} body(ies) ({bodies}) and {model.njnt} joint(s); a scene "
            "holds only static geoms and lights directly in <worldbody> - the robot is inserted by the "
            "loader, so move static geoms into <worldbody> and delete the bodies and joints"
        )
    floors = 0
    for i in range(model.ngeom):
        name = _name(model, mujoco.mjtObj.mjOBJ_GEOM, i)
        gtype = int(model.geom_type[i])
        if gtype not in SUPPORTED:
            kind = mujoco.mjtGeom(gtype).name.removeprefix("mjGEOM_").lower()
            raise SceneError(
                f"{source}: geom {name!r} has type '{kind}', which scenes do not support; "
                "use box, cylinder or sphere (or a plane for the floor)"
            )
        cls = SEMANTIC_CLASSES[semantic_class_of(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, i))]
        if gtype == mujoco.mjtGeom.mjGEOM_PLANE and cls != "floor":
            raise SceneError(
                f"{source}: plane geom {name!r} is not a floor; planes are only allowed as the floor, "
                "so name it 'floor' (or 'floor_0') or replace it with a box"
            )
        if model.geom_matid[i] < 0:
            raise SceneError(
                f'{source}: geom {name!r} has no material; give every geom material="..." '
                '(define one in <asset>, e.g. <material name="grey" rgba="0.5 0.5 0.5 1"/>)'
            )
        if cls == "floor":
            floors += 1
            if gtype == mujoco.mjtGeom.mjGEOM_BOX:
                top = float(model.geom_pos[i, 2] + _half_extents(model, i)[2])
                if abs(top) > FLOOR_TOP_TOL_M:
                    raise SceneError(
                        f"{source}: floor geom {name!r} has its top at z = {top:.3f} m; floor tops "
                        "must be at z = 0 (set pos z = -half height)"
                    )
            elif gtype == mujoco.mjtGeom.mjGEOM_PLANE:
                if abs(float(model.geom_pos[i, 2])) > FLOOR_TOP_TOL_M or abs(_rot(model, i)[2, 2] - 1) > 1e-6:
                    raise SceneError(
                        f"{source}: floor plane {name!r} must be horizontal at z = 0; set pos "
                        '"x y 0" and no rotation'
                    )
            else:
                raise SceneError(f"{source}: floor geom {name!r} must be a box (one per room) or a plane")
    if floors == 0:
        raise SceneError(
            f"{source}: no floor geoms; add one thin box per room named 'floor_<k>' with its top at "
            "z = 0 (or a plane named 'floor')"
        )


def _rot(model: mujoco.MjModel, i: int) -> np.ndarray:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, model.geom_quat[i])
    return m.reshape(3, 3)


def _half_extents(model: mujoco.MjModel, i: int) -> np.ndarray:
    return np.abs(_rot(model, i)) @ _local_half(model, i)


def _local_half(model: mujoco.MjModel, i: int) -> np.ndarray:
    s = model.geom_size[i]
    gtype = int(model.geom_type[i])
    if gtype == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return np.array([s[0], s[0], s[1]])
    if gtype == mujoco.mjtGeom.mjGEOM_SPHERE:
        return np.array([s[0]] * 3)
    return np.array(s, float)


def _hull_points(model: mujoco.MjModel, i: int) -> np.ndarray:
    """World points float[N, 3] whose hull contains geom i (boxes exactly, round shapes conservatively)."""
    pos, rot, s = model.geom_pos[i], _rot(model, i), model.geom_size[i]
    gtype = int(model.geom_type[i])
    if gtype == mujoco.mjtGeom.mjGEOM_BOX:
        signs = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)], float)
        local = signs * s
    else:
        n = 16
        ang = 2 * np.pi * np.arange(n) / n
        r = s[0] / np.cos(np.pi / n)
        ring = np.stack([r * np.cos(ang), r * np.sin(ang), np.zeros(n)], 1)
        if gtype == mujoco.mjtGeom.mjGEOM_CYLINDER:
            local = np.concatenate([ring + (0, 0, s[1]), ring - (0, 0, s[1])])
        else:  # sphere: its horizontal footprint is the equator disc; its z-extent is +-r
            local = np.concatenate([ring, [[0, 0, s[0]], [0, 0, -s[0]]]])
    return pos + local @ rot.T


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


def free_space_map(
    model: mujoco.MjModel,
    res: float = MAP_RES_M,
    band: tuple[float, float] = (OBSTACLE_LOW_M, OBSTACLE_HIGH_M),
    source: str = "scene",
) -> FreeMap:
    """Floor footprint minus footprints of geometry inside the height band, rasterised at `res`."""
    classes = [
        SEMANTIC_CLASSES[semantic_class_of(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, i))]
        for i in range(model.ngeom)
    ]
    is_plane = model.geom_type == mujoco.mjtGeom.mjGEOM_PLANE
    pts = {i: _hull_points(model, i) for i in range(model.ngeom) if not is_plane[i]}
    floor_ids = [i for i in pts if classes[i] == "floor"]
    if is_plane.any():
        walls = [pts[i] for i in pts if classes[i] == "wall"]
        if not walls and not floor_ids:
            raise SceneError(
                f"{source}: a plane floor needs walls to bound the navigable area; add wall_<k> "
                "boxes around it or use floor boxes"
            )
        extra = np.concatenate(walls) if walls else np.zeros((0, 3))
    else:
        extra = np.zeros((0, 3))
    floor_pts = np.concatenate([pts[i] for i in floor_ids] + [extra])
    lo = np.floor(floor_pts[:, :2].min(0) / res) * res - res
    hi = np.ceil(floor_pts[:, :2].max(0) / res) * res + res
    shape = (int(round((hi[1] - lo[1]) / res)), int(round((hi[0] - lo[0]) / res)))
    floor = np.zeros(shape, np.uint8)
    for i in floor_ids:
        fill_convex(floor, pts[i][:, :2], lo, res)
    if is_plane.any() and len(extra):
        wlo, whi = extra[:, :2].min(0), extra[:, :2].max(0)
        fill_convex(floor, np.array([wlo, (whi[0], wlo[1]), whi, (wlo[0], whi[1])]), lo, res)
    occ = np.zeros(shape, np.uint8)
    for i, p in pts.items():
        if classes[i] != "floor" and p[:, 2].max() > band[0] and p[:, 2].min() < band[1]:
            fill_convex(occ, p[:, :2], lo, res)
    floor_b, occ_b = floor.astype(bool), occ.astype(bool)
    return FreeMap(floor_b, occ_b, floor_b & ~occ_b, (float(lo[0]), float(lo[1])), res)


def largest_free_component(free: np.ndarray) -> np.ndarray:
    """bool mask of the largest 4-connected component of `free` (all False when there is none)."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(free.astype(np.uint8), connectivity=4)
    if n <= 1:
        return np.zeros_like(free, bool)
    return labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))


def summarise(model: mujoco.MjModel, source: str) -> SceneSummary:
    """Run every check on a compiled model and return its summary (raises SceneError)."""
    check_model(model, source)
    fm = free_space_map(model, source=source)
    cell = fm.res**2
    largest = float(largest_free_component(fm.free).sum()) * cell
    if largest < MIN_FREE_M2:
        raise SceneError(
            f"{source}: no connected free floor of at least {MIN_FREE_M2} m2 (largest {largest:.2f} m2): the "
            f"floor is covered by geometry between {OBSTACLE_LOW_M} and {OBSTACLE_HIGH_M} m; move or shrink "
            "furniture, or enlarge the floor"
        )
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, i) for i in range(model.ngeom)]
    classes = [SEMANTIC_CLASSES[semantic_class_of(n)] for n in names]
    class_counts = {c: classes.count(c) for c in SEMANTIC_CLASSES if c in classes}
    types = [SUPPORTED[int(t)] for t in model.geom_type]
    type_counts = {t: types.count(t) for t in SUPPORTED.values() if t in types}
    pts = np.concatenate(
        [
            _hull_points(model, i)
            for i in range(model.ngeom)
            if model.geom_type[i] != mujoco.mjtGeom.mjGEOM_PLANE
        ]
        or [np.zeros((1, 3))]
    )
    model_name = bytes(model.names).split(b"\0", 1)[0].decode()  # the model name comes first in names
    return SceneSummary(
        path=source,
        name=model_name or Path(source).stem,
        bbox_min=tuple(float(v) for v in pts.min(0)),
        bbox_max=tuple(float(v) for v in pts.max(0)),
        floor_area_m2=float(fm.floor.sum()) * cell,
        num_rooms=class_counts.get("floor", 0),
        free_area_m2=float(fm.free.sum()) * cell,
        largest_free_m2=largest,
        num_geoms=int(model.ngeom),
        num_lights=int(model.nlight),
        class_counts=class_counts,
        type_counts=type_counts,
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
