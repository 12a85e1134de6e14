"""The geom type layout of a scene's padded geom table (`tvenet_jax.sim.geoms.SceneGeoms`), shared by the scene
generator (`scenes/`), the loader and the renderers: type ids, and the static slot range of each type."""

from __future__ import annotations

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
