"""Per-scene look: textures and materials for floors, walls, ceiling and furniture roles, from a seed."""

from __future__ import annotations

import colorsys
from dataclasses import dataclass

import numpy as np

from scenes.spec import Material, Texture

WET_ROOMS = ("kitchen", "bathroom")


@dataclass(frozen=True)
class Look:
    """Assets of one scene plus which material serves which purpose.

    floors:  room kind -> candidate floor material names
    walls:   wall materials (the first is the main paint)
    palette: furniture role -> material names (see scenes.catalogue.Palette)
    """

    textures: tuple[Texture, ...]
    materials: tuple[Material, ...]
    floors: dict[str, tuple[str, ...]]
    walls: tuple[str, ...]
    ceiling: str
    door: str
    palette: dict[str, tuple[str, ...]]


def _hsv(h: float, s: float, v: float) -> tuple[float, float, float]:
    return tuple(round(c, 3) for c in colorsys.hsv_to_rgb(h % 1.0, s, v))


def _scale(c, k: float) -> tuple[float, float, float]:
    return tuple(round(min(1.0, max(0.0, x * k)), 3) for x in c)


class _Builder:
    def __init__(self, rng: np.random.Generator, size: int):
        self.rng, self.size = rng, size
        self.textures: list[Texture] = []
        self.materials: list[Material] = []

    def u(self, lo, hi) -> float:
        return float(self.rng.uniform(lo, hi))

    def texture(self, kind: str, rgb1, rgb2=(0.0, 0.0, 0.0), count: int = 4, **kw) -> str:
        name = f"tex_{len(self.textures)}_{kind}"
        self.textures.append(
            Texture(
                name,
                kind,
                rgb1,
                rgb2,
                self.size,
                self.size,
                count=count,
                seed=int(self.rng.integers(2**31)),
                **kw,
            )
        )
        return name

    def material(self, role: str, rgba=(1.0, 1.0, 1.0, 1.0), texture=None, period: float = 1.0, **kw) -> str:
        name = f"mat_{len(self.materials)}_{role}"
        rep = round(1.0 / period, 4)
        self.materials.append(Material(name, tuple(rgba), texture, (rep, rep), **kw))
        return name

    def wood_colours(self):
        h = self.u(0.05, 0.11)
        light = _hsv(h, self.u(0.35, 0.6), self.u(0.55, 0.85))
        return light, _scale(light, self.u(0.55, 0.8))

    def floor(self, style: str) -> str:
        if style == "wood":
            c1, c2 = self.wood_colours()
            planks = int(self.rng.integers(5, 9))
            tex = self.texture("wood", c1, c2, count=planks)
            return self.material("floor", texture=tex, period=planks * self.u(0.14, 0.22))
        if style == "tiles":
            c = _hsv(self.u(0, 1), self.u(0.0, 0.25), self.u(0.6, 0.95))
            n = int(self.rng.integers(2, 5))
            tex = self.texture("tiles", c, _scale(c, 0.6), count=n)
            return self.material("floor", texture=tex, period=n * self.u(0.2, 0.45))
        if style == "checker":
            c = _hsv(self.u(0, 1), self.u(0.0, 0.3), self.u(0.6, 0.9))
            tex = self.texture("checker", c, _scale(c, self.u(0.3, 0.7)))
            return self.material("floor", texture=tex, period=2 * self.u(0.25, 0.45))
        if style == "carpet":
            c = _hsv(self.u(0, 1), self.u(0.1, 0.5), self.u(0.35, 0.75))
            tex = self.texture("carpet", c, _scale(c, self.u(0.6, 0.85)))
            return self.material("floor", texture=tex, period=self.u(0.4, 0.8))
        c = _hsv(self.u(0, 1), self.u(0.0, 0.2), self.u(0.45, 0.8))  # speckled linoleum / concrete
        tex = self.texture(
            "flat", c, mark="random", markrgb=_scale(c, 1.3), random=round(self.u(0.02, 0.1), 3)
        )
        return self.material("floor", texture=tex, period=self.u(0.5, 1.0))

    def wall(self, style: str) -> str:
        c = _hsv(self.u(0, 1), self.u(0.0, 0.3), self.u(0.7, 0.97))
        if style == "stripes":
            tex = self.texture(
                "stripes",
                c,
                _scale(_hsv(self.u(0, 1), self.u(0.1, 0.4), 0.9), 0.9),
                count=int(self.rng.integers(2, 7)) * 2,
            )
            return self.material("wall", texture=tex, period=self.u(0.4, 1.0))
        tex = self.texture(
            "flat", c, mark="random", markrgb=_scale(c, 0.9), random=round(self.u(0.01, 0.05), 3)
        )
        return self.material("wall", texture=tex, period=self.u(0.5, 1.0))

    def plain(self, role: str, rgb, specular: float = 0.1) -> str:
        return self.material(role, rgba=(*rgb, 1.0), specular=specular)


def sample_look(rng: np.random.Generator, room_kinds: tuple[str, ...], texture_size: int = 64) -> Look:
    """Textures/materials for a scene with rooms of the given kinds."""
    b = _Builder(rng, texture_size)
    dry_style = ["wood", "carpet", "flat"][int(rng.choice(3, p=[0.6, 0.2, 0.2]))]
    dry = b.floor(dry_style)
    floors: dict[str, tuple[str, ...]] = {}
    wet = None
    soft = None
    for kind in dict.fromkeys(room_kinds):
        if kind in WET_ROOMS:
            wet = wet or b.floor("tiles" if rng.random() < 0.6 else "checker")
            floors[kind] = (wet,)
        elif kind == "bedroom" and rng.random() < 0.5:
            soft = soft or b.floor("carpet" if dry_style != "carpet" else "wood")
            floors[kind] = (soft,)
        else:
            floors[kind] = (dry,)
    walls = [b.wall("paint")]
    if rng.random() < 0.7:
        walls.append(b.wall("stripes" if rng.random() < 0.6 else "paint"))
    ceiling = b.material(
        "ceiling", texture=b.texture("gradient", (0.95, 0.95, 0.93), (0.8, 0.8, 0.78)), period=2.5
    )
    door = b.plain("door", _hsv(b.u(0.05, 0.12), b.u(0.1, 0.5), b.u(0.6, 0.95)))

    c1, c2 = b.wood_colours()
    wood_tex = b.material(
        "wood", texture=b.texture("wood", c1, c2, count=int(rng.integers(1, 3))), period=b.u(0.4, 0.8)
    )
    woods = (wood_tex, b.plain("wood", b.wood_colours()[1]), b.plain("wood", _hsv(0, 0, b.u(0.85, 0.97))))
    fabrics = []
    for _ in range(3):
        c = _hsv(b.u(0, 1), b.u(0.15, 0.6), b.u(0.3, 0.8))
        if rng.random() < 0.5:
            tex = b.texture("flat", c, mark="random", markrgb=_scale(c, 0.7), random=round(b.u(0.05, 0.2), 3))
            fabrics.append(b.material("fabric", texture=tex, period=b.u(0.2, 0.5)))
        else:
            fabrics.append(b.plain("fabric", c))
    bedding = tuple(b.plain("bedding", _hsv(b.u(0, 1), b.u(0.0, 0.25), b.u(0.8, 0.98))) for _ in range(2))
    rug_styles = ("carpet", "checker", "stripes")
    rugs = []
    for _ in range(2):
        c = _hsv(b.u(0, 1), b.u(0.2, 0.7), b.u(0.3, 0.8))
        style = rug_styles[int(rng.integers(3))]
        count = int(rng.integers(2, 6)) * 2 if style == "stripes" else 4
        tex = b.texture(style, c, _scale(_hsv(b.u(0, 1), b.u(0.2, 0.6), 0.8), 0.8), count=count)
        rugs.append(b.material("rug", texture=tex, period=b.u(0.3, 0.9)))
    palette = {
        "wood": woods,
        "fabric": tuple(fabrics),
        "bedding": bedding,
        "metal": (
            b.plain("metal", _hsv(0, 0, b.u(0.2, 0.5)), 0.6),
            b.plain("metal", _hsv(0, 0, b.u(0.6, 0.8)), 0.6),
        ),
        "stone": (b.plain("stone", _hsv(b.u(0, 1), b.u(0.0, 0.1), b.u(0.3, 0.9)), 0.4),),
        "leaf": tuple(b.plain("leaf", _hsv(b.u(0.22, 0.4), b.u(0.5, 0.8), b.u(0.25, 0.6))) for _ in range(2)),
        "pot": (
            b.plain("pot", _hsv(b.u(0.02, 0.08), b.u(0.5, 0.7), b.u(0.5, 0.8))),
            b.plain("pot", _hsv(0, 0, b.u(0.8, 0.95))),
        ),
        "shade": (b.plain("shade", _hsv(b.u(0.08, 0.15), b.u(0.1, 0.3), b.u(0.85, 1.0))),),
        "rug": tuple(rugs),
        "clutter": tuple(
            b.plain("clutter", _hsv(b.u(0, 1), b.u(0.5, 0.9), b.u(0.5, 0.95))) for _ in range(3)
        ),
    }
    return Look(tuple(b.textures), tuple(b.materials), floors, tuple(walls), ceiling, door, palette)
