"""Bad scene files give errors that name the file, the element and the fix."""

import pytest

from tvenet_jax.sim.physics import PhysicsConfig, slot_params
from tvenet_jax.sim.scene_loader import SceneError, load_scene
from tvenet_jax.sim.spawn import spawn_points

ROOM = """<mujoco model="t"><asset><material name="m" rgba="0.5 0.5 0.5 1"/></asset><worldbody>
<geom name="floor_0" type="box" pos="0 0 -0.05" size="2 2 0.05" material="m" contype="0" conaffinity="0"/>
<geom name="wall_0" type="box" pos="2.05 0 1.25" size="0.05 2 1.25" material="m"/>
<geom name="wall_1" type="box" pos="-2.05 0 1.25" size="0.05 2 1.25" material="m"/>
<geom name="wall_2" type="box" pos="0 2.05 1.25" size="2 0.05 1.25" material="m"/>
<geom name="wall_3" type="box" pos="0 -2.05 1.25" size="2 0.05 1.25" material="m"/>
{extra}</worldbody></mujoco>"""


def _write(tmp_path, text, name="s.xml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_good_room_loads(tmp_path):
    s = load_scene(_write(tmp_path, ROOM.format(extra="")))
    assert s.num_geoms == 5 and s.bounds == pytest.approx((-2, -2, 2, 2))


def test_malformed_xml_names_file(tmp_path):
    p = _write(tmp_path, "<mujoco><worldbody><geom type='box'</worldbody>", "broken.xml")
    with pytest.raises(SceneError, match="broken.xml"):
        load_scene(p)


def test_missing_file():
    with pytest.raises(SceneError, match="no such scene file"):
        load_scene("/nonexistent/scene.xml")


def test_unsupported_geom_type(tmp_path):
    hf = '<asset><hfield name="hf" nrow="2" ncol="2" size="1 1 0.1 0.1"/></asset><worldbody>'
    hfield = ROOM.replace("<worldbody>", hf)
    p = _write(tmp_path, hfield.format(extra='<geom name="terrain" type="hfield" hfield="hf" material="m"/>'))
    with pytest.raises(SceneError, match="'terrain'.*'hfield'.*plane at z = 0.*scenes support"):
        load_scene(p)
    tilted = '<geom name="pipe" type="cylinder" size="0.05 0.5" pos="0 0 0.3" euler="0 60 0" material="m"/>'
    with pytest.raises(SceneError, match="'pipe' \\(cylinder\\) is tilted 60.0 deg.*only turn about the vertical"):
        load_scene(_write(tmp_path, ROOM.format(extra=tilted)))


def test_robot_or_bodies_in_scene(tmp_path):
    p = _write(
        tmp_path, ROOM.format(extra='<body name="robot"><joint type="free"/><geom size="0.1" material="m"/></body>')
    )
    with pytest.raises(SceneError, match="inserts the Jetbot"):
        load_scene(p)


def test_no_floor(tmp_path):
    # names are optional, so a slab named anything is a floor when its top is at z = 0; raised, it is not
    raised = 'name="slab" type="box" pos="0 0 0.3"'
    text = ROOM.format(extra="").replace('name="floor_0" type="box" pos="0 0 -0.05"', raised)
    with pytest.raises(SceneError, match="floor"):
        load_scene(_write(tmp_path, text))


def test_no_free_space(tmp_path):
    p = _write(
        tmp_path,
        ROOM.format(extra='<geom name="cabinet_0" type="box" pos="0 0 0.5" size="1.95 1.95 0.5" material="m"/>'),
    )
    with pytest.raises(SceneError, match="no free floor"):
        spawn_points(load_scene(p), 0.09, 16)


def test_over_capacity(tmp_path):
    extra = "".join(
        f'<geom name="clutter_{i}" type="box" pos="{-1.5 + 0.3 * i} 1 0.1" size="0.05 0.05 0.1" material="m"/>'
        for i in range(10)
    )
    p = _write(tmp_path, ROOM.format(extra=extra))
    with pytest.raises(SceneError, match="max_geoms"):
        load_scene(p, capacity=8)
    scene = load_scene(p, capacity=32)
    with pytest.raises(SceneError, match="box_slots"):
        slot_params(scene.geoms, PhysicsConfig(box_slots=8), scene.path)
