"""OccAnt's environment layout (agents.layout) against the scene's geometry (agents.base.gt_labels)."""

from types import SimpleNamespace

import jax
import numpy as np
import pytest
import scipy.ndimage as nd

from train.evaluate import env_config
from tvenet_jax.agents.base import MapConfig, gt_labels
from tvenet_jax.agents.layout import HEADINGS, layout_labels, viewpoints
from tvenet_jax.maps.ground_truth import FREE, OCCUPIED, UNKNOWN
from tvenet_jax.maps.metrics import map_metrics
from tvenet_jax.sim.batch import make_params
from tvenet_jax.sim.env import JetbotEnv
from tvenet_jax.sim.scene_loader import load_scene

MAP = MapConfig(map_size=160, ego_size=64)


def test_viewpoints_take_the_spawn_point_nearest_each_metre_cell_centre():
    xy = np.array([[0.2, 0.2], [0.45, 0.55], [1.5, 0.1], [1.9, 0.9], [0.9, 0.9], [9.0, 9.0]], np.float32)
    params = SimpleNamespace(spawn_xy=xy, spawn_count=np.int32(5))  # the last row is padding
    poses = viewpoints(params)
    assert poses.shape == (2 * HEADINGS, 3)  # cells (0, 0) and (1, 0)
    np.testing.assert_allclose(poses[::HEADINGS, :2], [[0.45, 0.55], [1.5, 0.1]])
    np.testing.assert_allclose(poses[:HEADINGS, 2], -np.pi + 2 * np.pi * np.arange(HEADINGS) / HEADINGS, atol=1e-6)
    with pytest.raises(ValueError, match="no spawn points"):
        viewpoints(SimpleNamespace(spawn_xy=xy, spawn_count=np.int32(0)))


# A 3 x 3 m room inside 0.3 m walls, a 0.6 m crate taller than the camera in the middle: the walls' outer 0.2 m
# and the crate's inside are geometry no camera on the floor can see.
THICK_ROOM = """<mujoco><worldbody><light pos="0 0 2.4" dir="0 0 -1"/>
  <geom type="plane" size="3 3 0.1" rgba=".6 .5 .4 1"/>
  <geom name="a" type="box" pos="0 1.65 1.25" size="1.8 0.15 1.25" rgba=".8 .8 .8 1"/>
  <geom name="b" type="box" pos="0 -1.65 1.25" size="1.8 0.15 1.25" rgba=".8 .8 .8 1"/>
  <geom name="c" type="box" pos="1.65 0 1.25" size="0.15 1.5 1.25" rgba=".8 .8 .8 1"/>
  <geom name="d" type="box" pos="-1.65 0 1.25" size="0.15 1.5 1.25" rgba=".8 .8 .8 1"/>
  <geom name="crate" type="box" pos="0.6 0.6 0.5" size="0.3 0.3 0.5" rgba=".4 .3 .2 1"/>
</worldbody></mujoco>"""


def _labels(path):
    cfg = env_config([load_scene(path, capacity=96)], 64, 96)
    scene = load_scene(path, capacity=cfg.max_geoms, robot=cfg.robot)
    params = make_params(scene, cfg, seed=0)
    (layout,) = layout_labels(JetbotEnv(cfg), MAP, [params])
    return layout, np.asarray(jax.jit(gt_labels, static_argnums=0)(MAP, params))


@pytest.fixture(scope="module")
def labels(tmp_path_factory):
    path = tmp_path_factory.mktemp("layout") / "thick_room.xml"
    path.write_text(THICK_ROOM)
    return _labels(path)


def test_layout_knows_the_floor_and_the_visible_surfaces_but_not_wall_interiors(labels):
    layout, geo = labels
    assert layout.dtype == np.uint8 and set(np.unique(layout)) <= {UNKNOWN, FREE, OCCUPIED}
    g_free, g_occ = geo == FREE, geo == OCCUPIED
    # free where the geometry is free, and nearly all of that floor seen from the view points
    assert np.mean(g_free[layout == FREE]) >= 0.99
    assert np.mean(layout[g_free] != UNKNOWN) >= 0.95
    # occupied: the visible surfaces, grown by the depth target's 3x3 dilation and closing (up to 3 cells onto
    # the floor in corners)
    near_obstacle = nd.binary_dilation(g_occ, iterations=3)
    assert np.all(near_obstacle[layout == OCCUPIED])
    surface = g_occ & nd.binary_dilation(g_free, iterations=1)  # obstacle cells that touch the floor
    assert np.mean(layout[surface] == OCCUPIED) >= 0.9
    # what no camera on the floor sees: obstacle cells more than 4 cells (20 cm) behind the free space
    hidden = g_occ & ~nd.binary_dilation(g_free, iterations=4)
    assert hidden.sum() > 500 and np.mean(layout[hidden] == UNKNOWN) >= 0.99


def test_a_perfect_map_scores_one_on_the_layout_but_not_on_the_full_footprints(labels):
    layout, geo = labels
    perfect = np.stack([layout == OCCUPIED, layout != UNKNOWN], -1).astype(np.float32)  # (occupied, explored)
    on_layout = map_metrics(perfect, layout, MAP.res)
    assert float(on_layout.iou_mean) == pytest.approx(1.0)
    on_geometry = map_metrics(perfect, geo, MAP.res)
    assert float(on_geometry.iou_occ) < 0.8  # the wall interiors it cannot see count as misses there
