"""Scene specification: pure, frozen data describing one static indoor scene (no MuJoCo here).

A `SceneSpec` is what `scenes.generate.sample_spec` samples and `scenes.mjcf.to_mjcf` compiles. Lengths are
metres, angles radians, colours RGB(A) in [0, 1]. Primitive names start with their semantic class
(`docs/CONVENTIONS.md`), e.g. `bed_0_frame`, `wall_12`, `floor_3`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from tvenet_jax.constants import CLASS_ID, SEMANTIC_CLASSES

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]
Vec4 = tuple[float, float, float, float]

BUILTIN_TEXTURES = ("checker", "gradient", "flat")
IMAGE_TEXTURES = ("wood", "tiles", "carpet", "stripes")
SPLITS = ("train", "val", "test")


@dataclass(frozen=True)
class Texture:
    """A 2-D texture: a MuJoCo builtin (`checker`, `gradient`, `flat`) or a procedural PNG image.

    Image kinds (`wood`, `tiles`, `carpet`, `stripes`) are drawn by `scenes.textures.render_texture` from
    (rgb1, rgb2, seed, count) and written as `<name>.png`; `count` is the number of planks / tiles / stripes.
    `mark`/`markrgb`/`random` are only used by builtins (e.g. `flat` with `mark="random"` gives speckle).
    """

    name: str
    kind: str
    rgb1: Vec3
    rgb2: Vec3 = (0.0, 0.0, 0.0)
    width: int = 64
    height: int = 64
    mark: str = "none"
    markrgb: Vec3 = (0.0, 0.0, 0.0)
    random: float = 0.0
    seed: int = 0
    count: int = 4

    def __post_init__(self):
        if self.kind not in BUILTIN_TEXTURES + IMAGE_TEXTURES:
            raise ValueError(
                f"Texture {self.name!r}: kind {self.kind!r} is unknown; "
                f"use one of {BUILTIN_TEXTURES + IMAGE_TEXTURES}"
            )
        if not (1 <= self.width <= 128 and 1 <= self.height <= 128):
            raise ValueError(
                f"Texture {self.name!r}: size {self.width}x{self.height} must be within 1..128 pixels"
            )

    @property
    def is_image(self) -> bool:
        return self.kind in IMAGE_TEXTURES

    @property
    def file(self) -> str | None:
        """File name of the PNG for image textures (relative to the scene's texture folder), else None."""
        return f"{self.name}.png" if self.is_image else None


@dataclass(frozen=True)
class Material:
    """A MuJoCo material: colour `rgba` (multiplies the texture) and optional texture name.

    With `texuniform`, `texrepeat` is repeats per metre of surface, so tiles keep their size on any geom.
    """

    name: str
    rgba: Vec4
    texture: str | None = None
    texrepeat: Vec2 = (1.0, 1.0)
    texuniform: bool = True
    specular: float = 0.1
    shininess: float = 0.2


@dataclass(frozen=True)
class Box:
    """Box centred at `pos`, half-sizes `size`, rotated by `yaw` about z."""

    name: str
    pos: Vec3
    size: Vec3
    material: str
    yaw: float = 0.0

    @property
    def z_range(self) -> tuple[float, float]:
        return self.pos[2] - self.size[2], self.pos[2] + self.size[2]

    def footprint(self) -> list[Vec2]:
        """Corners (x, y) of the footprint rectangle, counter-clockwise."""
        return rect_corners(self.pos[0], self.pos[1], self.size[0], self.size[1], self.yaw)


@dataclass(frozen=True)
class Cylinder:
    """Vertical cylinder centred at `pos` with `radius` and `half_height`."""

    name: str
    pos: Vec3
    radius: float
    half_height: float
    material: str

    @property
    def z_range(self) -> tuple[float, float]:
        return self.pos[2] - self.half_height, self.pos[2] + self.half_height

    def footprint(self) -> list[Vec2]:
        return circle_points(self.pos[0], self.pos[1], self.radius)


@dataclass(frozen=True)
class Sphere:
    name: str
    pos: Vec3
    radius: float
    material: str

    @property
    def z_range(self) -> tuple[float, float]:
        return self.pos[2] - self.radius, self.pos[2] + self.radius

    def footprint(self) -> list[Vec2]:
        return circle_points(self.pos[0], self.pos[1], self.radius)


@dataclass(frozen=True)
class Wall:
    """Straight wall segment from `start` to `end` (centre line) standing on z = z0 up to z1."""

    name: str
    start: Vec2
    end: Vec2
    material: str
    thickness: float = 0.1
    z0: float = 0.0
    z1: float = 2.5

    def to_box(self) -> Box:
        (x0, y0), (x1, y1) = self.start, self.end
        length = math.hypot(x1 - x0, y1 - y0)
        yaw = math.atan2(y1 - y0, x1 - x0)
        half_h = 0.5 * (self.z1 - self.z0)
        centre = (0.5 * (x0 + x1), 0.5 * (y0 + y1), self.z0 + half_h)
        if abs(x1 - x0) < 1e-9:  # axis-aligned walls get no rotation
            return Box(self.name, centre, (0.5 * self.thickness, 0.5 * length, half_h), self.material)
        return Box(
            self.name,
            centre,
            (0.5 * length, 0.5 * self.thickness, half_h),
            self.material,
            yaw=0.0 if abs(y1 - y0) < 1e-9 else yaw,
        )

    @property
    def z_range(self) -> tuple[float, float]:
        return self.z0, self.z1

    def footprint(self) -> list[Vec2]:
        return self.to_box().footprint()


Primitive = Box | Cylinder | Sphere | Wall


@dataclass(frozen=True)
class Room:
    """Axis-aligned room footprint [x0, x1] x [y0, y1] (wall centre lines) of a given kind."""

    name: str
    kind: str
    x0: float
    y0: float
    x1: float
    y1: float
    floor_material: str

    @property
    def area(self) -> float:
        return (self.x1 - self.x0) * (self.y1 - self.y0)

    @property
    def centre(self) -> Vec2:
        return 0.5 * (self.x0 + self.x1), 0.5 * (self.y0 + self.y1)


@dataclass(frozen=True)
class Doorway:
    """Opening of `width` centred at (x, y) in a wall along `axis` ('x': the wall runs along x)."""

    name: str
    x: float
    y: float
    axis: str
    width: float
    rooms: tuple[int, int]


@dataclass(frozen=True)
class Light:
    """A directional or spot light; `cutoff` (degrees) only matters for spots."""

    name: str
    kind: str
    pos: Vec3
    dir: Vec3
    diffuse: Vec3
    cutoff: float = 70.0

    def __post_init__(self):
        if self.kind not in ("directional", "spot"):
            raise ValueError(f"Light {self.name!r}: kind {self.kind!r} must be 'directional' or 'spot'")


@dataclass(frozen=True)
class SceneSpec:
    """One scene: rooms, doorways, primitives (floors, walls, ceiling, lintels, furniture), lights, assets."""

    name: str
    seed: int
    split: str
    rooms: tuple[Room, ...]
    primitives: tuple[Primitive, ...]
    lights: tuple[Light, ...]
    materials: tuple[Material, ...]
    textures: tuple[Texture, ...]
    doorways: tuple[Doorway, ...] = ()
    wall_height: float = 2.5
    headlight_ambient: Vec3 = (0.3, 0.3, 0.3)
    headlight_diffuse: Vec3 = (0.4, 0.4, 0.4)
    meta: tuple[tuple[str, str], ...] = field(default=())

    @property
    def num_geoms(self) -> int:
        return len(self.primitives)

    @property
    def floor_area(self) -> float:
        """Total room area (m^2) measured on wall centre lines."""
        return sum(r.area for r in self.rooms)

    def bounds(self) -> tuple[Vec3, Vec3]:
        """Axis-aligned bounding box ((xmin, ymin, zmin), (xmax, ymax, zmax)) of all primitives."""
        lo = [math.inf] * 3
        hi = [-math.inf] * 3
        for p in self.primitives:
            xs, ys = zip(*p.footprint(), strict=True)
            z0, z1 = p.z_range
            for k, (a, b) in enumerate(((min(xs), max(xs)), (min(ys), max(ys)), (z0, z1))):
                lo[k], hi[k] = min(lo[k], a), max(hi[k], b)
        return tuple(lo), tuple(hi)

    def class_counts(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for p in self.primitives:
            c = class_of(p.name)
            counts[c] = counts.get(c, 0) + 1
        return counts


def class_of(name: str) -> str:
    """Semantic class name of a primitive name (the part before the first `_` or `:`)."""
    head = name.replace(":", "_").split("_", 1)[0].lower()
    return head if head in CLASS_ID and head != "none" else "clutter"


def check_name(name: str, cls: str) -> str:
    """Return `name` after checking it starts with semantic class `cls`."""
    if cls not in SEMANTIC_CLASSES or cls == "none":
        raise ValueError(f"class {cls!r} is not a semantic class; use one of {SEMANTIC_CLASSES[1:]}")
    if class_of(name) != cls:
        raise ValueError(f"primitive name {name!r} must start with '{cls}_' to be read as class {cls!r}")
    return name


def rect_corners(cx: float, cy: float, hx: float, hy: float, yaw: float) -> list[Vec2]:
    """Counter-clockwise corners of a rectangle with half-sizes (hx, hy) rotated by yaw around (cx, cy)."""
    c, s = math.cos(yaw), math.sin(yaw)
    out = []
    for ux, uy in ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)):
        out.append((cx + c * ux - s * uy, cy + s * ux + c * uy))
    return out


def circle_points(cx: float, cy: float, r: float, n: int = 16) -> list[Vec2]:
    """Polygon (n points, counter-clockwise) circumscribing a circle, so it covers the disc."""
    rr = r / math.cos(math.pi / n)
    return [
        (cx + rr * math.cos(2 * math.pi * k / n), cy + rr * math.sin(2 * math.pi * k / n)) for k in range(n)
    ]
