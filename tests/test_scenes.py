"""Scene authoring: catalogue, layout, generator, MJCF compiler, previews and the generate CLI."""

from __future__ import annotations

import math
import subprocess
import sys
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import cv2
import mujoco
import numpy as np
import pytest

from scenes.catalogue import KIND_CLASS, MAKERS, make_item, place
from scenes.config import GenConfig
from scenes.generate import SEEDS_PER_SPLIT, sample_spec, scene_seed, split_of_seed
from scenes.layout import Opening, Plan, Rect, wall_segments
from scenes.mjcf import _geom_xml, to_mjcf, write_scene
from scenes.placement import convex_overlap
from scenes.preview import CLASS_COLOURS, draw_preview
from scenes.spec import SPLITS, Box, Cylinder, Sphere, Texture, Wall, class_of
from scenes.textures import render_texture
from scenes.validate import fill_convex, free_space_map, largest_free_component, validate_scene

PALETTE = {
    r: (f"mat_{r}",)
    for r in ("wood", "fabric", "bedding", "metal", "leaf", "pot", "shade", "rug", "clutter", "stone")
}
REPO = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------- catalogue


@pytest.mark.parametrize("kind", sorted(MAKERS))
def test_catalogue_items_named_by_class_and_within_footprint(kind):
    rng = np.random.default_rng(0)
    for idx in (0, 3):
        item = make_item(kind, rng, idx, PALETTE)
        assert item.cls == KIND_CLASS[kind]
        hx, hy = item.half
        for p in item.parts:
            assert p.name.startswith(f"{item.cls}_{idx}_"), p.name
            assert class_of(p.name) == item.cls
            if isinstance(p, Box):
                xs, ys = zip(*p.footprint(), strict=True)
            else:  # exact disc extents (footprint() is a circumscribed polygon)
                xs, ys = (
                    (p.pos[0] - p.radius, p.pos[0] + p.radius),
                    (p.pos[1] - p.radius, p.pos[1] + p.radius),
                )
            assert -hx - 1e-6 <= min(xs) and max(xs) <= hx + 1e-6, (p.name, item.half)
            assert -hy - 1e-6 <= min(ys) and max(ys) <= hy + 1e-6, (p.name, item.half)
            assert p.z_range[0] >= -1e-9, p.name
        assert len({p.name for p in item.parts}) == len(item.parts)


def test_catalogue_covers_heights_and_overhangs():
    rng = np.random.default_rng(1)
    for _ in range(20):
        rug = make_item("rug", rng, 0, PALETTE)
        assert rug.height < 0.02 and not rug.blocks
        assert make_item("low_clutter", rng, 0, PALETTE).height < 0.2
        assert 0.2 < make_item("mid_clutter", rng, 0, PALETTE).height < 1.5
        assert make_item("bookcase", rng, 0, PALETTE).height > 1.5
        table = make_item("table", rng, 0, PALETTE)
        top = next(p for p in table.parts if p.name.endswith("_top"))
        legs = [p for p in table.parts if "_leg" in p.name]
        assert len(legs) == 4 and top.z_range[0] > 0.6
        # overhang: the top reaches past the outermost leg edge
        assert top.size[0] > max(abs(p.pos[0]) + p.radius for p in legs)
        shelf = make_item("wall_shelf", rng, 0, PALETTE)
        assert min(p.z_range[0] for p in shelf.parts) > 0.8


def test_place_rotates_and_translates():
    item = make_item("bed", np.random.default_rng(0), 0, PALETTE)
    head = next(p for p in item.parts if p.name.endswith("headboard"))
    placed = {p.name: p for p in place(item, 1.0, 2.0, math.pi / 2)}
    h = placed[head.name]
    # local (x, y) -> (1 - y, 2 + x) for a quarter turn
    assert h.pos[0] == pytest.approx(1.0 - head.pos[1])
    assert h.pos[1] == pytest.approx(2.0 + head.pos[0])
    assert h.yaw == pytest.approx(math.pi / 2)


def test_convex_overlap_known_answers():
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    assert convex_overlap(sq, sq + 0.5)
    assert not convex_overlap(sq, sq + [1.0, 0.0])  # touching edges
    assert not convex_overlap(sq, sq + [1.2, 0.3])
    c, s = math.cos(math.pi / 4), math.sin(math.pi / 4)
    diamond = (sq - 0.5) @ np.array([[c, s], [-s, c]]) + [1.65, 1.65]  # lower-left edge on x + y = 2.59
    assert not convex_overlap(sq, diamond)  # bounding boxes overlap, shapes do not
    assert convex_overlap(sq, diamond - 0.35)  # edge now on x + y = 1.89, cutting the corner (1, 1)


# ---------------------------------------------------------------- layout


def test_wall_segments_known_answer():
    plan = Plan(
        rooms=(Rect(0, 0, 2, 2), Rect(2, 0, 4, 2)),
        kinds=("living", "bedroom"),
        openings=(Opening(2.0, 1.0, "y", 0.8, (0, 1)),),
    )
    segs = sorted(
        (round(a[0], 6), round(a[1], 6), round(b[0], 6), round(b[1], 6)) for a, b in wall_segments(plan, 0.1)
    )
    assert segs == sorted(
        [
            (-0.05, 0.0, 4.05, 0.0),
            (-0.05, 2.0, 4.05, 2.0),
            (0.0, -0.05, 0.0, 2.05),
            (4.0, -0.05, 4.0, 2.05),
            (2.0, -0.05, 2.0, 0.6),
            (2.0, 1.4, 2.0, 2.05),
        ]
    )


def test_wall_to_box_axis_aligned():
    b = Wall("wall_0", (1.0, -1.0), (1.0, 3.0), "m").to_box()
    assert b.yaw == 0.0 and b.pos == (1.0, 1.0, 1.25) and b.size == (0.05, 2.0, 1.25)


# ---------------------------------------------------------------- seeds and splits


def test_split_seeds_are_disjoint():
    indices = [0, 1, 2, 17, 999, SEEDS_PER_SPLIT - 1]
    seeds = {s: {scene_seed(s, i) for i in indices} for s in SPLITS}
    for a in SPLITS:
        for b in SPLITS:
            if a != b:
                assert not seeds[a] & seeds[b]
        for i in indices:
            assert split_of_seed(scene_seed(a, i)) == (a, i)
    lo_hi = sorted((scene_seed(s, 0), scene_seed(s, SEEDS_PER_SPLIT - 1)) for s in SPLITS)
    assert all(lo_hi[k][1] < lo_hi[k + 1][0] for k in range(len(lo_hi) - 1))


def test_random_stream_is_keyed_on_the_split():
    # Even one integer seed used in two splits gives two different scenes.
    a, b = sample_spec(7, "train"), sample_spec(7, "val")
    assert a.primitives != b.primitives
    assert (a.name, b.name) == ("train_00007", "val_seed7")
    assert sample_spec(scene_seed("val", 7), "val").name == "val_00007"
    with pytest.raises(ValueError, match="split 'dev' is unknown"):
        scene_seed("dev", 0)
    with pytest.raises(ValueError, match="split 'dev' is unknown"):
        sample_spec(0, "dev")
    with pytest.raises(ValueError, match="non-negative integer"):
        sample_spec(-1, "train")
    with pytest.raises(ValueError, match="out of range"):
        scene_seed("test", -1)


# ---------------------------------------------------------------- determinism and MJCF text


def test_same_seed_same_bytes_different_seeds_differ(tmp_path):
    seed = scene_seed("train", 5)
    a, b = sample_spec(seed, "train"), sample_spec(seed, "train")
    assert to_mjcf(a) == to_mjcf(b)
    pa, pb = write_scene(a, tmp_path / "a"), write_scene(b, tmp_path / "b")
    assert pa.read_bytes() == pb.read_bytes()
    for png in sorted((tmp_path / "a" / f"{a.name}_textures").iterdir()):
        assert png.read_bytes() == (tmp_path / "b" / f"{a.name}_textures" / png.name).read_bytes()
    assert to_mjcf(sample_spec(seed + 1, "train")) != to_mjcf(a)


def test_geom_xml_golden():
    box = Box("table_0_top", (1.0, 2.0, 0.75), (0.5, 0.4, 0.02), "mat_1_wood", yaw=math.pi / 2)
    assert _geom_xml(box) == (
        '<geom name="table_0_top" type="box" pos="1 2 0.75" size="0.5 0.4 0.02" quat="0.707107 0 0 0.707107" '
        'material="mat_1_wood" contype="1" conaffinity="1"/>'
    )
    assert _geom_xml(Cylinder("plant_2_pot", (0.1, -0.25, 0.15), 0.2, 0.15, "m")) == (
        '<geom name="plant_2_pot" type="cylinder" pos="0.1 -0.25 0.15" size="0.2 0.15" material="m" '
        'contype="1" conaffinity="1"/>'
    )
    assert _geom_xml(Box("rug_0_mat", (0, 0, 0.005), (1, 1, 0.005), "m")).endswith(
        'contype="0" conaffinity="0"/>'
    )
    assert _geom_xml(Sphere("plant_0_foliage", (0, 0, -0.0), 0.3, "m")) == (
        '<geom name="plant_0_foliage" type="sphere" pos="0 0 0" size="0.3" material="m" '
        'contype="1" conaffinity="1"/>'
    )


def test_mjcf_structure_and_visual_settings(tmp_path):
    spec = sample_spec(scene_seed("train", 2), "train")
    path = write_scene(spec, tmp_path)
    root = ET.parse(path).getroot()
    assert root.tag == "mujoco" and root.get("model") == spec.name
    assert root.find("compiler").get("angle") == "radian"
    assert root.find("compiler").get("texturedir") == f"{spec.name}_textures/"
    assert root.find(".//body") is None
    assert root.find(".//joint") is None
    geoms = root.find("worldbody").findall("geom")
    assert len(geoms) == spec.num_geoms
    for g in geoms:
        assert g.get("material"), g.get("name")
        non_colliding = class_of(g.get("name")) in ("rug", "floor", "ceiling")
        assert g.get("contype") == g.get("conaffinity") == ("0" if non_colliding else "1")
    lights = root.find("worldbody").findall("light")
    assert 1 <= len(lights) <= 3 and all(li.get("castshadow") == "false" for li in lights)
    kinds = {t.get("builtin") for t in root.iter("texture")} | {
        Path(t.get("file")).suffix for t in root.iter("texture") if t.get("file")
    }
    assert ".png" in kinds and kinds & {"checker", "gradient", "flat"}
    model = mujoco.MjModel.from_xml_path(str(path))
    assert model.vis.map.znear * model.stat.extent == pytest.approx(0.01, rel=1e-3)
    assert model.vis.map.zfar * model.stat.extent >= 20.0
    assert model.ntex == len(spec.textures) and (model.geom_matid >= 0).all()


def test_scene_loads_from_any_cwd(tmp_path, monkeypatch):
    spec = sample_spec(scene_seed("test", 1), "test")
    path = write_scene(spec, tmp_path / "scenes").resolve()
    other = tmp_path / "elsewhere"
    other.mkdir()
    monkeypatch.chdir(other)
    model = mujoco.MjModel.from_xml_path(str(path))
    assert model.ngeom == spec.num_geoms
    for png in (path.parent / f"{spec.name}_textures").iterdir():
        img = cv2.imread(str(png))
        assert img is not None and img.shape[0] <= 128 and img.shape[1] <= 128


@pytest.mark.parametrize("kind", ["wood", "tiles", "carpet", "stripes"])
def test_texture_images(kind):
    tex = Texture(f"t_{kind}", kind, (0.8, 0.6, 0.4), (0.3, 0.2, 0.1), 64, 32, seed=3, count=4)
    img = render_texture(tex)
    assert img.shape == (32, 64, 3) and img.dtype == np.uint8
    assert np.array_equal(img, render_texture(tex))
    assert img.std() > 3.0  # has a pattern
    with pytest.raises(ValueError, match="128"):
        Texture("big", kind, (1, 1, 1), width=256)


# ---------------------------------------------------------------- generated scenes


def _furniture_maps(spec, fm):
    """Per-item footprint rasters on the FreeMap grid: {prefix: bool[H, W]} for blocking furniture."""
    items: dict[str, np.ndarray] = {}
    for p in spec.primitives:
        cls = class_of(p.name)
        if cls in ("floor", "wall", "ceiling", "door", "rug"):
            continue
        key = "_".join(p.name.split("_")[:2])
        grid = items.setdefault(key, np.zeros(fm.free.shape, np.uint8))
        fill_convex(grid, np.asarray(p.footprint()), np.asarray(fm.origin), fm.res)
    return {k: v.astype(bool) for k, v in items.items()}


def _rect(x0, y0, x1, y1):
    return [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]


ROOM_COUNTS = [1, 2, 4, 6, 8]


@pytest.mark.parametrize("split", SPLITS)
def test_generated_scenes_are_valid(split, tmp_path):
    # Every room count on the train split; the held-out splits (other seeds, the same generator) every other one.
    counts = ROOM_COUNTS if split == "train" else ROOM_COUNTS[::2]
    for index, n in enumerate(counts):
        cfg = GenConfig(min_rooms=n, max_rooms=n)
        spec = sample_spec(scene_seed(split, index), split, cfg)
        path = write_scene(spec, tmp_path)
        summary = validate_scene(path)
        assert summary.num_rooms == n == len(spec.rooms)
        assert summary.num_geoms == spec.num_geoms <= cfg.max_geoms
        assert cfg.min_area <= spec.floor_area <= cfg.max_area
        assert summary.floor_area_m2 == pytest.approx(spec.floor_area, rel=1e-6)
        assert summary.free_area_m2 >= 0.4 * summary.floor_area_m2
        assert summary.largest_free_m2 >= 0.9 * summary.free_area_m2
        for d in spec.doorways:
            assert 0.8 - 1e-9 <= d.width <= 1.0 + 1e-9

        model = mujoco.MjModel.from_xml_path(str(path))
        fm = free_space_map(model)
        # Every room is reachable: free space shrunk by a 0.1 m robot radius is one region touching all rooms.
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
        free = cv2.erode(fm.free.astype(np.uint8), kernel).astype(bool)
        main = largest_free_component(free)
        for r in spec.rooms:
            (i0, j0), (i1, j1) = fm.cell(r.x0, r.y0), fm.cell(r.x1, r.y1)
            assert main[i0:i1, j0:j1].any(), f"{spec.name}: room {r.name} is not reachable"

        # Furniture: no overlaps; nothing covers a wall or a doorway's 0.5 m clearance, or leaves the floor.
        items = _furniture_maps(spec, fm)
        walls = np.zeros(fm.free.shape, np.uint8)
        clear = np.zeros(fm.free.shape, np.uint8)
        for p in spec.primitives:
            if class_of(p.name) == "wall":
                fill_convex(walls, np.asarray(p.footprint()), np.asarray(fm.origin), fm.res)
        for d in spec.doorways:  # the clearance applies inside the two rooms the door joins
            a, b = (0.5 * d.width + 0.45, 0.5) if d.axis == "x" else (0.5, 0.5 * d.width + 0.45)
            zone = np.zeros(fm.free.shape, np.uint8)
            fill_convex(
                zone, np.asarray(_rect(d.x - a, d.y - b, d.x + a, d.y + b)), np.asarray(fm.origin), fm.res
            )
            rooms = np.zeros(fm.free.shape, np.uint8)
            for k in d.rooms:
                r = spec.rooms[k]
                fill_convex(rooms, np.asarray(_rect(r.x0, r.y0, r.x1, r.y1)), np.asarray(fm.origin), fm.res)
            clear |= zone & rooms
        cover = np.sum([m.astype(np.int32) for m in items.values()], axis=0) if items else np.zeros(1)
        assert cover.max() <= 1, f"{spec.name}: furniture items overlap"
        any_item = cover > 0
        assert not (any_item & walls.astype(bool)).any(), f"{spec.name}: furniture inside a wall"
        assert not (any_item & clear.astype(bool)).any(), f"{spec.name}: furniture blocks a doorway"
        assert not (any_item & ~fm.floor).any(), f"{spec.name}: furniture off the floor"


def test_max_geoms_is_a_hard_capacity():
    cfg = GenConfig(min_rooms=8, max_rooms=8, max_geoms=70)
    for i in range(3):
        spec = sample_spec(scene_seed("train", 100 + i), "train", cfg)
        assert spec.num_geoms <= 70
        assert any(class_of(p.name) not in ("floor", "wall", "ceiling", "door") for p in spec.primitives)
    with pytest.raises(ValueError, match="max_geoms=12"):
        sample_spec(scene_seed("train", 0), "train", GenConfig(min_rooms=8, max_rooms=8, max_geoms=12))


def test_room_and_area_ranges_are_configurable():
    cfg = GenConfig(min_rooms=2, max_rooms=3, min_area=30.0, max_area=40.0)
    for i in range(6):
        spec = sample_spec(scene_seed("val", i), "val", cfg)
        assert 2 <= len(spec.rooms) <= 3
        assert 30.0 - 1e-6 <= spec.floor_area <= 40.0 + 1e-6


def test_bad_config_names_the_field():
    with pytest.raises(ValueError, match="GenConfig.min_rooms"):
        GenConfig(min_rooms=5, max_rooms=2)
    with pytest.raises(ValueError, match="GenConfig.max_fill"):
        replace(GenConfig(), max_fill=1.5)


def test_scene_variety_and_speed():
    import time

    t0 = time.perf_counter()
    specs = [sample_spec(scene_seed("train", i), "train") for i in range(10)]
    per_scene = (time.perf_counter() - t0) / len(specs)
    assert per_scene < 0.5
    floors = set()
    for s in specs:
        mats, texs = {m.name: m for m in s.materials}, {t.name: t for t in s.textures}
        for p in s.primitives:
            if class_of(p.name) == "floor":
                tex = texs[mats[p.material].texture]
                floors.add((tex.kind, tex.rgb1))
    assert len(floors) >= 10  # floor looks are drawn per scene
    assert {k for k, _ in floors} >= {"wood", "tiles"}
    kinds = {t.kind for s in specs for t in s.textures}
    assert {"wood", "tiles", "carpet", "stripes", "checker", "flat", "gradient"} <= kinds
    classes = {class_of(p.name) for s in specs for p in s.primitives}
    assert classes >= {
        "floor",
        "wall",
        "ceiling",
        "door",
        "bed",
        "table",
        "chair",
        "sofa",
        "shelf",
        "cabinet",
    }
    assert classes >= {"plant", "rug", "lamp", "clutter"}
    for s in specs:
        assert all(
            p.name.split("_")[0] in CLASS_COLOURS or class_of(p.name) in ("floor", "wall", "ceiling", "door")
            for p in s.primitives
        )


# ---------------------------------------------------------------- preview and CLI


def test_preview_draws_rooms_walls_and_furniture():
    spec = sample_spec(scene_seed("train", 0), "train")
    img = draw_preview(spec)
    assert img.ndim == 3 and img.dtype == np.uint8 and min(img.shape[:2]) > 200
    colours = {tuple(c) for c in img.reshape(-1, 3)[::7].tolist()}
    present = {class_of(p.name) for p in spec.primitives}
    for cls in ("bed", "sofa", "table"):
        if cls in present:
            assert CLASS_COLOURS[cls] in colours, cls
    assert (45, 45, 45) in colours  # walls


def test_generate_cli_writes_xml_and_png(tmp_path):
    out = tmp_path / "gen"
    cmd = [
        sys.executable,
        "-m",
        "scenes.generate",
        "--split",
        "val",
        "--count",
        "2",
        "--out",
        str(out),
        "--max-rooms",
        "3",
        "--max-geoms",
        "80",
    ]
    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    for name in ("val_00000", "val_00001"):
        assert (out / f"{name}.xml").is_file() and (out / f"{name}.png").is_file()
        assert cv2.imread(str(out / f"{name}.png")) is not None
        assert validate_scene(out / f"{name}.xml").num_geoms <= 80
    bad = subprocess.run(
        [
            sys.executable,
            "-m",
            "scenes.generate",
            "--split",
            "val",
            "--count",
            "1",
            "--out",
            str(out),
            "--min-rooms",
            "4",
            "--max-rooms",
            "2",
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 2 and "GenConfig.min_rooms" in bad.stderr
