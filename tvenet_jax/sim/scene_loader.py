"""Load a scene MJCF (generated or hand-written), insert the Jetbot and derive everything the env needs.

`load_scene(path, ...)` returns a `LoadedScene` with
- `mj_model`: the scene with the robot inserted (for MuJoCo's OpenGL renderer, videos and the C physics),
- `geoms`: the padded `SceneGeoms` table that the JAX renderer and the ground-truth maps read,
- `lights`: the scene lights for the JAX renderer,
- bounds of the apartment (for the map origin), the structure inferred from the geometry (`structure`).

MJCF as people write it: static bodies (no joints; their frames are composed into the geoms' world poses),
`<default>` classes, `<include>`, `rgba` without a material, materials with or without textures. Supported static
geoms: boxes (any rotation that keeps one box axis vertical), upright cylinders and capsules (a capsule is its
cylinder plus two spheres, the same solid), spheres, ellipsoids (any rotation), meshes (their triangles go to the
table's `mesh`, `sim.mesh_loader`) and one horizontal plane at z = 0 as the floor. Names are optional: floors,
walls and the navigable area come from the geometry (`tvenet_jax.sim.structure`); a name whose prefix is a class
(`bed_0`) only sets the semantic class. Conventions: docs/CONVENTIONS.md.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import cv2
import mujoco
import numpy as np

from tvenet_jax.constants import CLASS_ID, SEMANTIC_CLASSES
from tvenet_jax.render.raycast import Lights
from tvenet_jax.sim import geoms as G
from tvenet_jax.sim import mesh_loader as ML
from tvenet_jax.sim import structure as S
from tvenet_jax.sim.jetbot import JetbotConfig, add_jetbot

MAX_LIGHTS = 4  # light slots of the JAX renderer (each costs per pixel)
GL_MAX_LIGHTS = 8  # OpenGL's fixed-function lights: MuJoCo's GL renderer draws the headlight + the first 7
ROBOT_TOP_M = 0.2  # geoms starting above this height pass over the robot
COLLISION_TOP_MARGIN_M = 0.05  # mesh collision boxes reach this far above ROBOT_TOP_M
MAP_MARGIN_M = 0.5  # free space kept around the apartment inside an allocentric map (odometry drift)
UPRIGHT_TOL = 1e-4  # |cos| of an axis to world z above 1 - tol: vertical
SUPPORTED = (
    "box (any rotation that keeps a box axis vertical), upright cylinder or capsule, sphere, ellipsoid, mesh (OBJ/STL "
    "or inline vertex/face, untextured), and one horizontal plane at z = 0 as the floor"
)
_MJ = mujoco.mjtGeom
_KIND = {
    _MJ.mjGEOM_BOX: "box",
    _MJ.mjGEOM_CYLINDER: "cylinder",
    _MJ.mjGEOM_CAPSULE: "capsule",
    _MJ.mjGEOM_SPHERE: "sphere",
    _MJ.mjGEOM_ELLIPSOID: "ellipsoid",
    _MJ.mjGEOM_PLANE: "plane",
    _MJ.mjGEOM_MESH: "mesh",
}
MAX_PLANE_GRID = 200  # mjMAXPLANEGRID


class SceneError(ValueError):
    """A scene file that cannot be used; the message names the file, the element and the fix."""


@dataclasses.dataclass(frozen=True)
class LoadedScene:
    name: str
    path: str
    mj_model: mujoco.MjModel
    geoms: G.SceneGeoms  # numpy arrays, capacity G
    lights: Lights  # numpy arrays
    bounds: tuple[float, float, float, float]  # xmin, ymin, xmax, ymax of the apartment
    num_geoms: int  # used slots
    geom_class: np.ndarray | None = None  # int32[mj_model.ngeom] semantic class of every geom (-1: not drawn)
    structure: tuple = ()  # (Item, Inferred) per static scene geom, for `scenes.validate`
    slot_counts: tuple = ()  # ((type, used slots), ...) of the table
    slot_geom: np.ndarray | None = None  # int32[G] the mj_model geom id of every slot (-1: unused)
    # the collision shapes of the collidable mesh geoms (`mesh_loader.collision_shape`): ((type, pos, rot, size), ..)
    mesh_colliders: tuple = ()
    num_triangles: int = 0  # mesh triangles in geoms.mesh

    @property
    def center(self) -> tuple[float, float]:
        x0, y0, x1, y1 = self.bounds
        return (0.5 * (x0 + x1), 0.5 * (y0 + y1))

    def map_cells(self, res: float = 0.05, margin: float = MAP_MARGIN_M, multiple: int = 16) -> int:
        """Side M (cells, a multiple of `multiple`) of the smallest centred allocentric map that holds the
        apartment with `margin` metres of room on every side (for odometry drift)."""
        x0, y0, x1, y1 = self.bounds
        need = max(x1 - x0, y1 - y0) + 2 * margin
        return int(math.ceil(need / res / multiple - 1e-9)) * multiple


@dataclasses.dataclass
class _Part:
    """One table row: a geom, or one piece of a capsule."""

    gid: int
    gtype: int
    pos: np.ndarray
    rot: np.ndarray
    size: np.ndarray


def _compile(spec: mujoco.MjSpec, where: str) -> mujoco.MjModel:
    try:
        return spec.compile()
    except Exception as e:  # MuJoCo raises ValueError with its own message
        raise SceneError(f"{where}: MuJoCo cannot compile the scene: {e}{_mesh_hint(spec, str(e))}") from e


def _mesh_hint(spec: mujoco.MjSpec, message: str) -> str:
    """' (mesh 'name' is read from FILE: ...)' when MuJoCo's error names a mesh asset that comes from a file."""
    for mesh in spec.meshes:
        if mesh.file and f"'{mesh.name}'" in message:
            folder = Path(spec.modelfiledir or ".") / (spec.meshdir or "")
            return (f" (mesh {mesh.name!r} is read from {folder / mesh.file}: fix or re-export that OBJ/STL file - "
                    "it needs at least 4 vertices and triangle faces)")
    return ""


def read_spec(path: str | Path) -> mujoco.MjSpec:
    path = Path(path)
    if not path.is_file():
        raise SceneError(f"{path}: no such scene file (give the path of an MJCF .xml written by scenes.generate)")
    try:
        return mujoco.MjSpec.from_file(str(path))
    except Exception as e:
        raise SceneError(f"{path}: not a valid MJCF file: {e}") from e


def check_static(model: mujoco.MjModel, where: str) -> None:
    """Bodies are fine when nothing moves: a joint (a robot, a door on a hinge) is an error naming its body."""
    if model.njnt == 0:
        return
    j = 0
    body = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(model.jnt_bodyid[j])) or "(unnamed body)"
    joint = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or "(unnamed joint)"
    raise SceneError(
        f"{where}: body {body!r} has joint {joint!r} ({model.njnt} joint(s) in all); a scene is static: bodies may "
        "group furniture but must have no joints (remove the <joint>/<freejoint> elements; a robot in the file must "
        "go - the loader inserts the Jetbot itself)"
    )


def _texture_tile(m: mujoco.MjModel, texid: int) -> np.ndarray:
    h, w, c = int(m.tex_height[texid]), int(m.tex_width[texid]), int(m.tex_nchannel[texid])
    adr = int(m.tex_adr[texid])
    data = np.asarray(m.tex_data[adr : adr + h * w * c], np.uint8).reshape(h, w, c)
    if m.tex_type[texid] != mujoco.mjtTexture.mjTEXTURE_2D:
        data = data[: min(h, w)]  # cube/skybox: use the first face
    rgb = data[..., :3] if c >= 3 else np.repeat(data[..., :1], 3, axis=-1)
    tile = cv2.resize(rgb, (G.TEX_SIZE, G.TEX_SIZE), interpolation=cv2.INTER_AREA)
    return tile.astype(np.float32) / 255.0


def geom_name(m: mujoco.MjModel, gid: int) -> str:
    return mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, gid) or ""


def _label(m: mujoco.MjModel, gid: int) -> str:
    name = geom_name(m, gid)
    if name:
        return repr(name)
    body = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[gid]))
    return f"#{gid} (unnamed{', in body ' + repr(body) if body else ''})"


def _vertical_axis(rot: np.ndarray) -> int | None:
    k = int(np.argmax(np.abs(rot[2])))
    return k if abs(rot[2, k]) > 1.0 - UPRIGHT_TOL else None


def _tilted(m, gid, kind, rot, where) -> SceneError:
    tilt = math.degrees(math.acos(min(1.0, float(np.max(np.abs(rot[2]))) if kind == "box" else abs(rot[2, 2]))))
    return SceneError(
        f"{where}: geom {_label(m, gid)} ({kind}) is tilted {tilt:.1f} deg off vertical; static geoms may only turn "
        f"about the vertical axis. Supported: {SUPPORTED} (make it upright or split it into upright boxes)"
    )


def _parts(m: mujoco.MjModel, gid: int, pos, rot, where: str) -> list[_Part]:
    """Table rows of one geom in the world frame (raises SceneError for what the tables cannot hold exactly)."""
    t = int(m.geom_type[gid])
    s = np.array(m.geom_size[gid], np.float64)
    if t not in _KIND:
        kind = mujoco.mjtGeom(t).name.removeprefix("mjGEOM_").lower()
        hint = " (use a plane at z = 0 or floor boxes instead)" if kind == "hfield" else ""
        raise SceneError(f"{where}: geom {_label(m, gid)} has type {kind!r}{hint}; scenes support {SUPPORTED}")
    kind = _KIND[t]
    if kind == "plane":
        if rot[2, 2] < 1.0 - UPRIGHT_TOL or abs(pos[2]) > S.FLOOR_TOL_M:
            raise SceneError(
                f"{where}: plane {_label(m, gid)} is not a horizontal floor at z = 0 (normal z {rot[2, 2]:.3f}, "
                f"height {pos[2]:.3f} m); a plane may only be the floor: give it pos \"x y 0\" and no rotation, and "
                "use boxes for walls"
            )
        return [_Part(gid, G.PLANE, pos, rot, s)]
    if kind == "box":
        k = _vertical_axis(rot)
        if k is None:
            raise _tilted(m, gid, kind, rot, where)
        if k != 2:  # re-label the axes so that local z is the vertical one (the same box)
            i, j = [a for a in (0, 1, 2) if a != k]
            cols = rot[:, [i, j, k]].copy()
            if np.linalg.det(cols) < 0:
                cols[:, 0] *= -1
            return [_Part(gid, G.BOX, pos, cols, s[[i, j, k]])]
        return [_Part(gid, G.BOX, pos, rot, s)]
    if kind in ("cylinder", "capsule"):
        if abs(rot[2, 2]) <= 1.0 - UPRIGHT_TOL:
            raise _tilted(m, gid, kind, rot, where)
        cyl = _Part(gid, G.CYLINDER, pos, rot, np.array([s[0], s[1], 0.0]))
        if kind == "cylinder":
            return [cyl]
        axis = rot[:, 2] * s[1]
        ball = np.array([s[0], 0.0, 0.0])
        return [cyl, _Part(gid, G.SPHERE, pos + axis, rot, ball), _Part(gid, G.SPHERE, pos - axis, rot, ball)]
    if kind == "sphere":
        return [_Part(gid, G.SPHERE, pos, rot, np.array([s[0], 0.0, 0.0]))]
    return [_Part(gid, G.ELLIPSOID, pos, rot, s)]


def _mjv_size(t: int, s: np.ndarray) -> np.ndarray:
    """The scaling MuJoCo's OpenGL renderer applies to its unit builtin shapes (`mjv_initGeom`)."""
    if t in (_MJ.mjGEOM_CYLINDER, _MJ.mjGEOM_CAPSULE):
        return np.array([s[0], s[0], s[1]])
    if t == _MJ.mjGEOM_SPHERE:
        return np.array([s[0]] * 3)
    return np.asarray(s, np.float64)


def _appearance(m: mujoco.MjModel, gid: int):
    """(rgba, tile, (scale_s, scale_t), specular, shininess, emission) as MuJoCo's OpenGL renderer draws geom gid:
    its `setMaterial` rules and the texture matrix of `settexture` (texrepeat, times the mjv size if texuniform)."""
    mat = int(m.geom_matid[gid])
    geom_rgba = np.array(m.geom_rgba[gid], np.float32)
    default = np.allclose(geom_rgba, [0.5, 0.5, 0.5, 1.0], atol=0, rtol=0)
    rgba = np.array(m.mat_rgba[mat], np.float32) if (mat >= 0 and default) else geom_rgba  # mjv setMaterial
    spec, shiny, emis = G.MJ_SPECULAR, G.MJ_SHININESS, 0.0
    tile = np.ones((G.TEX_SIZE, G.TEX_SIZE, 3), np.float32)
    scale = None
    if mat >= 0:
        spec, shiny, emis = float(m.mat_specular[mat]), float(m.mat_shininess[mat]), float(m.mat_emission[mat])
        texid = int(m.mat_texid[mat, int(mujoco.mjtTextureRole.mjTEXROLE_RGB)])
        if texid >= 0:
            tile = _texture_tile(m, texid)  # cube textures: mapped like 2-D ones (an approximation)
            rep = np.array(m.mat_texrepeat[mat], np.float64)
            scl = np.where(rep > 0, rep, 1.0)
            size = _mjv_size(int(m.geom_type[gid]), m.geom_size[gid])[:2]
            if m.mat_texuniform[mat]:
                scl = np.where(size > 0, scl * size, scl)
            scale = (float(scl[0]), float(scl[1]))
    return rgba, tile, scale, spec, shiny, emis


_UV_MODE = {G.BOX: G.UV_BOX, G.SPHERE: G.UV_SPHERE, G.ELLIPSOID: G.UV_SPHERE, G.CYLINDER: G.UV_CYLINDER}


def _uv(part: _Part, k: int, n_parts: int, scale, plane_size) -> np.ndarray:
    """`SceneGeoms.uv` row of part k of a geom (a capsule: cylinder, top cap, bottom cap)."""
    if scale is None:
        return np.zeros(3, np.float32)
    if part.gtype == G.PLANE:
        mode = G.UV_PLANE if (plane_size[0] > 0 and plane_size[1] > 0) else G.UV_PLANE_INF
    elif n_parts == 3 and k > 0:
        mode = G.UV_CAP_TOP if k == 1 else G.UV_CAP_BOTTOM
    else:
        mode = _UV_MODE[part.gtype]
    return np.array([scale[0], scale[1], mode], np.float32)


def _plane_tess(m: mujoco.MjModel, gid: int) -> np.ndarray:
    """(a_x, a_y, d_x, d_y, q_x, q_y) of MuJoCo's plane grid (`makePlane` / `addGeomsInRange` recentring)."""
    zfar = m.vis.map.zfar * m.stat.extent
    out = np.zeros(6)
    mat = int(m.geom_matid[gid])
    for k in range(2):
        sz, spacing = float(m.geom_size[gid, k]), float(m.geom_size[gid, 2])
        if sz > 0:
            sz2 = max(spacing, sz / (MAX_PLANE_GRID - 2))
            nn = int(math.floor(sz / max(mujoco.mjMINVAL, sz2)))
            nn -= nn % 2
            out[k], out[2 + k], out[4 + k] = -sz + (sz - nn * sz2), 2 * sz2, 0.0
        else:
            rep = float(m.mat_texrepeat[mat, k]) if mat >= 0 else 0.0
            sx = 2.0 / rep if rep > 0 else 2.1 * zfar / (MAX_PLANE_GRID - 2)
            d = (2.1 * zfar + 2 * sx) / MAX_PLANE_GRID
            out[k], out[2 + k], out[4 + k] = 0.0, d, 2 * sx
    return out


def _capacity_for(counts: dict[int, int], start: int) -> int:
    """Smallest capacity >= start (a multiple of 16) whose typed slot ranges hold `counts` slots per type."""
    cap = max(16, -(-start // 16) * 16)
    while True:
        r = G.type_ranges(cap)
        if all(n <= r[t][1] - r[t][0] for t, n in counts.items()):
            return cap
        cap += 16


@dataclasses.dataclass
class _MeshPart:
    """A mesh geom's world triangles float64[n, 3, 3] and vertex normals float64[n, 3, 3] (no table slots)."""

    gid: int
    vert: np.ndarray
    normal: np.ndarray


def _mesh_part(m: mujoco.MjModel, gid: int, pos, rot, appearance, where: str) -> _MeshPart:
    if appearance[2] is not None:
        mat = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_MATERIAL, int(m.geom_matid[gid])) or "(unnamed)"
        raise SceneError(
            f"{where}: mesh geom {_label(m, gid)} (mesh {ML.mesh_name(m, gid)!r}) uses the textured material "
            f"{mat!r}; meshes are drawn untextured here: colour it with rgba or a material without a texture"
        )
    vert, normal = ML.mesh_triangles(m, gid, pos, rot)
    if len(vert) == 0:
        raise SceneError(
            f"{where}: mesh geom {_label(m, gid)} (mesh {ML.mesh_name(m, gid)!r}) has no faces of non-zero area; "
            "give the mesh faces (an OBJ/STL with triangles, or face=\"...\" with vertex=\"...\")"
        )
    return _MeshPart(gid, vert, normal)


def mesh_colliders(m: mujoco.MjModel, table: G.SceneGeoms, classes: np.ndarray) -> tuple:
    """((type, pos, rot, size), ...) the upright box or cylinder bounding the convex hull, up to the robot's
    height, of every drawn, collidable mesh geom reaching below ROBOT_TOP_M (`mesh_loader.collision_shape`), in
    geom order."""
    if table.mesh is None:
        return ()
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    out = []
    for gid in range(m.ngeom):
        if not ML.is_mesh(m, gid) or classes[gid] < 0 or not (m.geom_contype[gid] or m.geom_conaffinity[gid]):
            continue
        rot = np.array(d.geom_xmat[gid], np.float64).reshape(3, 3)
        vert, _ = ML.mesh_triangles(m, gid, np.array(d.geom_xpos[gid], np.float64), rot)
        if vert[..., 2].min() < ROBOT_TOP_M:
            out.append(ML.collision_shape(vert.reshape(-1, 3), top=ROBOT_TOP_M + COLLISION_TOP_MARGIN_M))
    return tuple(out)


def slot_type(gtype: int) -> int:
    """The slot range a table row lives in (ellipsoids share the sphere slots)."""
    return G.SPHERE if gtype == G.ELLIPSOID else gtype


def extract_geoms(
    m: mujoco.MjModel, capacity: int, where: str, skip_body: int | None = None
) -> tuple[G.SceneGeoms, int]:
    """Padded SceneGeoms table of the compiled scene model's static geoms (see `convert`)."""
    table, n, _, _, _ = convert(m, capacity, where)
    return table, n


def convert(m: mujoco.MjModel, capacity: int | None, where: str, triangles: int | None = None):
    """(table, used slots, per-geom class int32[ngeom] (-1 where not drawn), [(Item, Inferred)], slot_geom
    int32[capacity] the MuJoCo geom of every slot (-1: unused)); capacity None: the smallest (a multiple of 16)
    that holds the scene. Mesh geoms go to `table.mesh` (a triangle table of capacity `triangles`; None: the
    smallest that holds the scene, `mesh_loader.capacity_for`); they take no slots."""
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    vopt = mujoco.MjvOption()
    rows, items, gids = [], [], []
    for gid in range(m.ngeom):
        pos = np.array(d.geom_xpos[gid], np.float64)
        rot = np.array(d.geom_xmat[gid], np.float64).reshape(3, 3)
        appearance = _appearance(m, gid)
        if appearance[0][3] <= 0.0 or not vopt.geomgroup[min(max(int(m.geom_group[gid]), 0), 5)]:
            continue  # not drawn by MuJoCo's viewer (alpha 0 or a hidden group): neither drawn nor mapped here
        if ML.is_mesh(m, gid):
            parts = _mesh_part(m, gid, pos, rot, appearance, where)
            lo, hi = parts.vert.reshape(-1, 3).min(0), parts.vert.reshape(-1, 3).max(0)
            items.append(S.Item(name=geom_name(m, gid), kind="mesh", upright=False,
                                half_xy=tuple(0.5 * (hi[:2] - lo[:2])), lo=tuple(lo), hi=tuple(hi)))
            rows.append((parts, appearance))
            gids.append(gid)
            continue
        parts = _parts(m, gid, pos, rot, where)
        if int(m.geom_type[gid]) == _MJ.mjGEOM_PLANE:
            lo, hi = (-np.inf, -np.inf, pos[2]), (np.inf, np.inf, pos[2])
            half_xy = (np.inf, np.inf)
        else:
            halves = [G.aabb_half_extents(np.int32(p.gtype), p.rot, p.size) for p in parts]
            lo = np.min([p.pos - h for p, h in zip(parts, halves, strict=True)], axis=0)
            hi = np.max([p.pos + h for p, h in zip(parts, halves, strict=True)], axis=0)
            half_xy = (float(parts[0].size[0]), float(parts[0].size[1]))
        items.append(
            S.Item(
                name=geom_name(m, gid),
                kind=_KIND[int(m.geom_type[gid])],
                upright=parts[0].gtype != G.ELLIPSOID and abs(parts[0].rot[2, 2]) > 1 - UPRIGHT_TOL,
                half_xy=half_xy,
                lo=tuple(float(v) for v in lo),
                hi=tuple(float(v) for v in hi),
            )
        )
        rows.append((parts, appearance))
        gids.append(gid)
    planes = [g for g, (parts, _) in zip(gids, rows, strict=True) if isinstance(parts, list) and
              parts[0].gtype == G.PLANE]
    if len(planes) > 1:
        raise SceneError(
            f"{where}: {len(planes)} planes ({', '.join(_label(m, g) for g in planes)}); a scene has at most one "
            "plane, the floor at z = 0 - make the others boxes"
        )
    try:
        inferred = S.infer(items, where)
    except ValueError as e:
        raise SceneError(str(e)) from None

    counts: dict[int, int] = {}
    for parts, _ in rows:
        for p in parts if isinstance(parts, list) else ():
            counts[slot_type(p.gtype)] = counts.get(slot_type(p.gtype), 0) + 1
    if capacity is None:  # the smallest table that holds the scene
        capacity = _capacity_for(counts, 16)
    ranges = G.type_ranges(capacity)
    over = [t for t, c in counts.items() if c > ranges[t][1] - ranges[t][0]]
    if over:
        need = _capacity_for(counts, capacity)
        what = ", ".join(
            f"{counts[t]} {G.GEOM_TYPE_NAMES[t]} slots (room for {ranges[t][1] - ranges[t][0]})" for t in over
        )
        raise SceneError(
            f"{where}: the scene needs {what} in a table of capacity {capacity} (capsules take a cylinder and two "
            f"sphere slots); the smallest capacity that holds it is {need}: raise `env.max_geoms` (config) / "
            f"--max-geoms to {need}, or simplify the scene"
        )

    table = G.empty_geoms(capacity)
    fill = {t: a for t, (a, _) in ranges.items()}
    classes = np.full(m.ngeom, -1, np.int32)
    slot_geom = np.full(capacity, -1, np.int32)
    mesh_rows = []
    for (parts, (rgba, tile, scale, spec, shiny, emis)), inf, gid in zip(rows, inferred, gids, strict=True):
        classes[gid] = inf.cls
        collide = bool(m.geom_contype[gid] or m.geom_conaffinity[gid])
        if isinstance(parts, _MeshPart):
            collide &= bool(parts.vert[..., 2].min() < ROBOT_TOP_M)
            mesh_rows.append((parts.vert, parts.normal, rgba[:3], spec, shiny, emis, inf.cls, collide))
            continue
        for k, p in enumerate(parts):
            slot = fill[slot_type(p.gtype)]
            fill[slot_type(p.gtype)] += 1
            slot_geom[slot] = gid
            table.type[slot] = p.gtype
            table.pos[slot] = p.pos
            table.rot[slot] = p.rot
            table.size[slot] = p.size
            table.rgb[slot] = rgba[:3]
            table.tex[slot] = tile
            table.uv[slot] = _uv(p, k, len(parts), scale, m.geom_size[gid][:2])
            table.specular[slot] = spec
            table.shininess[slot] = shiny
            table.emission[slot] = emis
            table.seg[slot] = inf.cls
            table.valid[slot] = True
            table.collide[slot] = collide and p.gtype != G.PLANE
            if p.gtype == G.BOX:
                table.tess[slot, 0] = m.vis.quality.numquads
            elif p.gtype == G.PLANE:
                table.tess[slot] = _plane_tess(m, gid)
    n = sum(counts.values())
    zmin, _ = table.vertical_extent()
    table.collide[:] &= zmin < ROBOT_TOP_M
    try:
        mesh = ML.fill_meshes(mesh_rows, triangles, where)
    except ValueError as e:
        raise SceneError(str(e)) from None
    if mesh is not None:
        table = table.replace(mesh=mesh)
    return table, n, classes, list(zip(items, inferred, strict=True)), slot_geom


def extract_lights(m: mujoco.MjModel) -> Lights:
    """The lights MuJoCo's OpenGL renderer uses: the headlight (GL light 0) and the spot and directional lights
    that get a GL light index below 8 (point and image lights are not drawn by it)."""
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    mujoco.mj_camlight(m, d)  # light_xpos / light_xdir
    z3 = lambda: np.zeros((MAX_LIGHTS, 3), np.float32)  # noqa: E731
    pos, ambient, diffuse, specular = z3(), z3(), z3(), z3()
    direc = np.tile(np.array([0, 0, -1], np.float32), (MAX_LIGHTS, 1))
    atten = np.tile(np.array([1, 0, 0], np.float32), (MAX_LIGHTS, 1))
    directional = np.zeros(MAX_LIGHTS, bool)
    valid = np.zeros(MAX_LIGHTS, bool)
    castshadow = np.zeros(MAX_LIGHTS, bool)
    cutoff_cos = np.full(MAX_LIGHTS, -1.0, np.float32)
    exponent = np.zeros(MAX_LIGHTS, np.float32)
    head_on = bool(m.vis.headlight.active)
    index = int(head_on)  # the GL light index of the next model light
    k = 0
    spot, direct = int(mujoco.mjtLightType.mjLIGHT_SPOT), int(mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    for i in range(m.nlight):
        if not m.light_active[i]:
            continue
        this, index = index, index + 1
        kind = int(m.light_type[i])
        if this >= GL_MAX_LIGHTS or kind not in (spot, direct) or k >= MAX_LIGHTS:
            continue
        pos[k], direc[k] = d.light_xpos[i], d.light_xdir[i]
        directional[k] = kind == direct
        ambient[k], diffuse[k], specular[k] = m.light_ambient[i], m.light_diffuse[i], m.light_specular[i]
        if kind == spot:
            atten[k] = m.light_attenuation[i]
            cutoff_cos[k] = math.cos(math.radians(min(float(m.light_cutoff[i]), 180.0)))
            exponent[k] = m.light_exponent[i]
        castshadow[k] = bool(m.light_castshadow[i])
        valid[k] = True
        k += 1
    global_ambient = 0.0 if (head_on or valid.any()) else 0.3  # GL_LIGHT_MODEL_AMBIENT when no light is on
    head = lambda v: np.array(v, np.float32) if head_on else np.zeros(3, np.float32)  # noqa: E731
    return Lights(
        pos=pos,
        dir=direc,
        directional=directional,
        diffuse=diffuse,
        valid=valid,
        ambient=(head(m.vis.headlight.ambient) + global_ambient).astype(np.float32),
        headlight=head(m.vis.headlight.diffuse),
        head_specular=head(m.vis.headlight.specular),
        light_ambient=ambient,
        specular=specular,
        attenuation=atten,
        cutoff_cos=cutoff_cos,
        exponent=exponent,
        castshadow=castshadow,
    )


def unsupported_lights(m: mujoco.MjModel) -> list[str]:
    """Lights the JAX renderer leaves dark: point/image types and those past OpenGL's 8 (MuJoCo's GL renderer does
    not draw them either), and spot/directional lights past its MAX_LIGHTS slots."""
    out, index, used = [], int(bool(m.vis.headlight.active)), 0
    for i in range(m.nlight):
        if not m.light_active[i]:
            continue
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_LIGHT, i) or f"#{i}"
        kind = mujoco.mjtLightType(int(m.light_type[i])).name.removeprefix("mjLIGHT_").lower()
        if kind not in ("spot", "directional"):
            out.append(f"light {name!r} is a {kind} light, which MuJoCo's OpenGL renderer does not draw")
        elif index >= GL_MAX_LIGHTS:
            out.append(f"light {name!r} is past OpenGL's {GL_MAX_LIGHTS} lights (headlight included): not drawn")
        elif used >= MAX_LIGHTS:
            out.append(f"light {name!r} is past the JAX renderer's {MAX_LIGHTS} light slots: not drawn by it "
                       "(MuJoCo's GL draws it)")
        else:
            used += 1
        index += 1
    return out


def floor_region(table: G.SceneGeoms, res: float = 0.05, margin: int = 4):
    """The navigable floor on a map around the scene: (floor bool[M, M], occupied bool[M, M], MapGeometry), as
    `maps.ground_truth.floor_and_occupancy`.

    The raster covers every finite geom plus `margin` cells, so that its border is outside the apartment (a plane
    floor's navigable area is what obstacles enclose), centred on the geoms; its origin is a multiple of `res`
    (cell centres at (k + 0.5) res, whatever the size) and its size a power of two (`raster_size`; the geoms are
    shifted, not the map, so scenes share a few compiled rasters)."""
    import jax

    from tvenet_jax.maps.frames import MapGeometry

    valid = np.asarray(table.valid) & (np.asarray(table.type) != G.PLANE)
    half = G.aabb_half_extents(np.asarray(table.type), np.asarray(table.rot), np.asarray(table.size))
    pos = np.asarray(table.pos)
    lows, highs = [pos[valid, :2] - half[valid, :2]], [pos[valid, :2] + half[valid, :2]]
    if table.mesh is not None:  # the triangles' extent too
        tri = np.asarray(table.mesh.vert)[np.asarray(table.mesh.valid)].reshape(-1, 3)[:, :2]
        lows.append(tri), highs.append(tri)
    lows, highs = np.concatenate(lows), np.concatenate(highs)
    if len(lows) == 0:
        lo = hi = np.zeros(2)
    else:
        lo, hi = lows.min(0), highs.max(0)
    size = raster_size(int(math.ceil(float(np.max(hi - lo)) / res)) + 2 * margin + 2)
    origin = (np.floor(0.5 * (lo + hi) / res) - size // 2) * res
    shift = np.array([origin[0], origin[1], 0.0])
    shifted = table.replace(pos=(pos - shift).astype(np.float32))
    if table.mesh is not None:
        vert = (np.asarray(table.mesh.vert) - shift).astype(np.float32)
        shifted = shifted.replace(mesh=table.mesh.replace(vert=vert))
    floor, occ = _floor_fn(size, res)(jax.tree_util.tree_map(np.asarray, shifted))
    return np.asarray(floor), np.asarray(occ), MapGeometry(size, res, (float(origin[0]), float(origin[1])))


def raster_size(cells: int, parity: bool = False) -> int:
    """The raster size used for a scene that needs `cells` cells: the next power of two (at least 64), or with
    `parity` the next 2^k or 2^k + 1 of the same parity as `cells` (padding then adds whole cells on each side of a
    centred map, so its cell centres stay put). Few sizes, so scenes of different extents share compilations."""
    size = max(64, 1 << max(int(cells) - 1, 1).bit_length())
    return size + (cells % 2 if parity else 0)


_FLOOR_FNS: dict = {}


def _floor_fn(size: int, res: float):
    if (size, res) not in _FLOOR_FNS:
        import functools

        import jax

        from tvenet_jax.maps.frames import MapGeometry
        from tvenet_jax.maps.ground_truth import floor_and_occupancy

        _FLOOR_FNS[size, res] = jax.jit(
            functools.partial(floor_and_occupancy, mapg=MapGeometry(size, res, (0.0, 0.0)))
        )
    return _FLOOR_FNS[size, res]


_BOUNDS: dict = {}  # geoms digest -> bounds: a folder's scenes are loaded more than once (sizing, then training)


def scene_bounds(table: G.SceneGeoms, where: str) -> tuple[float, float, float, float]:
    """Apartment bounds: the bounding box of the navigable floor (floor boxes, or what obstacles enclose on a plane),
    walls included. Memoised on the geoms' contents (the floor raster costs seconds for a large mesh scene)."""
    import hashlib

    import jax

    digest = hashlib.blake2b(digest_size=16)
    for leaf in jax.tree_util.tree_leaves(table):
        a = np.ascontiguousarray(np.asarray(leaf))
        digest.update(f"{a.dtype}{a.shape}".encode())
        digest.update(a.tobytes())
    key = digest.hexdigest()
    if key not in _BOUNDS:
        if len(_BOUNDS) >= 4096:
            _BOUNDS.clear()
        _BOUNDS[key] = _scene_bounds(table, where)  # an error is raised, not remembered
    return _BOUNDS[key]


def _scene_bounds(table: G.SceneGeoms, where: str) -> tuple[float, float, float, float]:
    floor, _, mapg = floor_region(table)
    ii, jj = np.nonzero(floor)
    if len(ii) == 0:
        has_plane = bool((np.asarray(table.valid) & (np.asarray(table.type) == G.PLANE)).any())
        raise SceneError(
            f"{where}: no enclosed free floor: "
            + (
                "the plane floor is not enclosed by walls or furniture (the outside leaks in through a gap); close "
                "the walls around the rooms, or add floor boxes (thin boxes with their top at z = 0)"
                if has_plane
                else "add a floor: a plane at z = 0 inside walls, or thin boxes with their top at z = 0"
            )
        )
    x0, y0 = mapg.origin[0] + jj.min() * mapg.res, mapg.origin[1] + ii.min() * mapg.res
    x1, y1 = mapg.origin[0] + (jj.max() + 1) * mapg.res, mapg.origin[1] + (ii.max() + 1) * mapg.res
    floors = np.asarray(table.valid) & (np.asarray(table.seg) == CLASS_ID["floor"]) & (np.asarray(table.type) == G.BOX)
    if floors.any() and not (np.asarray(table.valid) & (np.asarray(table.type) == G.PLANE)).any():
        half = G.aabb_half_extents(table.type, table.rot, table.size)  # floor boxes: their exact union's box
        lo = (table.pos[floors, :2] - half[floors, :2]).min(axis=0)
        hi = (table.pos[floors, :2] + half[floors, :2]).max(axis=0)
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])
    return float(x0), float(y0), float(x1), float(y1)


def non_finite_field(model: mujoco.MjModel) -> str | None:
    """'geom 'name' pos' (etc.) of the first geom or light with a NaN/inf coordinate, size or orientation."""
    for kind, obj, n, fields in (
        ("geom", mujoco.mjtObj.mjOBJ_GEOM, model.ngeom, ("geom_pos", "geom_size", "geom_quat", "geom_rgba")),
        ("body", mujoco.mjtObj.mjOBJ_BODY, model.nbody, ("body_pos", "body_quat")),
        ("light", mujoco.mjtObj.mjOBJ_LIGHT, model.nlight, ("light_pos", "light_dir", "light_diffuse")),
    ):
        for fld in fields:
            values = np.asarray(getattr(model, fld, np.zeros((n, 0))))
            bad = np.flatnonzero(~np.isfinite(values.reshape(n, -1)).all(axis=1)) if n else []
            if len(bad):
                i = int(bad[0])
                name = mujoco.mj_id2name(model, obj, i) or f"#{i} (unnamed)"
                return f"{kind} {name!r} {fld.split('_', 1)[1]}"
    return None


def load_scene(
    path: str | Path, *, capacity: int | None = 160, robot: JetbotConfig | None = None, triangles: int | None = None
) -> LoadedScene:
    """Read, check and convert a scene MJCF. Raises SceneError with the file and the fix on bad input (a scene
    too big for `capacity` names the capacity that holds it); capacity None: the smallest that holds the scene.
    triangles: the triangle capacity of the mesh table (`geoms.mesh`; scenes batched together need one value);
    None: the smallest that holds the scene (0, no table, for a scene without meshes)."""
    path = Path(path)
    where = str(path)
    spec = read_spec(path)
    scene_model = _compile(spec, where)
    check_static(scene_model, where)
    bad = non_finite_field(scene_model)
    if bad:
        raise SceneError(f"{where}: {bad} is NaN or infinite; give finite numbers in the XML")
    table, n, classes, structure, slot_geom = convert(scene_model, capacity, where, triangles)
    if not (table.valid & (table.seg == CLASS_ID["floor"])).any():
        raise SceneError(
            f"{where}: no floor: add a plane at z = 0 (inside walls) or thin boxes with their top at z = 0 (one per "
            "room); any names"
        )
    lights = extract_lights(scene_model)
    bounds = scene_bounds(table, where)
    add_jetbot(spec, robot or JetbotConfig())
    full = _compile(spec, where + " (with the Jetbot inserted)")
    geom_class = np.full(full.ngeom, -1, np.int32)
    geom_class[: scene_model.ngeom] = classes  # the robot's body comes last: scene geoms keep their ids
    typ = np.asarray(table.type)[np.asarray(table.valid)]
    slot_counts = tuple((t, int(np.sum(np.vectorize(slot_type)(typ) == t))) for t in (G.BOX, G.CYLINDER, G.SPHERE))
    return LoadedScene(
        name=spec.modelname or path.stem,
        path=where,
        mj_model=full,
        geoms=table,
        lights=lights,
        bounds=bounds,
        num_geoms=n,
        geom_class=geom_class,
        structure=tuple(structure),
        slot_counts=slot_counts,
        slot_geom=slot_geom,
        mesh_colliders=mesh_colliders(scene_model, table, classes),
        num_triangles=0 if table.mesh is None else int(np.sum(table.mesh.valid)),
    )


def class_counts(table: G.SceneGeoms) -> dict[str, int]:
    ids, counts = np.unique(np.asarray(table.seg)[np.asarray(table.valid)], return_counts=True)
    return {SEMANTIC_CLASSES[i]: int(c) for i, c in zip(ids, counts, strict=True)}
