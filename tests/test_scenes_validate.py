"""scenes.validate: examples pass; each broken input raises a SceneError naming the problem and the fix."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import mujoco
import numpy as np
import pytest

from scenes.validate import SceneError, free_space_map, largest_free_component, validate_scene

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "scenes" / "examples"

HEAD = """<mujoco model="t"><asset><material name="m" rgba="0.5 0.5 0.5 1"/>
<hfield name="hf" nrow="2" ncol="2" size="1 1 0.1 0.1"/></asset><worldbody>"""
FLOOR = '<geom name="floor_0" type="box" pos="0 0 -0.025" size="2 2 0.025" material="m"/>'
TAIL = "</worldbody></mujoco>"


def _write(tmp_path: Path, body: str, name: str = "scene.xml", head: str = HEAD) -> Path:
    path = tmp_path / name
    path.write_text(head + body + TAIL)
    return path


def test_studio_example():
    s = validate_scene(EXAMPLES / "studio.xml")
    assert s.name == "studio" and s.num_rooms == 1
    assert s.floor_area_m2 == pytest.approx(20.0)
    assert s.class_counts["bed"] == 3 and s.class_counts["table"] == 5 and s.class_counts["chair"] == 6
    assert s.class_counts["plant"] == 2 and s.class_counts["rug"] == 1
    assert s.type_counts == {"box": 14, "cylinder": 9, "sphere": 1}
    # band footprints: bed 1.94x1.4 + headboard, nightstand 0.4x0.4, table top 1.2x0.8, chair 0.45x0.45,
    # plant disc r 0.3, walls' inner halves; the rug (1 cm) is free
    assert 13.5 < s.free_area_m2 < 15.5
    assert s.bbox_min == pytest.approx((-2.55, -2.05, -0.05)) and s.bbox_max == pytest.approx(
        (2.55, 2.05, 2.55)
    )


def test_two_rooms_example_connected_through_doorway():
    s = validate_scene(EXAMPLES / "two_rooms.xml")
    assert s.num_rooms == 2 and s.floor_area_m2 == pytest.approx(26.0)
    assert s.class_counts["door"] == 1 and s.class_counts["sofa"] == 4 and s.class_counts["shelf"] == 7
    model = mujoco.MjModel.from_xml_path(str(EXAMPLES / "two_rooms.xml"))
    fm = free_space_map(model)
    main = largest_free_component(fm.free)
    assert main[fm.cell(-1.0, 0.0)] and main[fm.cell(2.0, 0.0)]  # one region spans both rooms
    assert main[fm.cell(0.5, 0.0)]  # the doorway under the lintel is free
    assert not fm.free[fm.cell(0.5, -1.0)]  # the wall beside it is not
    assert fm.free[fm.cell(-0.6, -1.4)]  # the 16 cm toy box is below the band


def test_free_map_known_answer(tmp_path):
    # 4 m x 4 m floor with one 1 m x 1 m box in the band: 16 - 1 = 15 m2 free, and a 5 cm low box stays free.
    body = FLOOR + (
        '<geom name="cabinet_0" type="box" pos="1 1 0.5" size="0.5 0.5 0.5" material="m"/>'
        '<geom name="clutter_0" type="box" pos="-1 -1 0.05" size="0.3 0.3 0.05" material="m"/>'
        '<geom name="lamp_0_shade" type="cylinder" pos="-1 1 1.8" size="0.2 0.1" material="m"/>'
    )
    s = validate_scene(_write(tmp_path, body))
    assert s.floor_area_m2 == pytest.approx(16.0)
    assert s.free_area_m2 == pytest.approx(15.0)
    assert s.largest_free_m2 == pytest.approx(15.0)


def test_rotated_box_footprint(tmp_path):
    # A 1 m x 1 m box turned 45 degrees still covers 1 m2 (up to rasterisation at 5 cm).
    body = FLOOR + (
        '<geom name="cabinet_0" type="box" pos="0 0 0.5" size="0.5 0.5 0.5" '
        'quat="0.9238795 0 0 0.3826834" material="m"/>'
    )
    s = validate_scene(_write(tmp_path, body))
    assert s.free_area_m2 == pytest.approx(15.0, abs=0.05)


def test_plane_floor_bounded_by_walls(tmp_path):
    body = (
        '<geom name="floor" type="plane" size="0 0 1" material="m"/>'
        '<geom name="wall_0" type="box" pos="0 -2 1.25" size="2.05 0.05 1.25" material="m"/>'
        '<geom name="wall_1" type="box" pos="0 2 1.25" size="2.05 0.05 1.25" material="m"/>'
        '<geom name="wall_2" type="box" pos="-2 0 1.25" size="0.05 1.95 1.25" material="m"/>'
        '<geom name="wall_3" type="box" pos="2 0 1.25" size="0.05 1.95 1.25" material="m"/>'
    )
    s = validate_scene(_write(tmp_path, body))
    assert s.num_rooms == 1 and s.floor_area_m2 == pytest.approx(4.1 * 4.1)
    assert s.free_area_m2 == pytest.approx(3.9 * 3.9)


BAD = {
    "malformed": ("<geom name='floor_0' type=box>", ["scene.xml", "MuJoCo could not load"]),
    "tilted_capsule": (
        FLOOR + '<geom name="lamp_0_pole" type="capsule" pos="0 0 0.5" size="0.05 0.5" euler="90 0 0" material="m"/>',
        ["scene.xml", "'lamp_0_pole'", "capsule", "tilted 90.0 deg", "Supported: box", "upright cylinder or capsule"],
    ),
    "hfield": (
        FLOOR + '<geom name="terrain" type="hfield" hfield="hf" material="m"/>',
        ["'terrain'", "'hfield'", "plane at z = 0 or floor boxes"],
    ),
    "body_with_joint": (
        FLOOR + '<body name="jetbot" pos="0 0 0.1"><freejoint/>'
        '<geom type="box" size="0.1 0.1 0.05" material="m"/></body>',
        ["'jetbot'", "joint", "bodies may group furniture", "inserts the Jetbot"],
    ),
    "no_floor": (
        '<geom name="wall_0" type="box" pos="0 0 1" size="1 0.05 1" material="m"/>',
        ["no floor geoms", "plane at z = 0", "top at z = 0", "any names"],
    ),
    "no_free_floor": (
        FLOOR + '<geom name="table_0_top" type="box" pos="0 0 0.7" size="2 2 0.02" material="m"/>',
        ["no connected free floor", "0.2", "1.5", "move or shrink"],
    ),
    "floor_not_at_zero": (
        '<geom name="floor_0" type="box" pos="0 0 0.3" size="2 2 0.025" material="m"/>',
        ["'floor_0'", "z = 0"],
    ),
    "plane_not_enclosed": (
        '<geom name="ground" type="plane" size="5 5 1" material="m"/>'
        '<geom name="b0" type="box" pos="0 -2 1.25" size="2.05 0.05 1.25" material="m"/>',
        ["no enclosed free floor", "not enclosed", "close the walls"],
    ),
    "vertical_plane": (
        FLOOR + '<geom name="ground" type="plane" size="5 5 1" euler="90 0 0" material="m"/>',
        ["'ground'", "not a horizontal floor at z = 0", "use boxes for walls"],
    ),
    "two_planes": (
        '<geom name="p1" type="plane" size="0 0 1" material="m"/><geom name="p2" type="plane" size="0 0 1"/>',
        ["2 planes", "'p1'", "'p2'", "at most one"],
    ),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_scene_raises_scene_error(case, tmp_path):
    body, phrases = BAD[case]
    with pytest.raises(SceneError) as info:
        validate_scene(_write(tmp_path, body))
    msg = str(info.value)
    assert isinstance(info.value, ValueError)
    assert str(tmp_path / "scene.xml") in msg
    for phrase in phrases:
        assert phrase in msg, (case, msg)


def test_missing_file_and_missing_texture(tmp_path):
    with pytest.raises(SceneError, match="file not found"):
        validate_scene(tmp_path / "nope.xml")
    head = (
        '<mujoco model="t"><asset><texture name="t" type="2d" file="gone.png"/>'
        '<material name="m" texture="t"/></asset><worldbody>'
    )
    with pytest.raises(SceneError, match="gone.png"):
        validate_scene(_write(tmp_path, FLOOR, head=head))


def test_validate_cli(tmp_path):
    ok = subprocess.run(
        [sys.executable, "-m", "scenes.validate", str(EXAMPLES / "studio.xml")],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert ok.returncode == 0, ok.stderr
    for field in (
        "scene 'studio'",
        "bounding box",
        "floor area     20.00 m2 in 1 room(s)",
        "free floor",
        "by class",
        "by type",
    ):
        assert field in ok.stdout
    bad = _write(tmp_path, FLOOR + '<geom name="x_0" type="capsule" size="0.1 0.2" euler="0 90 0"/>', "bad.xml")
    res = subprocess.run(
        [sys.executable, "-m", "scenes.validate", str(bad)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 1 and "bad.xml" in res.stderr and "capsule" in res.stderr


def test_example_free_maps_match_preview_like_raster():
    # Sanity of the raster orientation: row index grows with y (docs/CONVENTIONS.md).
    model = mujoco.MjModel.from_xml_path(str(EXAMPLES / "studio.xml"))
    fm = free_space_map(model)
    i, j = fm.cell(-1.4, 0.8)  # bed centre (north-west)
    assert fm.occupied[i, j] and not fm.occupied[fm.cell(-1.4, -0.8)]
    assert i > fm.free.shape[0] // 2 and j < fm.free.shape[1] // 2
    assert np.isclose(fm.origin[0] + (j + 0.5) * fm.res, -1.4, atol=fm.res)
    assert cv2.countNonZero(fm.floor.astype(np.uint8)) == 8000  # 20 m2 / 0.05^2
