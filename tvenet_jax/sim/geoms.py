"""Padded, vmappable table of a scene's static geometry.

One `SceneGeoms` describes one scene with a fixed capacity `G` of geom slots; a batch of scenes is the same
pytree with a leading batch axis, so different apartments share one compiled program. Unused slots have
`valid = False`, sit far below the floor and are never drawn or rasterised.
"""

from __future__ import annotations

import flax.struct
import jax.numpy as jnp
import numpy as np

BOX, CYLINDER, SPHERE, PLANE = 0, 1, 2, 3
GEOM_TYPE_NAMES = {BOX: "box", CYLINDER: "cylinder", SPHERE: "sphere", PLANE: "plane"}
TEX_SIZE = 16  # texture tile resolution kept per geom for the JAX renderer
PAD_Z = -50.0  # where unused slots are parked


_TYPE_SHARE = ((BOX, 0.70), (CYLINDER, 0.22), (SPHERE, 0.07))


def type_ranges(capacity: int) -> dict[int, tuple[int, int]]:
    """Static slot range [start, stop) of each geom type in a table of `capacity` slots.

    Slots are grouped by type (boxes, cylinders, spheres, then one plane) so the renderer can run a specialised
    intersection per group instead of testing every type against every slot.
    """
    if capacity < 8:
        raise ValueError(f"geom capacity {capacity} is too small; use at least 8 (config env.max_geoms)")
    counts, start, out = {}, 0, {}
    rest = capacity - 1
    for gtype, share in _TYPE_SHARE:
        counts[gtype] = max(1, int(round(rest * share)))
    counts[BOX] = rest - counts[CYLINDER] - counts[SPHERE]
    for gtype in (BOX, CYLINDER, SPHERE):
        out[gtype] = (start, start + counts[gtype])
        start += counts[gtype]
    out[PLANE] = (start, start + 1)
    return out


@flax.struct.dataclass
class SceneGeoms:
    """Static scene geometry, capacity G.

    type:      int32[G]        BOX / CYLINDER / SPHERE / PLANE
    pos:       float32[G, 3]   world position of the geom centre
    rot:       float32[G, 3, 3] world rotation (columns = geom axes in world)
    size:      float32[G, 3]   box half-sizes; cylinder (radius, half-height, 0); sphere (radius, 0, 0)
    rgb:       float32[G, 3]   material colour in [0, 1] (multiplies the texture)
    tex:       float32[G, T, T, 3] texture tile in [0, 1] (all ones when untextured)
    tex_period: float32[G]     metres covered by one tile repeat (world-planar mapping)
    seg:       int32[G]        semantic class id (tvenet_jax.constants.SEMANTIC_CLASSES)
    valid:     bool[G]         slot in use
    collide:   bool[G]         the robot can bump into it (contype/conaffinity set and within the robot's height)
    """

    type: jnp.ndarray
    pos: jnp.ndarray
    rot: jnp.ndarray
    size: jnp.ndarray
    rgb: jnp.ndarray
    tex: jnp.ndarray
    tex_period: jnp.ndarray
    seg: jnp.ndarray
    valid: jnp.ndarray
    collide: jnp.ndarray

    @property
    def capacity(self) -> int:
        return self.type.shape[-1]

    def vertical_extent(self):
        """(zmin, zmax) float32[G] of each geom's axis-aligned bounding box."""
        half = aabb_half_extents(self.type, self.rot, self.size)
        return self.pos[..., 2] - half[..., 2], self.pos[..., 2] + half[..., 2]


def aabb_half_extents(gtype, rot, size):
    """World axis-aligned half extents float[..., G, 3] of boxes/cylinders/spheres (planes: 0)."""
    xp = np if isinstance(rot, np.ndarray) else jnp
    box_local = size
    cyl_local = xp.stack([size[..., 0], size[..., 0], size[..., 1]], axis=-1)
    sph_local = xp.stack([size[..., 0]] * 3, axis=-1)
    local = xp.where(
        (gtype == BOX)[..., None], box_local, xp.where((gtype == CYLINDER)[..., None], cyl_local, sph_local)
    )
    half = xp.einsum("...ij,...j->...i", xp.abs(rot), local)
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
        tex_period=np.ones((g,), np.float32),
        seg=np.zeros((g,), np.int32),
        valid=np.zeros((g,), bool),
        collide=np.zeros((g,), bool),
    )


def stack_geoms(tables: list[SceneGeoms]) -> SceneGeoms:
    """Stack same-capacity tables along a new leading batch axis."""
    caps = {t.capacity for t in tables}
    if len(caps) != 1:
        raise ValueError(f"cannot stack scenes of different geom capacity {sorted(caps)}; load them with one capacity")
    return SceneGeoms(*[np.stack([np.asarray(getattr(t, f)) for t in tables]) for f in SceneGeoms.__dataclass_fields__])
