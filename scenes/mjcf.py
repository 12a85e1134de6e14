"""Compile a `SceneSpec` to a standalone MJCF file: static geoms and lights only (no robot, no bodies)."""

from __future__ import annotations

import math
from pathlib import Path
from xml.sax.saxutils import quoteattr

from scenes.spec import Box, Cylinder, Material, SceneSpec, Sphere, Texture, Wall, class_of
from scenes.textures import write_texture

NON_COLLIDING = ("rug", "floor", "ceiling")
ZNEAR_M = 0.01


def fmt(v: float, digits: int = 4) -> str:
    """Shortest fixed-point text of v with `digits` decimals (no '-0')."""
    s = f"{v:.{digits}f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def _vec(vs, digits: int = 4) -> str:
    return " ".join(fmt(v, digits) for v in vs)


def _texture_xml(t: Texture) -> str:
    attrs = [f"name={quoteattr(t.name)}", 'type="2d"']
    if t.is_image:
        attrs.append(f"file={quoteattr(t.file)}")
    else:
        attrs += [
            f'builtin="{t.kind}"',
            f'rgb1="{_vec(t.rgb1, 3)}"',
            f'rgb2="{_vec(t.rgb2, 3)}"',
            f'width="{t.width}"',
            f'height="{t.height}"',
        ]
        if t.mark != "none":
            attrs += [f'mark="{t.mark}"', f'markrgb="{_vec(t.markrgb, 3)}"', f'random="{fmt(t.random, 3)}"']
    return f"<texture {' '.join(attrs)}/>"


def _material_xml(m: Material) -> str:
    attrs = [f"name={quoteattr(m.name)}", f'rgba="{_vec(m.rgba, 3)}"']
    if m.texture:
        attrs += [
            f"texture={quoteattr(m.texture)}",
            f'texrepeat="{_vec(m.texrepeat)}"',
            f'texuniform="{"true" if m.texuniform else "false"}"',
        ]
    attrs += [f'specular="{fmt(m.specular, 3)}"', f'shininess="{fmt(m.shininess, 3)}"']
    return f"<material {' '.join(attrs)}/>"


def _geom_xml(p) -> str:
    if isinstance(p, Wall):
        p = p.to_box()
    if isinstance(p, Box):
        head = f'type="box" pos="{_vec(p.pos)}" size="{_vec(p.size)}"'
        if p.yaw:
            head += f' quat="{_vec((math.cos(0.5 * p.yaw), 0, 0, math.sin(0.5 * p.yaw)), 6)}"'
    elif isinstance(p, Cylinder):
        head = f'type="cylinder" pos="{_vec(p.pos)}" size="{fmt(p.radius)} {fmt(p.half_height)}"'
    elif isinstance(p, Sphere):
        head = f'type="sphere" pos="{_vec(p.pos)}" size="{fmt(p.radius)}"'
    else:
        raise TypeError(f"primitive {p!r} is not a Box, Cylinder, Sphere or Wall")
    col = "0" if class_of(p.name) in NON_COLLIDING else "1"
    return (
        f"<geom name={quoteattr(p.name)} {head} material={quoteattr(p.material)} "
        f'contype="{col}" conaffinity="{col}"/>'
    )


def to_mjcf(spec: SceneSpec, texture_dir: str | None = None) -> str:
    """MJCF text of `spec`; deterministic. `texture_dir` (relative to the XML file) holds the PNG textures."""
    _check_refs(spec)
    (x0, y0, z0), (x1, y1, z1) = spec.bounds()
    centre = (0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.5 * (z0 + z1))
    diag = math.dist((x0, y0, z0), (x1, y1, z1))
    extent = max(1.0, 0.5 * diag)
    zfar = max(20.0, 2.0 * diag)
    has_images = any(t.is_image for t in spec.textures)
    texdir = texture_dir if texture_dir is not None else f"{spec.name}_textures"
    compiler = '<compiler angle="radian" autolimits="true"'
    compiler += f" texturedir={quoteattr(texdir.rstrip('/') + '/')}/>" if has_images else "/>"
    meta = "; ".join(f"{k}={v}" for k, v in spec.meta)
    lines = [
        f"<mujoco model={quoteattr(spec.name)}>",
        f"  <!-- scenes.generate: split={spec.split} seed={spec.seed} rooms={len(spec.rooms)} "
        f"area={spec.floor_area:.1f}m2 geoms={spec.num_geoms}{'; ' + meta if meta else ''} -->",
        f"  {compiler}",
        f'  <statistic center="{_vec(centre, 3)}" extent="{fmt(extent, 3)}"/>',
        "  <visual>",
        f'    <headlight ambient="{_vec(spec.headlight_ambient, 3)}" '
        f'diffuse="{_vec(spec.headlight_diffuse, 3)}" specular="0.05 0.05 0.05"/>',
        f'    <map znear="{fmt(ZNEAR_M / extent, 6)}" zfar="{fmt(zfar / extent, 4)}"/>',
        "  </visual>",
        "  <asset>",
        *(f"    {_texture_xml(t)}" for t in spec.textures),
        *(f"    {_material_xml(m)}" for m in spec.materials),
        "  </asset>",
        "  <worldbody>",
    ]
    for li in spec.lights:
        lines.append(
            f'    <light name={quoteattr(li.name)} type="{li.kind}" pos="{_vec(li.pos, 3)}" '
            f'dir="{_vec(li.dir, 4)}" diffuse="{_vec(li.diffuse, 3)}" specular="0.1 0.1 0.1" '
            'castshadow="false"' + (f' cutoff="{fmt(li.cutoff, 2)}"/>' if li.kind == "spot" else "/>")
        )
    lines += [f"    {_geom_xml(p)}" for p in spec.primitives]
    lines += ["  </worldbody>", "</mujoco>", ""]
    return "\n".join(lines)


def _check_refs(spec: SceneSpec) -> None:
    tex = {t.name for t in spec.textures}
    mats = {m.name for m in spec.materials}
    for m in spec.materials:
        if m.texture and m.texture not in tex:
            raise ValueError(
                f"material {m.name!r} uses texture {m.texture!r} which is not in spec.textures; add it"
            )
    names = set()
    for p in spec.primitives:
        if p.material not in mats:
            raise ValueError(
                f"geom {p.name!r} uses material {p.material!r} which is not in spec.materials; add it"
            )
        if p.name in names:
            raise ValueError(
                f"geom name {p.name!r} appears twice; MuJoCo needs unique names (number the parts)"
            )
        names.add(p.name)


def write_scene(spec: SceneSpec, out_dir: str | Path) -> Path:
    """Write `<out_dir>/<name>.xml` plus its PNG textures in `<out_dir>/<name>_textures/`; return the xml."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    texdir = f"{spec.name}_textures"
    images = [t for t in spec.textures if t.is_image]
    if images:
        (out / texdir).mkdir(exist_ok=True)
        for t in images:
            write_texture(t, out / texdir)
    path = out / f"{spec.name}.xml"
    path.write_text(to_mjcf(spec, texdir))
    return path
