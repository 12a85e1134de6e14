"""Load a scene MJCF (generated or hand-written), insert the Jetbot and derive everything the env needs.

`load_scene(path, ...)` returns a `LoadedScene` with
- `mj_model`: the scene with the robot inserted (for MuJoCo's OpenGL renderer, videos and the C physics),
- `geoms`: the padded `SceneGeoms` table that the JAX renderer and the ground-truth maps read,
- `lights`: the scene lights for the JAX renderer,
- bounds of the apartment (for the map origin).
Conventions (geom names → classes, floors, allowed types) are in docs/CONVENTIONS.md.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import mujoco
import numpy as np

from tvenet_jax.constants import CLASS_ID, SEMANTIC_CLASSES, semantic_class_of
from tvenet_jax.render.raycast import Lights
from tvenet_jax.sim import geoms as G
from tvenet_jax.sim.jetbot import JetbotConfig, add_jetbot

MAX_LIGHTS = 4
ROBOT_TOP_M = 0.2  # geoms starting above this height pass over the robot
_MJ_TO_TYPE = {
    mujoco.mjtGeom.mjGEOM_BOX: G.BOX,
    mujoco.mjtGeom.mjGEOM_CYLINDER: G.CYLINDER,
    mujoco.mjtGeom.mjGEOM_SPHERE: G.SPHERE,
    mujoco.mjtGeom.mjGEOM_PLANE: G.PLANE,
}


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

    @property
    def center(self) -> tuple[float, float]:
        x0, y0, x1, y1 = self.bounds
        return (0.5 * (x0 + x1), 0.5 * (y0 + y1))


def _compile(spec: mujoco.MjSpec, where: str) -> mujoco.MjModel:
    try:
        return spec.compile()
    except Exception as e:  # MuJoCo raises ValueError with its own message
        raise SceneError(f"{where}: MuJoCo cannot compile the scene: {e}") from e


def read_spec(path: str | Path) -> mujoco.MjSpec:
    path = Path(path)
    if not path.is_file():
        raise SceneError(f"{path}: no such scene file (give the path of an MJCF .xml written by scenes.generate)")
    try:
        return mujoco.MjSpec.from_file(str(path))
    except Exception as e:
        raise SceneError(f"{path}: not a valid MJCF file: {e}") from e


def _check_structure(spec: mujoco.MjSpec, where: str) -> None:
    bodies = [b.name or "<unnamed>" for b in spec.worldbody.bodies]
    if bodies:
        raise SceneError(
            f"{where}: worldbody has bodies {bodies[:5]}; a scene holds only static geoms in <worldbody> — "
            "remove robot/bodies, the loader inserts the Jetbot itself"
        )
    if spec.joints:
        raise SceneError(f"{where}: scene has joints; a scene must be static (remove the <joint> elements)")


def _texture_tile(m: mujoco.MjModel, texid: int) -> np.ndarray:
    h, w, c = int(m.tex_height[texid]), int(m.tex_width[texid]), int(m.tex_nchannel[texid])
    adr = int(m.tex_adr[texid])
    data = np.asarray(m.tex_data[adr : adr + h * w * c], np.uint8).reshape(h, w, c)
    if m.tex_type[texid] != mujoco.mjtTexture.mjTEXTURE_2D:
        data = data[: min(h, w)]  # cube/skybox: use the first face
    rgb = data[..., :3] if c >= 3 else np.repeat(data[..., :1], 3, axis=-1)
    tile = cv2.resize(rgb, (G.TEX_SIZE, G.TEX_SIZE), interpolation=cv2.INTER_AREA)
    return tile.astype(np.float32) / 255.0


def extract_geoms(
    m: mujoco.MjModel, capacity: int, where: str, skip_body: int | None = None
) -> tuple[G.SceneGeoms, int]:
    """Fill a padded SceneGeoms table from the compiled model's world-body geoms."""
    table = G.empty_geoms(capacity)
    ranges = G.type_ranges(capacity)
    fill = {t: a for t, (a, _) in ranges.items()}
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    n = 0
    for gid in range(m.ngeom):
        if skip_body is not None and m.geom_bodyid[gid] != 0:
            continue
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, gid) or f"geom{gid}"
        mj_type = int(m.geom_type[gid])
        if mj_type not in _MJ_TO_TYPE:
            tname = mujoco.mjtGeom(mj_type).name.replace("mjGEOM_", "").lower()
            raise SceneError(
                f"{where}: geom {name!r} has type {tname!r}; scenes support box, cylinder, sphere and a plane floor "
                "(replace it with one of those)"
            )
        mat = int(m.geom_matid[gid])
        rgba = np.array(m.mat_rgba[mat] if mat >= 0 else m.geom_rgba[gid], np.float32)
        if rgba[3] <= 0.0:
            continue  # invisible geoms are neither drawn nor mapped
        tile = np.ones((G.TEX_SIZE, G.TEX_SIZE, 3), np.float32)
        period = 1.0
        if mat >= 0:
            texid = int(m.mat_texid[mat, int(mujoco.mjtTextureRole.mjTEXROLE_RGB)])
            if texid >= 0:
                tile = _texture_tile(m, texid)
                rep = float(max(m.mat_texrepeat[mat, 0], 1e-3))
                if m.mat_texuniform[mat]:
                    period = 1.0 / rep
                else:
                    period = float(2.0 * np.max(m.geom_size[gid][:2])) / rep if mj_type != 3 else 1.0 / rep
        gtype = _MJ_TO_TYPE[mj_type]
        if fill[gtype] >= ranges[gtype][1]:
            total = sum(1 for i in range(m.ngeom) if int(m.geom_type[i]) == mj_type)
            raise SceneError(
                f"{where}: scene has {total} {G.GEOM_TYPE_NAMES[gtype]} geoms but the padded layout of capacity "
                f"{capacity} holds {ranges[gtype][1] - ranges[gtype][0]}; raise `env.max_geoms` (config) or "
                "simplify the scene"
            )
        slot = fill[gtype]
        fill[gtype] += 1
        seg = semantic_class_of(name)
        if mj_type == mujoco.mjtGeom.mjGEOM_PLANE:
            seg = CLASS_ID["floor"]
        table.type[slot] = gtype
        table.pos[slot] = d.geom_xpos[gid]
        table.rot[slot] = d.geom_xmat[gid].reshape(3, 3)
        table.size[slot] = m.geom_size[gid]
        table.rgb[slot] = rgba[:3]
        table.tex[slot] = tile
        table.tex_period[slot] = max(period, 1e-3)
        table.seg[slot] = seg
        table.valid[slot] = True
        table.collide[slot] = (
            bool(m.geom_contype[gid] or m.geom_conaffinity[gid]) and mj_type != mujoco.mjtGeom.mjGEOM_PLANE
        )
        n += 1
    return table, n


def extract_lights(m: mujoco.MjModel) -> Lights:
    nl = min(m.nlight, MAX_LIGHTS)
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    pos = np.zeros((MAX_LIGHTS, 3), np.float32)
    direc = np.tile(np.array([0, 0, -1], np.float32), (MAX_LIGHTS, 1))
    directional = np.zeros((MAX_LIGHTS,), bool)
    diffuse = np.zeros((MAX_LIGHTS, 3), np.float32)
    valid = np.zeros((MAX_LIGHTS,), bool)
    ambient = np.array(m.vis.headlight.ambient, np.float32)
    for i in range(nl):
        pos[i] = d.light_xpos[i]
        direc[i] = d.light_xdir[i]
        directional[i] = int(m.light_type[i]) == int(mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
        diffuse[i] = m.light_diffuse[i]
        valid[i] = bool(m.light_active[i])
        ambient = ambient + np.array(m.light_ambient[i], np.float32)
    headlight = np.array(m.vis.headlight.diffuse, np.float32) if m.vis.headlight.active else np.zeros(3, np.float32)
    return Lights(
        pos=pos,
        dir=direc,
        directional=directional,
        diffuse=diffuse,
        valid=valid,
        ambient=ambient.astype(np.float32),
        headlight=headlight,
    )


def scene_bounds(table: G.SceneGeoms, where: str) -> tuple[float, float, float, float]:
    """Apartment bounds from floor boxes (or walls when the floor is a plane)."""
    half = G.aabb_half_extents(table.type, table.rot, table.size)
    floor = table.valid & (table.seg == CLASS_ID["floor"]) & (table.type != G.PLANE)
    if not floor.any():
        floor = table.valid & (table.seg == CLASS_ID["wall"])
    if not floor.any():
        raise SceneError(
            f"{where}: no floor geoms (name them floor_<room>, thin boxes with top at z=0) and no walls to bound a "
            "plane floor; add floor boxes"
        )
    lo = (table.pos[floor, :2] - half[floor, :2]).min(axis=0)
    hi = (table.pos[floor, :2] + half[floor, :2]).max(axis=0)
    return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


def load_scene(path: str | Path, *, capacity: int = 160, robot: JetbotConfig | None = None) -> LoadedScene:
    """Read, check and convert a scene MJCF. Raises SceneError with the file and the fix on bad input."""
    path = Path(path)
    where = str(path)
    spec = read_spec(path)
    _check_structure(spec, where)
    scene_model = _compile(spec, where)
    from scenes.validate import non_finite_field

    bad = non_finite_field(scene_model)
    if bad:
        raise SceneError(f"{where}: {bad} is NaN or infinite; give finite numbers in the XML")
    table, n = extract_geoms(scene_model, capacity, where)
    zmin, _ = table.vertical_extent()
    table.collide[:] &= zmin < ROBOT_TOP_M
    if not (table.valid & (table.seg == CLASS_ID["floor"])).any():
        raise SceneError(
            f"{where}: no floor: add a geom named floor_<room> (thin box, top at z=0) or a plane named floor"
        )
    lights = extract_lights(scene_model)
    bounds = scene_bounds(table, where)
    add_jetbot(spec, robot or JetbotConfig())
    full = _compile(spec, where + " (with the Jetbot inserted)")
    return LoadedScene(
        name=spec.modelname or path.stem,
        path=where,
        mj_model=full,
        geoms=table,
        lights=lights,
        bounds=bounds,
        num_geoms=n,
    )


def class_counts(table: G.SceneGeoms) -> dict[str, int]:
    ids, counts = np.unique(np.asarray(table.seg)[np.asarray(table.valid)], return_counts=True)
    return {SEMANTIC_CLASSES[i]: int(c) for i, c in zip(ids, counts, strict=True)}
