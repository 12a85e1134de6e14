"""Procedural multi-room apartments: `sample_spec(seed, split, cfg) -> SceneSpec`; a CLI writes MJCF + PNG.

    python -m scenes.generate --split train --count 100 --out data/scenes/train [--min-rooms 1 --max-rooms 8]

Splits never share a scene, twice over: `scene_seed(split, index)` gives each split its own seed range, and
`sample_spec` keys its random stream on the split too, so one integer seed gives different scenes per split.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from scenes.config import GenConfig
from scenes.furnish import furnish
from scenes.layout import Plan, sample_plan, wall_segments
from scenes.palette import Look, sample_look
from scenes.placement import make_space
from scenes.spec import SPLITS, Box, Cylinder, Doorway, Light, Primitive, Room, SceneSpec, Sphere, Wall

SEEDS_PER_SPLIT = 1_000_000_000
SPLIT_SEED_BASE = {split: k * SEEDS_PER_SPLIT for k, split in enumerate(SPLITS)}
SPLIT_KEY = {"train": 0x7472, "val": 0x7661, "test": 0x7465}  # mixed into the RNG seed
FLOOR_THICKNESS = 0.05
CEILING_THICKNESS = 0.05

__all__ = [
    "GenConfig",
    "SPLIT_KEY",
    "SPLIT_SEED_BASE",
    "sample_spec",
    "scene_name",
    "scene_seed",
    "split_of_seed",
]


def scene_seed(split: str, index: int) -> int:
    """The seed of scene `index` of `split`; the splits' seed ranges are disjoint."""
    if split not in SPLIT_SEED_BASE:
        raise ValueError(f"split {split!r} is unknown; use one of {SPLITS}")
    if not 0 <= index < SEEDS_PER_SPLIT:
        raise ValueError(f"scene index {index} is out of range; use 0 <= index < {SEEDS_PER_SPLIT}")
    return SPLIT_SEED_BASE[split] + int(index)


def split_of_seed(seed: int) -> tuple[str, int]:
    """(split, index) that `scene_seed` maps to `seed`."""
    k, index = divmod(int(seed), SEEDS_PER_SPLIT)
    if not 0 <= k < len(SPLITS):
        raise ValueError(f"seed {seed} is outside every split's range [0, {len(SPLITS) * SEEDS_PER_SPLIT})")
    return SPLITS[k], index


def scene_name(split: str, seed: int) -> str:
    """`<split>_<index>` for a seed of the split's own range, else `<split>_seed<seed>`."""
    k, index = divmod(int(seed), SEEDS_PER_SPLIT)
    if k < len(SPLITS) and SPLITS[k] == split:
        return f"{split}_{index:05d}"
    return f"{split}_seed{seed}"


def _architecture(plan: Plan, look: Look, cfg: GenConfig, rng: np.random.Generator):
    t, h = cfg.wall_thickness, cfg.wall_height
    rooms, floors = [], []
    for i, (r, kind) in enumerate(zip(plan.rooms, plan.kinds, strict=True)):
        mats = look.floors[kind]
        mat = mats[int(rng.integers(len(mats)))]
        rooms.append(Room(f"room{i}_{kind}", kind, r.x0, r.y0, r.x1, r.y1, mat))
        floors.append(
            Box(
                f"floor_{i}",
                (0.5 * (r.x0 + r.x1), 0.5 * (r.y0 + r.y1), -0.5 * FLOOR_THICKNESS),
                (0.5 * r.w, 0.5 * r.h, 0.5 * FLOOR_THICKNESS),
                mat,
            )
        )
    walls = []
    for k, (a, b) in enumerate(wall_segments(plan, t)):
        accent = len(look.walls) > 1 and rng.random() < 0.35
        walls.append(Wall(f"wall_{k}", a, b, look.walls[1 if accent else 0], t, 0.0, h))
    doorways, lintels = [], []
    for k, o in enumerate(plan.openings):
        doorways.append(Doorway(f"door_{k}", o.x, o.y, o.axis, o.width, o.rooms))
        half = (0.5 * o.width, 0.5 * t) if o.axis == "x" else (0.5 * t, 0.5 * o.width)
        hz = 0.5 * (h - cfg.door_height)
        lintels.append(Box(f"door_{k}_lintel", (o.x, o.y, cfg.door_height + hz), (*half, hz), look.door))
    x0 = min(r.x0 for r in plan.rooms) - 0.5 * t
    x1 = max(r.x1 for r in plan.rooms) + 0.5 * t
    y0 = min(r.y0 for r in plan.rooms) - 0.5 * t
    y1 = max(r.y1 for r in plan.rooms) + 0.5 * t
    ceiling = Box(
        "ceiling_0",
        (0.5 * (x0 + x1), 0.5 * (y0 + y1), h + 0.5 * CEILING_THICKNESS),
        (0.5 * (x1 - x0), 0.5 * (y1 - y0), 0.5 * CEILING_THICKNESS),
        look.ceiling,
    )
    return rooms, floors, walls, doorways, lintels, ceiling


def _lights(rng: np.random.Generator, rooms: list[Room], cfg: GenConfig) -> list[Light]:
    n = int(rng.integers(1, cfg.max_lights + 1))
    xs = [r.x0 for r in rooms] + [r.x1 for r in rooms]
    ys = [r.y0 for r in rooms] + [r.y1 for r in rooms]
    cx, cy = 0.5 * (min(xs) + max(xs)), 0.5 * (min(ys) + max(ys))
    d = np.array([rng.uniform(-0.4, 0.4), rng.uniform(-0.4, 0.4), -1.0])
    d /= np.linalg.norm(d)
    g = round(float(rng.uniform(0.3, 0.6)), 3)
    warm = round(float(rng.uniform(0.9, 1.0)), 3)
    out = [
        Light(
            "light_0",
            "directional",
            (cx, cy, cfg.wall_height + 3.0),
            tuple(round(float(v), 4) for v in d),
            (g, g, round(g * warm, 3)),
        )
    ]
    for k in range(1, n):
        r = rooms[int(rng.integers(len(rooms)))]
        px, py = r.centre
        d = np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), -1.0])
        d /= np.linalg.norm(d)
        g = round(float(rng.uniform(0.2, 0.5)), 3)
        out.append(
            Light(
                f"light_{k}",
                "spot",
                (px, py, cfg.wall_height - 0.1),
                tuple(round(float(v), 4) for v in d),
                (g, g, g),
                round(float(rng.uniform(50, 80)), 1),
            )
        )
    return out


def _type_budget(arch, max_geoms: int) -> dict[type, int]:
    """Per-primitive-type room left in the loader's padded layout (tvenet_jax.core.geoms.type_ranges)."""
    from tvenet_jax.core.geoms import BOX, CYLINDER, SPHERE, type_ranges

    ranges = type_ranges(max_geoms)
    cap = {Box: ranges[BOX][1] - ranges[BOX][0], Cylinder: ranges[CYLINDER][1] - ranges[CYLINDER][0],
           Sphere: ranges[SPHERE][1] - ranges[SPHERE][0]}
    boxes_used = sum(isinstance(p, (Box, Wall)) for p in arch)
    return {Box: cap[Box] - boxes_used, Cylinder: cap[Cylinder], Sphere: cap[Sphere]}


def sample_spec(seed: int, split: str, cfg: GenConfig = GenConfig()) -> SceneSpec:
    """Sample a furnished apartment deterministically from (`split`, `seed`).

    Use `scene_seed(split, index)` for dataset scenes. Any seed >= 0 works: the random stream is keyed on the
    split as well, so the same seed in two splits gives two different scenes.
    """
    if split not in SPLIT_KEY:
        raise ValueError(f"split {split!r} is unknown; use one of {SPLITS}")
    if int(seed) != seed or seed < 0:
        raise ValueError(f"seed {seed!r} must be a non-negative integer; use scene_seed({split!r}, index)")
    rng = np.random.default_rng(np.random.SeedSequence([SPLIT_KEY[split], int(seed)]))
    n = int(rng.integers(cfg.min_rooms, cfg.max_rooms + 1))
    plan = sample_plan(rng, n, cfg)
    look = sample_look(rng, plan.kinds, cfg.texture_size)
    rooms, floors, walls, doorways, lintels, ceiling = _architecture(plan, look, cfg, rng)
    arch: list[Primitive] = [*floors, *walls, *lintels, ceiling]
    if len(arch) > cfg.max_geoms:
        arch = [*floors, *walls, ceiling]  # lintels are the only optional structure
    if len(arch) > cfg.max_geoms:
        raise ValueError(
            f"GenConfig.max_geoms={cfg.max_geoms} is below the {len(arch)} geoms the floors, walls "
            f"and ceiling of {n} rooms need; raise max_geoms or lower max_rooms"
        )
    spaces = [
        make_space(
            r,
            [o for o in plan.openings if i in o.rooms],
            cfg.wall_thickness,
            cfg.door_clearance,
            cfg.min_passage,
            cfg.max_fill,
            cfg.grid,
        )
        for i, r in enumerate(plan.rooms)
    ]
    furniture = furnish(
        rng,
        list(plan.kinds),
        spaces,
        look.palette,
        cfg.max_geoms - len(arch),
        cfg.placement_tries,
        cfg.item_spacing,
        _type_budget(arch, cfg.max_geoms),
    )
    lights = _lights(rng, rooms, cfg)
    amb = round(float(rng.uniform(0.2, 0.35)), 3)
    dif = round(float(rng.uniform(0.25, 0.45)), 3)
    return SceneSpec(
        name=scene_name(split, seed),
        seed=int(seed),
        split=split,
        rooms=tuple(rooms),
        primitives=tuple(arch + furniture),
        lights=tuple(lights),
        materials=look.materials,
        textures=look.textures,
        doorways=tuple(doorways),
        wall_height=cfg.wall_height,
        headlight_ambient=(amb, amb, amb),
        headlight_diffuse=(dif, dif, dif),
        meta=(("kinds", ",".join(plan.kinds)),),
    )


def _parse(argv):
    p = argparse.ArgumentParser(prog="python -m scenes.generate", description=__doc__.splitlines()[0])
    p.add_argument("--split", required=True, choices=SPLITS)
    p.add_argument("--count", type=int, required=True, help="number of scenes")
    p.add_argument("--out", type=Path, required=True, help="output folder for <name>.xml / <name>.png")
    p.add_argument("--start", type=int, default=0, help="index of the first scene in the split")
    d = GenConfig()
    p.add_argument("--min-rooms", type=int, default=d.min_rooms)
    p.add_argument("--max-rooms", type=int, default=d.max_rooms)
    p.add_argument("--min-area", type=float, default=d.min_area)
    p.add_argument("--max-area", type=float, default=d.max_area)
    p.add_argument("--max-geoms", type=int, default=d.max_geoms)
    p.add_argument("--no-preview", action="store_true", help="skip the top-down PNG previews")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    from scenes.mjcf import write_scene
    from scenes.preview import write_preview

    args = _parse(argv)
    for name in ("min_area", "max_area"):
        if not math.isfinite(getattr(args, name)):
            flag = f"--{name.replace('_', '-')}"
            print(f"error: {flag} {getattr(args, name)}: must be a finite area (m2)", file=sys.stderr)
            return 2
    try:
        cfg = replace(
            GenConfig(),
            min_rooms=args.min_rooms,
            max_rooms=args.max_rooms,
            min_area=args.min_area,
            max_area=args.max_area,
            max_geoms=args.max_geoms,
        )
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.count < 0 or args.start < 0:
        print("error: --count and --start must be >= 0", file=sys.stderr)
        return 2
    try:
        if args.out.exists() and not args.out.is_dir():
            raise NotADirectoryError(20, "is a file, not a folder")
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / ".write_probe").write_text("")
        (args.out / ".write_probe").unlink()
    except OSError as e:
        why = e.strerror or e
        print(f"error: --out {args.out}: cannot write there ({why}); choose a writable --out", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    for index in range(args.start, args.start + args.count):
        spec = sample_spec(scene_seed(args.split, index), args.split, cfg)
        path = write_scene(spec, args.out)
        if not args.no_preview:
            write_preview(spec, args.out / f"{spec.name}.png")
        print(f"{path}: {len(spec.rooms)} rooms, {spec.floor_area:.1f} m2, {spec.num_geoms} geoms")
    dt = time.perf_counter() - t0
    print(f"wrote {args.count} scenes to {args.out} in {dt:.1f} s ({dt / max(1, args.count):.3f} s/scene)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
