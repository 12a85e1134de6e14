"""Write scenes/examples/mesh_furniture.xml and its mesh assets: a room whose furniture is triangle meshes.

    python -m scenes.make_mesh_example [--out scenes/examples]

The meshes are built here from triangles with numpy (no downloads): a dining table (OBJ), a chair with a slatted
back (binary STL, used twice), a plant (a UV sphere on a pot, OBJ, about 700 triangles) and a hexagonal stool given
inline in the MJCF (`vertex`/`face`). Walls have arbitrary names; the floor is a plane. Every box of a piece is a
closed surface with counter-clockwise (outward) faces, as MuJoCo expects.
"""

from __future__ import annotations

import argparse
import struct
from pathlib import Path

import numpy as np

ASSETS = "mesh_assets"
# a box's 12 triangles over its corners (index = 4 x + 2 y + z), two per face (`outward` orients them)
_BOX_FACES = np.array([
    [0, 2, 3], [0, 3, 1],  # -x
    [4, 5, 7], [4, 7, 6],  # +x
    [0, 1, 5], [0, 5, 4],  # -y
    [2, 6, 7], [2, 7, 3],  # +y
    [0, 4, 6], [0, 6, 2],  # -z
    [1, 3, 7], [1, 7, 5],  # +z
])


def outward(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A convex piece with every face counter-clockwise seen from outside (normal away from the centre)."""
    tri = v[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    flip = np.sum(n * (tri.mean(axis=1) - v.mean(axis=0)), axis=-1) < 0
    f = f.copy()
    f[flip] = f[flip][:, ::-1]
    return v, f


def box(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """(vertices float[8, 3], faces int[12, 3]) of the axis-aligned box [lo, hi]."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    v = np.array([[(hi if (k >> (2 - a)) & 1 else lo)[a] for a in range(3)] for k in range(8)])
    return outward(v, _BOX_FACES)


def merge(parts) -> tuple[np.ndarray, np.ndarray]:
    """One mesh from several (vertices, faces) pieces."""
    verts, faces, n = [], [], 0
    for v, f in parts:
        verts.append(v)
        faces.append(f + n)
        n += len(v)
    return np.concatenate(verts), np.concatenate(faces)


def table() -> tuple[np.ndarray, np.ndarray]:
    """1.2 x 0.7 m top at 0.72-0.76 m on four 5 cm legs inset 5 cm."""
    parts = [box((-0.6, -0.35, 0.72), (0.6, 0.35, 0.76))]
    for sx in (-1, 1):
        for sy in (-1, 1):
            cx, cy = sx * 0.5, sy * 0.25
            parts.append(box((cx - 0.025, cy - 0.025, 0.0), (cx + 0.025, cy + 0.025, 0.72)))
    return merge(parts)


def chair() -> tuple[np.ndarray, np.ndarray]:
    """0.44 x 0.44 m seat at 0.43-0.46 m, four legs, two back posts to 0.9 m and three slats between them."""
    parts = [box((-0.22, -0.22, 0.43), (0.22, 0.22, 0.46))]
    for sx in (-1, 1):
        for sy in (-1, 1):
            cx, cy = sx * 0.2, sy * 0.2
            parts.append(box((cx - 0.02, cy - 0.02, 0.0), (cx + 0.02, cy + 0.02, 0.43)))
    for sx in (-1, 1):
        parts.append(box((sx * 0.2 - 0.02, 0.18, 0.46), (sx * 0.2 + 0.02, 0.22, 0.9)))
    for z in (0.55, 0.67, 0.79):
        parts.append(box((-0.18, 0.185, z), (0.18, 0.215, z + 0.06)))
    return merge(parts)


def prism(n: int, radius: float, z0: float, z1: float) -> tuple[np.ndarray, np.ndarray]:
    """A closed n-sided upright prism: 4n - 4 triangles."""
    a = 2 * np.pi * np.arange(n) / n
    ring = np.stack([radius * np.cos(a), radius * np.sin(a)], -1)
    v = np.concatenate([np.c_[ring, np.full(n, z0)], np.c_[ring, np.full(n, z1)]])
    faces = []
    for i in range(n):
        j = (i + 1) % n
        faces += [[i, j, n + j], [i, n + j, n + i]]
    for i in range(1, n - 1):
        faces += [[0, i + 1, i], [n, n + i, n + i + 1]]  # bottom, top (fans)
    return outward(v, np.array(faces))


def sphere(radius: float, centre, slices: int = 24, stacks: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """A closed UV sphere: 2 slices (stacks - 1) triangles."""
    verts = [[0.0, 0.0, -radius]]
    for k in range(1, stacks):
        el = -np.pi / 2 + np.pi * k / stacks
        for i in range(slices):
            az = 2 * np.pi * i / slices
            verts.append([radius * np.cos(el) * np.cos(az), radius * np.cos(el) * np.sin(az), radius * np.sin(el)])
    verts.append([0.0, 0.0, radius])
    top = len(verts) - 1
    ring = lambda k, i: 1 + (k - 1) * slices + i % slices  # noqa: E731
    faces = []
    for i in range(slices):
        faces.append([0, ring(1, i + 1), ring(1, i)])
        faces.append([top, ring(stacks - 1, i), ring(stacks - 1, i + 1)])
    for k in range(1, stacks - 1):
        for i in range(slices):
            a, b, c, d = ring(k, i), ring(k, i + 1), ring(k + 1, i + 1), ring(k + 1, i)
            faces += [[a, b, c], [a, c, d]]
    return outward(np.asarray(verts) + np.asarray(centre, float), np.array(faces))


def plant() -> tuple[np.ndarray, np.ndarray]:
    """A 12-sided pot (0-0.35 m) under a foliage sphere (radius 0.3 m, centre 0.65 m)."""
    return merge([prism(12, 0.16, 0.0, 0.35), sphere(0.3, (0.0, 0.0, 0.65))])


def write_obj(path: Path, v: np.ndarray, f: np.ndarray) -> None:
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in v] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f]
    path.write_text("# written by scenes/make_mesh_example.py\n" + "\n".join(lines) + "\n")


def write_stl(path: Path, v: np.ndarray, f: np.ndarray) -> None:
    """Binary STL (80-byte header, count, per triangle: normal, 3 vertices, attribute)."""
    tri = v[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    out = bytearray(b"scenes/make_mesh_example.py".ljust(80, b" "))
    out += struct.pack("<I", len(f))
    for k in range(len(f)):
        out += struct.pack("<12fH", *n[k], *tri[k].reshape(-1), 0)
    path.write_bytes(bytes(out))


SCENE = """<!--
  mesh_furniture.xml: a 6 m x 5 m room furnished with triangle meshes, written by scenes/make_mesh_example.py
  (regenerate with: python -m scenes.make_mesh_example). A table (OBJ), two chairs (binary STL, one mesh used twice),
  a plant (OBJ) and a stool given inline (vertex/face); plane floor, walls with arbitrary names, spotlights
  without shadows (the JAX renderer draws none).
  Structure is inferred from the geometry:  python -m scenes.validate scenes/examples/mesh_furniture.xml
-->
<mujoco model="mesh_furniture">
  <compiler meshdir="{assets}"/>
  <asset>
    <mesh name="table_mesh" file="table.obj"/>
    <mesh name="chair_mesh" file="chair.stl"/>
    <mesh name="plant_mesh" file="plant.obj"/>
    <mesh name="stool_mesh" vertex="{stool_v}" face="{stool_f}"/>
    <material name="oak" rgba="0.62 0.45 0.28 1" specular="0.3" shininess="0.4"/>
    <material name="paint" rgba="0.85 0.84 0.8 1" specular="0.1"/>
    <material name="tiles" rgba="0.55 0.5 0.45 1" specular="0.2"/>
  </asset>
  <worldbody>
    <light pos="0 0 2.6" castshadow="false"/>
    <light pos="1.6 -1.2 2.4" diffuse="0.5 0.5 0.45" castshadow="false"/>
    <geom name="ground" type="plane" size="0 0 1" material="tiles"/>
    <geom name="south" type="box" pos="0 -2.55 1.3" size="3.1 0.05 1.3" material="paint"/>
    <geom name="north" type="box" pos="0 2.55 1.3" size="3.1 0.05 1.3" material="paint"/>
    <geom name="w_a" type="box" pos="-3.05 0 1.3" size="0.05 2.5 1.3" material="paint"/>
    <geom name="w_b" type="box" pos="3.05 0 1.3" size="0.05 2.5 1.3" material="paint"/>
    <body name="dining" pos="-0.8 0.6 0" euler="0 0 20">
      <geom name="table_dining" type="mesh" mesh="table_mesh" material="oak"/>
      <geom name="chair_1" type="mesh" mesh="chair_mesh" pos="0 -0.75 0" rgba="0.25 0.35 0.55 1"/>
      <geom name="chair_2" type="mesh" mesh="chair_mesh" pos="0.2 0.75 0" euler="0 0 180" rgba="0.25 0.35 0.55 1"/>
    </body>
    <geom name="plant_corner" type="mesh" mesh="plant_mesh" pos="2.3 1.8 0" rgba="0.25 0.5 0.22 1"/>
    <geom type="mesh" mesh="stool_mesh" pos="1.5 -1.2 0" euler="0 0 15" rgba="0.7 0.3 0.2 1"/>
    <geom name="box_crate" type="box" pos="-2.3 -1.8 0.25" size="0.3 0.3 0.25" rgba="0.6 0.55 0.35 1"/>
  </worldbody>
</mujoco>
"""


def write_example(out: Path) -> Path:
    """Write the scene and its assets under `out`; returns the scene's path."""
    assets = out / ASSETS
    assets.mkdir(parents=True, exist_ok=True)
    write_obj(assets / "table.obj", *table())
    write_stl(assets / "chair.stl", *chair())
    write_obj(assets / "plant.obj", *plant())
    sv, sf = prism(6, 0.2, 0.0, 0.45)
    fmt = lambda a: " ".join(f"{x:.4g}" for x in np.asarray(a).reshape(-1))  # noqa: E731
    path = out / "mesh_furniture.xml"
    path.write_text(SCENE.format(assets=ASSETS, stool_v=fmt(sv), stool_f=" ".join(str(int(i)) for i in sf.ravel())))
    return path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "examples")
    args = p.parse_args(argv)
    print(write_example(args.out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
