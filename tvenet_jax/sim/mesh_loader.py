"""Mesh geoms of a scene MJCF: the triangle table of the renderer and the maps, and the physics' collision boxes.

MuJoCo parses the assets (OBJ / STL files next to the MJCF or in its `meshdir`, inline `vertex`/`face` meshes) when
the scene compiles; this module reads the compiled model (`mesh_vert`, `mesh_face`, `mesh_normal`, ...) and the geom's
world pose after kinematics, so a mesh is placed exactly where MuJoCo places it (including the compiler's
re-centring of the mesh on its inertial frame and `scale`).

- `mesh_triangles`: world triangles float64[n, 3, 3] and MuJoCo's per-vertex normals of one mesh geom.
- `fill_meshes`: the padded `SceneMeshes` table of a scene (capacity T; a scene with more triangles is an error
  naming the capacity that holds it).
- `collision_shape`: MuJoCo collides a mesh as its convex hull. The physics template has no mesh slots (their
  meshes would be fixed at trace time for the whole batch), so a mesh collides as an approximation: the upright
  box or cylinder that bounds its hull up to the robot's height (the hull cut just above `ROBOT_TOP_M`; the
  minimum-area rectangle or the minimum enclosing circle of that part's footprint, whichever is smaller). It is
  the hull there for prism-like furniture (a cabinet, a table or chair whose legs stand at the corners of its top,
  a round pot) and larger otherwise (legs set in from the top's edge: the hull tapers; a hexagon in its circle).
  `tests/test_mesh.py` measures the robot's contacts against MuJoCo's own hull collision.
"""

from __future__ import annotations

import cv2
import mujoco
import numpy as np

from tvenet_jax.sim import geoms as G

TRIANGLE_MULTIPLE = 64  # derived triangle capacities are multiples of this
GEOM_ALIGN = G.MESH_GEOM_ALIGN  # each mesh geom's triangles start at a multiple of this (= render.mesh.TRI_CHUNK)
NORMAL_COS = 0.8  # MuJoCo's renderer uses a vertex normal only this close to its face normal (else the face's)


def is_mesh(m: mujoco.MjModel, gid: int) -> bool:
    return int(m.geom_type[gid]) == mujoco.mjtGeom.mjGEOM_MESH


def mesh_name(m: mujoco.MjModel, gid: int) -> str:
    mid = int(m.geom_dataid[gid])
    return mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_MESH, mid) or f"#{mid}"


def mesh_triangles(m: mujoco.MjModel, gid: int, pos: np.ndarray, rot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(vert float64[n, 3, 3], normal float64[n, 3, 3]) world triangles of mesh geom `gid` at world pose (pos,
    rot) and the unit normal at each of their vertices; zero-area faces are dropped."""
    mid = int(m.geom_dataid[gid])
    va, nv = int(m.mesh_vertadr[mid]), int(m.mesh_vertnum[mid])
    fa, nf = int(m.mesh_faceadr[mid]), int(m.mesh_facenum[mid])
    na, nn = int(m.mesh_normaladr[mid]), int(m.mesh_normalnum[mid])
    verts = np.asarray(m.mesh_vert[va : va + nv], np.float64)
    faces = np.asarray(m.mesh_face[fa : fa + nf], np.int64)
    tri = verts[faces]  # [n, 3, 3] mesh frame
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area2 = np.linalg.norm(cross, axis=-1)
    keep = area2 > 1e-12
    face_n = cross[keep] / area2[keep, None]
    tri = tri[keep]
    if nn > 0:
        normals = np.asarray(m.mesh_normal[na : na + nn], np.float64)
        idx = np.asarray(m.mesh_facenormal[fa : fa + nf], np.int64)[keep]
        vn = normals[np.clip(idx, 0, nn - 1)]
        vn = vn / np.maximum(np.linalg.norm(vn, axis=-1, keepdims=True), 1e-12)
        close = np.einsum("fvk,fk->fv", vn, face_n) > NORMAL_COS
        vn = np.where(close[..., None], vn, face_n[:, None])
    else:
        vn = np.broadcast_to(face_n[:, None], tri.shape)
    world = pos[None, None] + tri @ rot.T
    return world, vn @ rot.T


def hull_slab_points(points: np.ndarray, top: float) -> np.ndarray:
    """Points float[m, 3] whose convex hull is hull(points) cut at z <= top: the points below it and where every
    segment from one below to one above crosses z = top."""
    below, above = points[points[:, 2] <= top], points[points[:, 2] > top]
    if len(below) == 0 or len(above) == 0:
        return below if len(below) else points
    a, b = below[:, None], above[None]
    f = (top - a[..., 2:]) / (b[..., 2:] - a[..., 2:])
    return np.concatenate([below, (a + f * (b - a)).reshape(-1, 3)])


def collision_shape(points: np.ndarray, top: float = np.inf) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """(type G.BOX or G.CYLINDER, pos float64[3], rot float64[3, 3], size float64[3]) of the upright box or
    cylinder (whichever has the smaller footprint) bounding the convex hull of world points float[n, 3] (a mesh's
    vertices) below z = `top` (the robot's height: what it can touch). The box: the minimum-area footprint
    rectangle (cv2.minAreaRect for the orientation, exact extents from the points); the cylinder: the minimum
    enclosing circle (size (radius, half height, 0) as the geom table's cylinders). Exact where the hull is a prism
    over a rectangle or a disc within that height; otherwise larger by the hull's taper and the footprint's
    difference from the rectangle or circle."""
    points = hull_slab_points(points, top)
    xy = points[:, :2]
    (cx, cy), radius = cv2.minEnclosingCircle(xy.astype(np.float32))
    pos, rot, half = _min_area_box(points)
    radius = float(np.max(np.linalg.norm(xy - np.array([cx, cy]), axis=-1)))  # exact for that centre
    if np.pi * radius**2 < 4.0 * half[0] * half[1]:
        return G.CYLINDER, np.array([cx, cy, pos[2]]), np.eye(3), np.array([radius, half[2], 0.0])
    return G.BOX, pos, rot, half


def _min_area_box(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    xy = points[:, :2]
    (_, _), (_, _), angle = cv2.minAreaRect(xy.astype(np.float32))
    a = np.deg2rad(angle)
    ax = np.array([np.cos(a), np.sin(a)])
    ay = np.array([-np.sin(a), np.cos(a)])
    u, v = xy @ ax, xy @ ay
    lo = np.array([u.min(), v.min(), points[:, 2].min()])
    hi = np.array([u.max(), v.max(), points[:, 2].max()])
    mid = 0.5 * (lo + hi)
    rot = np.eye(3)
    rot[:2, 0], rot[:2, 1] = ax, ay
    pos = np.array([*(mid[0] * ax + mid[1] * ay), mid[2]])
    return pos, rot, 0.5 * (hi - lo)


def rows_needed(counts) -> int:
    """Table rows that geoms with `counts` triangles each take: every geom starts at a multiple of GEOM_ALIGN (the
    renderer's triangle chunk), so a chunk never mixes two pieces of furniture (tight culling boxes)."""
    return sum(-(-int(c) // GEOM_ALIGN) * GEOM_ALIGN for c in counts)


def capacity_for(counts) -> int:
    """The derived triangle capacity of a scene whose mesh geoms have `counts` triangles each: 0 for none, else
    `rows_needed` rounded up to TRIANGLE_MULTIPLE."""
    return -(-rows_needed(counts) // TRIANGLE_MULTIPLE) * TRIANGLE_MULTIPLE


def fill_meshes(rows: list, capacity: int | None, where: str) -> G.SceneMeshes | None:
    """The padded triangle table of a scene. rows: (vert float[n, 3, 3], normal float[n, 3, 3], rgb float[3],
    specular, shininess, emission, seg class, collide) per mesh geom; capacity None: `capacity_for` the scene.
    Each geom's triangles start at a multiple of GEOM_ALIGN, in Morton order of their centroids (a render chunk is
    a compact piece of one mesh). None when the capacity is 0 (the pytree then has no triangle leaves at all)."""
    counts = [len(r[0]) for r in rows]
    need = rows_needed(counts)
    if capacity is None:
        capacity = capacity_for(counts)
    if need > capacity:
        raise ValueError(  # scene_loader re-raises it as a SceneError
            f"{where}: the scene's {len(rows)} mesh geoms have {sum(counts)} triangles ({need} table rows: each "
            f"geom starts at a multiple of {GEOM_ALIGN}) but the triangle table holds {capacity}; the smallest "
            f"triangle capacity that holds it is {capacity_for(counts)}: raise `env.max_triangles` (config) / "
            f"--max-triangles to {capacity_for(counts)} (load_scene(triangles=...)), or simplify the meshes"
        )
    if capacity == 0:
        return None
    table = G.empty_meshes(capacity)
    k = 0
    for i, (vert, normal, rgb, spec, shiny, emis, cls, collide) in enumerate(rows):
        order = _spatial_order(vert)  # nearby triangles of the geom share a render chunk
        s = slice(k, k + len(vert))
        table.owner[s] = i
        table.vert[s], table.normal[s] = vert[order], normal[order]
        table.rgb[s], table.specular[s], table.shininess[s], table.emission[s] = rgb, spec, shiny, emis
        table.seg[s], table.valid[s], table.collide[s] = cls, True, collide
        k += -(-len(vert) // GEOM_ALIGN) * GEOM_ALIGN
    return table


def _spatial_order(vert: np.ndarray) -> np.ndarray:
    """Permutation int[n] sorting triangles by the Morton code of their centroids (10 bits per axis)."""
    if len(vert) == 0:
        return np.zeros(0, np.int64)
    c = vert.mean(axis=1)
    lo, hi = c.min(0), c.max(0)
    q = ((c - lo) / np.maximum(hi - lo, 1e-9) * 1023).astype(np.int64)
    code = np.zeros(len(c), np.int64)
    for bit in range(10):
        for axis in range(3):
            code |= ((q[:, axis] >> bit) & 1) << (3 * bit + axis)
    return np.argsort(code, kind="stable")

