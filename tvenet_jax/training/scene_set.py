"""Scene sets for training and evaluation: generated ones, cached on disk by split and index, or a folder of your own
MJCF scenes (`scenes.dir`)."""

from __future__ import annotations

import math
from pathlib import Path

from tvenet_jax.training.config import SceneSetConfig


def scene_files(folder: str | Path) -> list[Path]:
    """The scene files of a folder: its .xml files whose root element is <mujoco> (not <mujocoinclude> parts)."""
    import xml.etree.ElementTree as ET

    out = []
    for path in sorted(Path(folder).glob("*.xml")):
        try:
            root = next(ET.iterparse(path, events=("start",)))[1].tag
        except (ET.ParseError, StopIteration):
            root = "mujoco"  # broken XML: let the loader report it
        if root != "mujocoinclude":
            out.append(path)
    return out


def _measure(folder: str | Path, split: str) -> tuple[list[Path], dict, dict]:
    """The scene files of `folder` for `split` with the geom and triangle tables each needs."""
    import mujoco

    from tvenet_jax.sim.scene_loader import SceneError, check_static, convert

    root = Path(folder)
    if not root.is_dir():
        raise SceneError(f"scenes.dir={folder}: not a folder; give a folder of MJCF scene files (.xml)")
    where = root / split if (root / split).is_dir() else root
    paths = scene_files(where)
    if not paths:
        raise SceneError(f"scenes.dir={folder}: no .xml scenes in {where} (write some: python -m scenes.generate)")
    need, need_tri = {}, {}
    for path in paths:
        try:
            model = mujoco.MjModel.from_xml_path(str(path))
        except ValueError as e:
            raise SceneError(f"{path}: MuJoCo could not load the scene: {' '.join(str(e).split())}") from e
        check_static(model, str(path))
        table = convert(model, None, str(path))[0]
        need[path], need_tri[path] = table.capacity, table.triangle_capacity
    return paths, need, need_tri


def triangle_capacity(folder: str | Path, splits=("train", "val")) -> int:
    """The mesh triangle table (env.max_triangles) that holds every scene `user_scenes` takes from `folder` for
    `splits` (0: no mesh geoms)."""
    return max(max(_measure(folder, split)[2].values()) for split in splits)


def map_cells_needed(folder: str | Path, res: float, multiple: int, splits=("train", "val")) -> int:
    """The allocentric map side (cells, a multiple of `multiple`) that holds every scene of `folder` for `splits`
    with the map margin (`map_fit_problem`'s need)."""
    from tvenet_jax.sim.scene_loader import MAP_MARGIN_M, load_scene

    paths = dict.fromkeys(p for split in splits for p in _measure(folder, split)[0])  # a flat folder serves both
    return max(load_scene(p, capacity=None, triangles=None).map_cells(res, MAP_MARGIN_M, multiple) for p in paths)


def user_scenes(folder: str | Path, split: str, max_geoms: int, max_triangles: int | None = None) -> list[Path]:
    """Every .xml of `folder` (of `folder/<split>` when that sub-folder exists), after checking that each loads and
    fits a geom table of `max_geoms` (and, unless None, a mesh triangle table of `max_triangles`): the scenes that do
    not are reported together, with the capacity that holds them all (nothing is skipped silently)."""
    from tvenet_jax.sim.scene_loader import SceneError

    paths, need, need_tri = _measure(folder, split)
    checks = (  # (needs, capacity, what does not fit, setting, fix given the capacity that holds them all)
        (need_tri, max_triangles, "have mesh geoms that do not fit the triangle table of", "env.max_triangles",
         "--set env.max_triangles={n} (it holds all of them), or simplify those meshes"),
        (need, max_geoms, "do not fit the geom table of", "env.max_geoms",
         "--set env.max_geoms={n} (it holds all of them; raise env.physics.*_slots likewise if the physics asks), "
         "or simplify those scenes"),
    )
    for needs, capacity, what, setting, fix in checks:
        over = {p: n for p, n in needs.items() if capacity is not None and n > capacity}
        if over:
            listed = "; ".join(f"{p.name} needs {n}" for p, n in sorted(over.items(), key=lambda kv: -kv[1])[:8])
            raise SceneError(
                f"scenes.dir={folder}: {len(over)} of {len(paths)} scenes {what} {setting}={capacity} ({listed}); "
                f"{len(paths) - len(over)} fit. Pass {fix.format(n=max(needs.values()))}"
            )
    return paths


def ensure_scenes(
    cfg: SceneSetConfig, split: str, count: int, cache_dir: str | Path, max_geoms: int,
    max_triangles: int | None = None,
) -> list[Path]:
    """Paths of scenes 0..count-1 of `split`, generating (deterministically) any that are missing; with
    `cfg.dir`, every scene of that folder instead (`user_scenes`: `dir/<split>/` when present; count is ignored;
    max_triangles: the triangle table they must fit, None: not checked)."""
    if getattr(cfg, "dir", ""):
        return user_scenes(cfg.dir, split, max_geoms, max_triangles)
    from scenes.config import GenConfig
    from scenes.generate import sample_spec, scene_seed
    from scenes.mjcf import write_scene

    gen = GenConfig(
        min_rooms=cfg.min_rooms,
        max_rooms=cfg.max_rooms,
        min_area=cfg.min_area,
        max_area=cfg.max_area,
        max_geoms=max_geoms,
    )
    tag = f"r{cfg.min_rooms}-{cfg.max_rooms}_a{cfg.min_area:g}-{cfg.max_area:g}_g{max_geoms}"
    out = Path(cache_dir) / f"{split}_{tag}"
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(count):
        spec = sample_spec(scene_seed(split, i), split, gen)
        path = out / f"{spec.name}.xml"
        if not path.is_file():
            path = write_scene(spec, out)
        paths.append(path)
    return paths


def map_multiple(global_map_size: int) -> int:
    """Map sides that training accepts are multiples of this: 16 cells and the Global Policy's input side G."""
    return math.lcm(16, global_map_size)


_FIX = "pass --set maps.map_size={n} (it holds all of them), or use smaller apartments"


def map_fit_problem(scenes, map_size: int, res: float, multiple: int, what: str = "maps.map_size",
                    fix: str = _FIX) -> str | None:
    """None if the allocentric map of `map_size` cells holds every apartment (loaded scenes) with MAP_MARGIN_M of
    room, else a message naming the first that it does not and the smallest map side n (a multiple of
    `multiple`) that holds them all (`fix` formats it): agents would drive off their map."""
    from tvenet_jax.sim.scene_loader import MAP_MARGIN_M

    need = {s.path: s.map_cells(res, MAP_MARGIN_M, multiple) for s in scenes}
    too_big = [p for p, n in need.items() if n > map_size]
    if not too_big:
        return None
    x0, y0, x1, y1 = next(s.bounds for s in scenes if s.path == too_big[0])
    return (
        f"{too_big[0]}: the apartment spans {x1 - x0:.1f} x {y1 - y0:.1f} m, but {what}={map_size} cells of "
        f"{res:g} m cover {map_size * res:.1f} m with {MAP_MARGIN_M:g} m of margin needed on each side "
        f"({len(too_big)} of {len(scenes)} scenes do not fit); {fix.format(n=max(need.values()))}"
    )


def check_map_holds(scenes, map_size: int, res: float, multiple: int, what: str = "maps.map_size",
                    fix: str = _FIX) -> None:
    """Raise SceneError with `map_fit_problem`'s message when there is one."""
    from tvenet_jax.sim.scene_loader import SceneError

    problem = map_fit_problem(scenes, map_size, res, multiple, what, fix)
    if problem:
        raise SceneError(problem)
