"""Map geometries, 2-D poses and the frame conversions of docs/CONVENTIONS.md (numpy-only, array-generic).

Poses are `(x, y, yaw)` arrays with the pose on the last axis (leading axes broadcast). Points are
`(..., 2)` xy arrays. Map cell coordinates are `(..., 2)` `(i, j)` = (row, column); *continuous* cell
coordinates put cell centres at integer values, so rounding gives the integer cell and bilinear sampling needs
no half-cell shift.
Every function works on numpy inputs (returns numpy) and on JAX arrays / tracers (returns JAX) without importing
jax: `array_namespace` picks `jax.numpy` only for an argument that is a JAX array, which means jax is already
loaded. The two grids without an array argument (`cell_centers`, `ego_cell_centers`) take the namespace `xp`.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

import numpy as np


def array_namespace(*arrays):
    """`jax.numpy` if any argument is a JAX array (or tracer), else `numpy`. Never imports jax itself: a JAX array
    can only exist once jax is loaded."""
    jax = sys.modules.get("jax")
    if jax is not None and any(isinstance(a, jax.Array) for a in arrays):
        return jax.numpy
    return np


@dataclass(frozen=True)
class MapGeometry:
    """Allocentric map layout (static, hashable: usable as a jit static argument).

    size:   M, the map is M x M cells.
    res:    cell size in metres.
    origin: world (ox, oy) of the map's lower-left corner; cell (i, j) centre is
            (ox + (j + 0.5) * res, oy + (i + 0.5) * res).
    """

    size: int
    res: float = 0.05
    origin: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self):
        if int(self.size) != self.size or self.size <= 0:
            raise ValueError(f"MapGeometry.size must be a positive int, got {self.size!r}")
        if not self.res > 0:
            raise ValueError(f"MapGeometry.res must be > 0 metres, got {self.res!r}")
        if len(self.origin) != 2:
            raise ValueError(f"MapGeometry.origin must be (ox, oy), got {self.origin!r}")
        object.__setattr__(self, "size", int(self.size))
        object.__setattr__(self, "res", float(self.res))
        object.__setattr__(self, "origin", (float(self.origin[0]), float(self.origin[1])))

    @classmethod
    def centered(cls, size: int, res: float, center: tuple[float, float]) -> MapGeometry:
        """The map of `size` cells whose centre is the world point `center` (origin = center - size*res/2)."""
        half = size * res / 2.0
        return cls(size, res, (float(center[0]) - half, float(center[1]) - half))


@dataclass(frozen=True)
class EgoGeometry:
    """Egocentric map layout (static): V x V cells of `res` metres anchored at the robot base.

    Row 0 is farthest ahead, row V-1 next to the robot, column 0 the robot's far left.
    """

    size: int = 64
    res: float = 0.05

    def __post_init__(self):
        if int(self.size) != self.size or self.size <= 0:
            raise ValueError(f"EgoGeometry.size (V) must be a positive int, got {self.size!r}")
        if not self.res > 0:
            raise ValueError(f"EgoGeometry.res must be > 0 metres, got {self.res!r}")
        object.__setattr__(self, "size", int(self.size))
        object.__setattr__(self, "res", float(self.res))

    @property
    def V(self) -> int:
        return self.size

    @property
    def window(self) -> int:
        """Side W of an allocentric window that holds the ego map at any yaw (half-diagonal 1.118 V)."""
        return 2 * math.ceil(1.15 * self.size) + 2


# ---------------------------------------------------------------------------------------------- poses


def wrap_angle(a):
    """Angle wrapped to (-pi, pi]."""
    xp = array_namespace(a)
    return xp.arctan2(xp.sin(a), xp.cos(a))


def rotate(xy, yaw):
    """Rotate points `xy[..., 2]` counter-clockwise by `yaw[...]`."""
    xp = array_namespace(xy, yaw)
    c, s = xp.cos(yaw), xp.sin(yaw)
    x, y = xy[..., 0], xy[..., 1]
    return xp.stack([c * x - s * y, s * x + c * y], axis=-1)


def compose(pose, delta):
    """Pose reached by moving `delta = (dx, dy, dyaw)`, given in the body frame of `pose`, from `pose`."""
    xp = array_namespace(pose, delta)
    xy = pose[..., :2] + rotate(delta[..., :2], pose[..., 2])
    yaw = wrap_angle(pose[..., 2] + delta[..., 2])
    return xp.concatenate([xy, yaw[..., None]], axis=-1)


def relative(p_from, p_to):
    """The body-frame delta with `compose(p_from, relative(p_from, p_to)) == p_to`."""
    xp = array_namespace(p_from, p_to)
    dxy = rotate(p_to[..., :2] - p_from[..., :2], -p_from[..., 2])
    dyaw = wrap_angle(p_to[..., 2] - p_from[..., 2])
    return xp.concatenate([dxy, dyaw[..., None]], axis=-1)


def body_to_world(pose, xy_body):
    """World xy of body-frame points `xy_body[..., 2]` of a robot at `pose[3]` (or pose and points with
    matching leading axes)."""
    return pose[..., :2] + rotate(xy_body, pose[..., 2])


def world_to_body(pose, xy_world):
    """Body-frame xy of world points `xy_world[..., 2]` for a robot at `pose[3]` (broadcast like above)."""
    return rotate(xy_world - pose[..., :2], -pose[..., 2])


# ------------------------------------------------------------------------------------------ map cells


def world_to_cell(xy, mapg: MapGeometry):
    """Continuous allocentric cell coordinates `(i, j)[..., 2]` of world points (centres at integers)."""
    xp = array_namespace(xy)
    ox, oy = mapg.origin
    j = (xy[..., 0] - ox) / mapg.res - 0.5
    i = (xy[..., 1] - oy) / mapg.res - 0.5
    return xp.stack([i, j], axis=-1)


def world_to_cell_index(xy, mapg: MapGeometry):
    """Integer cell `(i, j)` int32[..., 2] containing each world point (may lie outside the map)."""
    xp = array_namespace(xy)
    ox, oy = mapg.origin
    j = xp.floor((xy[..., 0] - ox) / mapg.res)
    i = xp.floor((xy[..., 1] - oy) / mapg.res)
    return xp.stack([i, j], axis=-1).astype(xp.int32)


def cell_to_world(ij, mapg: MapGeometry):
    """World xy of (integer or continuous) allocentric cell coordinates `(i, j)[..., 2]` (numpy: float64)."""
    xp = array_namespace(ij)
    ox, oy = mapg.origin
    if xp.issubdtype(ij.dtype, xp.integer):
        ij = ij.astype(np.float64 if xp is np else xp.float32)
    return xp.stack([ox + (ij[..., 1] + 0.5) * mapg.res, oy + (ij[..., 0] + 0.5) * mapg.res], axis=-1)


def cell_centers(mapg: MapGeometry, xp=np):
    """World xy float32[M, M, 2] of every allocentric cell centre (`xp`: numpy or jax.numpy)."""
    idx = xp.arange(mapg.size, dtype=xp.float32)
    ii, jj = xp.meshgrid(idx, idx, indexing="ij")
    return cell_to_world(xp.stack([ii, jj], axis=-1), mapg)


def body_to_ego_cell(xy_body, ego: EgoGeometry):
    """Continuous ego-map cell coordinates `(i, j)[..., 2]` of body-frame points (centres at integers)."""
    xp = array_namespace(xy_body)
    v = ego.size
    i = v - 0.5 - xy_body[..., 0] / ego.res
    j = v / 2 - 0.5 - xy_body[..., 1] / ego.res
    return xp.stack([i, j], axis=-1)


def ego_cell_centers(ego: EgoGeometry, xp=np, dtype=None):
    """Body-frame xy [V, V, 2] of every ego-map cell centre (`xp`: numpy or jax.numpy; float32 unless `dtype`)."""
    v = ego.size
    idx = xp.arange(v, dtype=dtype or xp.float32)
    ii, jj = xp.meshgrid(idx, idx, indexing="ij")
    return xp.stack([(v - ii - 0.5) * ego.res, (v / 2 - jj - 0.5) * ego.res], axis=-1)
