"""Padded, vmappable table of a scene's static geometry.

One `SceneGeoms` describes one scene with a fixed capacity `G` of geom slots; a batch of scenes is the same
pytree with a leading batch axis, so different apartments share one compiled program. Unused slots have
`valid = False`, sit far below the floor and are never drawn or rasterised. The type ids and slot ranges are
`tvenet_jax.core.geoms` (re-exported here).

Mesh geoms are not slots: their triangles live in an optional `SceneMeshes` table (`SceneGeoms.mesh`, capacity T,
None when T = 0, so scenes without meshes keep exactly the pytree they always had).
"""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from tvenet_jax.core.geoms import (  # noqa: F401  (the type layout, re-exported)
    BOX,
    CYLINDER,
    PAD_Z,
    PLANE,
    SPHERE,
    TEX_SIZE,
    type_ranges,
)
from tvenet_jax.core.geoms import GEOM_TYPE_NAMES as _CORE_TYPE_NAMES

# Ellipsoids share the sphere slots (`type_ranges(...)[SPHERE]`): the renderers and maps treat that range as
# ellipsoids with radii `size` (a sphere is the case of equal radii, stored as (r, 0, 0) or (r, r, r)).
ELLIPSOID = 4
GEOM_TYPE_NAMES = {**_CORE_TYPE_NAMES, ELLIPSOID: "ellipsoid"}
# Texture-coordinate layouts of MuJoCo's builtin shapes (render_context.c, `SceneGeoms.uv[:, 2]`).
UV_NONE, UV_BOX, UV_PLANE, UV_PLANE_INF, UV_SPHERE, UV_CYLINDER, UV_CAP_TOP, UV_CAP_BOTTOM = range(8)
MJ_SPECULAR, MJ_SHININESS = 0.5, 0.5  # MuJoCo's material defaults (also for geoms without a material)


MESH_GEOM_ALIGN = 32  # each mesh geom's triangles start at a multiple of this (sim.mesh_loader.GEOM_ALIGN)


@flax.struct.dataclass
class SceneMeshes:
    """Triangles of a scene's static mesh geoms in the world frame, capacity T (every scene of a batch the same T;
    unused rows have valid = False, zero area, and sit far below the floor).

    vert:      float32[T, 3, 3] world vertices (triangle, vertex, xyz)
    normal:    float32[T, 3, 3] world unit normal at each vertex (MuJoCo's renderer: the mesh's vertex normal where
                                it is within ~37 deg of the face normal, else the face normal)
    rgb:       float32[T, 3]   material colour of the triangle's geom, in [0, 1] (meshes are drawn untextured)
    specular:  float32[T]      MuJoCo material specular
    shininess: float32[T]      MuJoCo material shininess
    emission:  float32[T]      MuJoCo material emission
    seg:       int32[T]        semantic class id of the triangle's geom
    valid:     bool[T]         row in use
    collide:   bool[T]         its geom is collidable (the robot's spawn raster; the physics uses the geom's hull
                               box, `LoadedScene.mesh_boxes`)
    owner:     int32[T]        ordinal of the triangle's mesh geom in the scene (< T // GEOM_ALIGN: each geom starts
                               a 32-row chunk); its colour randomisation is `rgb_scale[G + owner]`
    """

    vert: jnp.ndarray
    normal: jnp.ndarray
    rgb: jnp.ndarray
    specular: jnp.ndarray
    shininess: jnp.ndarray
    emission: jnp.ndarray
    seg: jnp.ndarray
    valid: jnp.ndarray
    collide: jnp.ndarray
    owner: jnp.ndarray

    @property
    def capacity(self) -> int:
        return self.valid.shape[-1]

    @property
    def max_owners(self) -> int:
        """How many mesh geoms a table of this capacity can hold (the size of their colour-randomisation table)."""
        return self.capacity // MESH_GEOM_ALIGN


def empty_meshes(capacity: int) -> SceneMeshes:
    """An all-padding triangle table (numpy) of `capacity` rows: degenerate triangles parked at PAD_Z."""
    t = capacity
    vert = np.zeros((t, 3, 3), np.float32)
    vert[..., 2] = PAD_Z
    normal = np.zeros((t, 3, 3), np.float32)
    normal[..., 2] = 1.0
    return SceneMeshes(
        vert=vert,
        normal=normal,
        rgb=np.zeros((t, 3), np.float32),
        specular=np.full((t,), MJ_SPECULAR, np.float32),
        shininess=np.full((t,), MJ_SHININESS, np.float32),
        emission=np.zeros((t,), np.float32),
        seg=np.zeros((t,), np.int32),
        valid=np.zeros((t,), bool),
        collide=np.zeros((t,), bool),
        owner=np.zeros((t,), np.int32),
    )


@flax.struct.dataclass
class SceneGeoms:
    """Static scene geometry, capacity G.

    type:      int32[G]        BOX / CYLINDER / SPHERE / PLANE / ELLIPSOID (in the sphere slots)
    pos:       float32[G, 3]   world position of the geom centre
    rot:       float32[G, 3, 3] world rotation (columns = geom axes in world)
    size:      float32[G, 3]   box half-sizes; cylinder (radius, half-height, 0); sphere (radius, 0, 0);
                               ellipsoid (rx, ry, rz) along its local axes
    rgb:       float32[G, 3]   material colour in [0, 1] (multiplies the texture)
    tex:       float32[G, T, T, 3] texture tile in [0, 1] (all ones when untextured)
    uv:        float32[G, 3]   MuJoCo's 2-D texture mapping (explicit UVs of its builtin shapes, then the texture
                               matrix): (scale_s, scale_t, mode), mode one of the UV_* ids (UV_NONE: untextured)
    tess:      float32[G, 6]   MuJoCo's tessellation, for its per-vertex (Gouraud) lighting: boxes (numquads, ...)
                               quads per face side; a plane (a_x, a_y, d_x, d_y, q_x, q_y): grid lines at a + k d in
                               its frame after moving it by q round(c / q) towards the camera c (q = 0: fixed);
                               zeros: lit per pixel (cylinders, spheres, ellipsoids)
    specular:  float32[G]      material specular reflectance (MuJoCo `specular`, 0.5 by default)
    shininess: float32[G]      specular exponent / 128 (MuJoCo `shininess`, 0.5 by default)
    emission:  float32[G]      material emission (MuJoCo `emission`, a multiple of rgb)
    seg:       int32[G]        semantic class id (tvenet_jax.constants.SEMANTIC_CLASSES)
    valid:     bool[G]         slot in use
    collide:   bool[G]         the robot can bump into it (contype/conaffinity set and within the robot's height)
    mesh:      SceneMeshes | None  the triangles of the mesh geoms (capacity T), None for a triangle capacity of 0
    """

    type: jnp.ndarray
    pos: jnp.ndarray
    rot: jnp.ndarray
    size: jnp.ndarray
    rgb: jnp.ndarray
    tex: jnp.ndarray
    uv: jnp.ndarray
    tess: jnp.ndarray
    specular: jnp.ndarray
    shininess: jnp.ndarray
    emission: jnp.ndarray
    seg: jnp.ndarray
    valid: jnp.ndarray
    collide: jnp.ndarray
    mesh: SceneMeshes | None = None

    @property
    def capacity(self) -> int:
        return self.type.shape[-1]

    @property
    def triangle_capacity(self) -> int:
        return 0 if self.mesh is None else self.mesh.capacity

    def vertical_extent(self):
        """(zmin, zmax) float32[G] of each geom's axis-aligned bounding box."""
        half = aabb_half_extents(self.type, self.rot, self.size)
        return self.pos[..., 2] - half[..., 2], self.pos[..., 2] + half[..., 2]


def ellipsoid_radii(gtype, size):
    """Radii float[..., G, 3] of the slots' ellipsoids: `size` for ELLIPSOID, (r, r, r) for SPHERE (others: junk)."""
    xp = np if isinstance(size, np.ndarray) else jnp
    return xp.where((gtype == ELLIPSOID)[..., None], size, size[..., :1])


def aabb_half_extents(gtype, rot, size):
    """World axis-aligned half extents float[..., G, 3] of boxes/cylinders/spheres/ellipsoids (planes: 0); exact
    for every type (an ellipsoid's extent along world axis i is the norm of row i of rot * diag(radii))."""
    xp = np if isinstance(rot, np.ndarray) else jnp
    box_local = size
    cyl_local = xp.stack([size[..., 0], size[..., 0], size[..., 1]], axis=-1)
    local = xp.where((gtype == BOX)[..., None], box_local, cyl_local)
    half = xp.einsum("...ij,...j->...i", xp.abs(rot), local)
    radii = ellipsoid_radii(gtype, size)
    ell = xp.sqrt(xp.sum((rot * radii[..., None, :]) ** 2, axis=-1))
    half = xp.where(((gtype == SPHERE) | (gtype == ELLIPSOID))[..., None], ell, half)
    return xp.where((gtype == PLANE)[..., None], 0.0, half)


def empty_geoms(capacity: int) -> SceneGeoms:
    """An all-padding table (numpy arrays) of the given capacity, slots typed by `type_ranges`."""
    g = capacity
    types = np.full((g,), BOX, np.int32)
    for gtype, (a, b) in type_ranges(capacity).items():
        types[a:b] = gtype
    return SceneGeoms(
        type=types,
        pos=np.tile(np.array([0.0, 0.0, PAD_Z], np.float32), (g, 1)),
        rot=np.tile(np.eye(3, dtype=np.float32), (g, 1, 1)),
        size=np.full((g, 3), 1e-3, np.float32),
        rgb=np.zeros((g, 3), np.float32),
        tex=np.ones((g, TEX_SIZE, TEX_SIZE, 3), np.float32),
        uv=np.zeros((g, 3), np.float32),
        tess=np.zeros((g, 6), np.float32),
        specular=np.full((g,), MJ_SPECULAR, np.float32),
        shininess=np.full((g,), MJ_SHININESS, np.float32),
        emission=np.zeros((g,), np.float32),
        seg=np.zeros((g,), np.int32),
        valid=np.zeros((g,), bool),
        collide=np.zeros((g,), bool),
    )


def stack_geoms(tables: list[SceneGeoms]) -> SceneGeoms:
    """Stack same-capacity tables along a new leading batch axis."""
    caps = {t.capacity for t in tables}
    if len(caps) != 1:
        raise ValueError(f"cannot stack scenes of different geom capacity {sorted(caps)}; load them with one capacity")
    tris = {t.triangle_capacity for t in tables}
    if len(tris) != 1:
        raise ValueError(f"cannot stack scenes of different triangle capacity {sorted(tris)}; load them with one "
                         "`triangles` capacity (config env.max_triangles)")
    return jax.tree_util.tree_map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *tables)
