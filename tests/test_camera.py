"""Calibrated cameras (core/camera.py): OpenCV's models against OpenCV, calibration files, the ray table in both
renderers (depth of OpenCV's ray on generated apartments) and in the ground-truth ego map."""

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from tvenet_jax.core.camera import (  # noqa: E402
    CameraError,
    CameraModel,
    calibration_from_dict,
    center_square,
    load_calibration,
    network_camera,
    sim_ray_table,
)

SHIPPED = Path(__file__).parents[1] / "tvenet_jax" / "deploy" / "calibrations" / "jetbot_imx219_160.yaml"
FISHEYE = load_calibration(SHIPPED)  # 1280 x 720, ~127 deg horizontal
PINHOLE5 = CameraModel("pinhole", (640, 480), 420.0, 421.0, 318.2, 243.7, (-0.28, 0.09, 0.0011, -0.0007, -0.012))
RATIONAL = CameraModel(  # all 8 coefficients (k1, k2, p1, p2, k3, k4, k5, k6)
    "pinhole", (640, 480), 420.0, 421.0, 318.2, 243.7, (0.9, 0.3, 0.0011, -0.0007, 0.01, 1.2, 0.5, 0.05)
)
CRIT = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)  # OpenCV's default stops after 5 iterations


def opencv_normalized(cam: CameraModel, pts: np.ndarray) -> np.ndarray:
    """(x, y) = (X/Z, Y/Z) of pixel coordinates by OpenCV (the reference)."""
    src = np.ascontiguousarray(pts, np.float64)[:, None]
    if cam.model == "fisheye":
        return cv2.fisheye.undistortPoints(src, cam.matrix(), cam.coeffs(), criteria=CRIT)[:, 0]
    return cv2.undistortPoints(src, cam.matrix(), cam.coeffs(), criteria=CRIT)[:, 0]


def opencv_project(cam: CameraModel, xyz: np.ndarray) -> np.ndarray:
    z = np.zeros(3)
    if cam.model == "fisheye":
        return cv2.fisheye.projectPoints(xyz[:, None], z, z, cam.matrix(), cam.coeffs())[0][:, 0]
    return cv2.projectPoints(xyz, z, z, cam.matrix(), cam.coeffs())[0][:, 0]


def opencv_body_rays(cam: CameraModel) -> np.ndarray:
    """float32[H, W, 3] body-frame rays (forward, left, up) = (1, -x, -y) of every pixel centre, by OpenCV."""
    xy = opencv_normalized(cam, cam.pixel_centres().reshape(-1, 2))
    rays = np.stack([np.ones(len(xy)), -xy[:, 0], -xy[:, 1]], axis=-1)
    return rays.reshape(cam.height, cam.width, 3).astype(np.float32)


# ------------------------------------------------------------------------------------------ the models


@pytest.mark.parametrize("cam", [PINHOLE5, RATIONAL, FISHEYE], ids=["pinhole5", "rational8", "fisheye"])
def test_undistortion_matches_opencv(cam):
    pts = cam.pixel_centres().reshape(-1, 2)[::5]
    mine = cam.normalized(pts)
    np.testing.assert_allclose(mine, opencv_normalized(cam, pts), rtol=0, atol=1e-9)
    xyz = np.concatenate([mine, np.ones((len(mine), 1))], axis=1)
    np.testing.assert_allclose(opencv_project(cam, xyz), pts, rtol=0, atol=1e-6)  # OpenCV's forward model
    np.testing.assert_allclose(cam.project(xyz * 2.5), pts, rtol=0, atol=1e-6)  # ours, any depth


def test_ray_tables_and_the_ideal_pinhole():
    from tvenet_jax.render.raycast import camera_rays

    r = FISHEYE.scaled(160, 90).ray_table()
    np.testing.assert_allclose(np.linalg.norm(r, axis=-1), 1.0, atol=1e-12)
    b = FISHEYE.scaled(160, 90).body_ray_table()
    np.testing.assert_allclose(b, np.stack([r[..., 2], -r[..., 0], -r[..., 1]], -1), atol=1e-7)
    assert b.dtype == np.float32 and b.shape == (90, 160, 3)
    # The explicit ideal pinhole casts the renderer's own hfov rays.
    s, hfov = 33, math.radians(90.0)
    ideal = CameraModel.ideal_pinhole(s, hfov).body_ray_table()
    ref = np.asarray(camera_rays(s, np.float32(hfov))).reshape(s, s, 3)
    np.testing.assert_allclose(ideal / ideal[..., :1], ref, atol=1e-6)
    assert sim_ray_table(CameraModel(), 64) is None  # the default: nothing changes
    fov = FISHEYE.fov_deg()
    assert 120 < fov["horizontal"] < 135 and 60 < fov["vertical"] < 75, fov


def test_scaling_cropping_and_the_runtime_crop():
    cam = FISHEYE
    p = np.array([[0.3, -0.2, 1.0], [-1.0, 0.4, 0.8]])
    uv = cam.project(p)
    sc = cam.scaled(224, 224)
    np.testing.assert_allclose(sc.project(p), (uv + 0.5) * [224 / 1280, 224 / 720] - 0.5, atol=1e-9)
    top, left, side = center_square(720, 1280)
    assert (top, left, side) == (0, 280, 720)
    np.testing.assert_allclose(cam.cropped(top, left, side, side).project(p), uv - [left, top], atol=1e-9)
    net = network_camera(cam, 90)  # crop 720 x 720 at column 280, then 720 -> 90
    np.testing.assert_allclose(net.project(p), (uv - [left, top] + 0.5) / 8.0 - 0.5, atol=1e-9)
    # The runtime crops frames with the same rule.
    rt = pytest.importorskip("tvenet_jax.deploy.runtime", exc_type=ImportError)
    img = np.arange(7 * 12 * 3, dtype=np.uint8).reshape(7, 12, 3)
    t, lft, s = center_square(7, 12)
    np.testing.assert_array_equal(rt.to_square(img), img[t : t + s, lft : lft + s])


def test_pixels_without_a_ray_are_an_error():
    # A quarter-size 640 x 480 calibration (the same normalised image, so the same verdicts, 16x fewer pixels).
    folds = CameraModel(
        "pinhole", (160, 120), 105.0, 105.25, 79.55, 60.925, (-0.32, 0.14, 0.0012, -0.0008, -0.03, 0.05, 0.01, 0.002)
    )
    with pytest.raises(CameraError, match="no ray"):
        folds.ray_table()  # r_d(r) peaks below the corners' radius: no inverse there
    folds.cropped(35, 55, 50, 50).ray_table()  # the centre is fine
    wide = CameraModel("fisheye", (100, 100), 15.0, 15.0, 49.5, 49.5, (0.0, 0.0, 0.0, 0.0))
    with pytest.raises(CameraError, match="89"):
        wide.ray_table()  # corners are > 90 deg off the axis: no planar depth
    with pytest.raises(CameraError):
        CameraModel("fisheye", (10, 10), 5.0, 5.0, 4.5, 4.5, (0.1,))
    with pytest.raises(CameraError):
        CameraModel("kannala", (10, 10), 5.0, 5.0, 4.5, 4.5)
    with pytest.raises(CameraError, match="12/14"):
        CameraModel("pinhole", (10, 10), 5.0, 5.0, 4.5, 4.5, (0.0,) * 8 + (0.1, 0, 0, 0))
    with pytest.raises(CameraError, match="intrinsics"):
        CameraModel().scaled(10, 10)


# ------------------------------------------------------------------------------------------ calibration files


def _same(a: CameraModel, b: CameraModel):
    assert (a.model, a.size) == (b.model, b.size)
    np.testing.assert_allclose([a.fx, a.fy, a.cx, a.cy], [b.fx, b.fy, b.cx, b.cy], rtol=1e-12)
    np.testing.assert_allclose(a.coeffs(), b.coeffs(), rtol=1e-12)


@pytest.mark.parametrize("ext", ["yaml", "json"])
def test_opencv_filestorage_files(tmp_path, ext):
    for cam, extra in ((RATIONAL, {}), (FISHEYE, {"fisheye_model": 1})):  # tutorial's calibration app flag
        path = str(tmp_path / f"{cam.model}.{ext}")
        fs = cv2.FileStorage(path, cv2.FILE_STORAGE_WRITE)
        fs.write("image_width", cam.width)
        fs.write("image_height", cam.height)
        fs.write("camera_matrix", cam.matrix())
        fs.write("distortion_coefficients", cam.coeffs().reshape(-1, 1))
        for k, v in extra.items():
            fs.write(k, v)
        fs.release()
        _same(load_calibration(path), cam)
    # interactive-calibration style keys
    path = str(tmp_path / f"interactive.{ext}")
    fs = cv2.FileStorage(path, cv2.FILE_STORAGE_WRITE)
    fs.write("cameraResolution", np.array([640, 480]))
    fs.write("cameraMatrix", PINHOLE5.matrix())
    fs.write("dist_coeffs", PINHOLE5.coeffs()[:5].reshape(1, -1))
    fs.release()
    _same(load_calibration(path), PINHOLE5)


def test_ros_kalibr_and_own_formats(tmp_path):
    _same(
        FISHEYE, CameraModel("fisheye", (1280, 720), 603.24, 606.65, 631.04, 394.51, (-0.0621, 0.1168, -0.2008, 0.1014))
    )
    assert FISHEYE.name == "jetbot_imx219_160"
    ros = (
        "image_width: 640\nimage_height: 480\ncamera_name: usb\ncamera_matrix:\n  rows: 3\n  cols: 3\n"
        "  data: [420.0, 0, 318.2, 0, 421.0, 243.7, 0, 0, 1]\ndistortion_model: plumb_bob\n"
        "distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [-0.28, 0.09, 0.0011, -0.0007, -0.012]\n"
    )
    (tmp_path / "ros.yaml").write_text(ros)
    _same(load_calibration(tmp_path / "ros.yaml"), PINHOLE5)
    msg = {
        "width": 640,
        "height": 480,
        "distortion_model": "rational_polynomial",
        "d": list(RATIONAL.dist),
        "k": RATIONAL.matrix().reshape(-1).tolist(),
    }  # a CameraInfo message dump
    _same(calibration_from_dict(msg), RATIONAL)
    kalibr = (
        "cam0:\n  camera_model: pinhole\n  distortion_model: equidistant\n"
        "  distortion_coeffs: [-0.0621, 0.1168, -0.2008, 0.1014]\n"
        "  intrinsics: [603.24, 606.65, 631.04, 394.51]\n  resolution: [1280, 720]\n  rostopic: /csi\n"
    )
    (tmp_path / "camchain.yaml").write_text(kalibr)
    _same(load_calibration(tmp_path / "camchain.yaml"), FISHEYE)
    (tmp_path / "own.json").write_text(json.dumps(RATIONAL.to_dict()))
    assert load_calibration(tmp_path / "own.json") == RATIONAL
    bad = {"nothing.yaml": "a: 1\n", "model.yaml": ros.replace("plumb_bob", "mei"), "broken.json": "{"}
    for name, text in bad.items():
        (tmp_path / name).write_text(text)
        with pytest.raises(CameraError):
            load_calibration(tmp_path / name)
    with pytest.raises(CameraError, match="not found"):
        load_calibration(tmp_path / "missing.yaml")


def test_camera_in_the_config_round_trip():
    from tvenet_jax.sim.env import EnvConfig
    from tvenet_jax.training.config import TrainConfig, check_values, from_dict, to_dict

    cam = FISHEYE.scaled(224, 224)
    cfg = TrainConfig()
    cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, camera=cam))
    check_values(cfg)
    back = from_dict(TrainConfig, json.loads(json.dumps(to_dict(cfg))))
    assert back.env.camera == cam and hash(back.env) == hash(cfg.env)
    assert EnvConfig().camera.is_ideal


# ------------------------------------------------------------------------------------------ rendering

S = 48
CAP = 160


def _net_cams():
    return {
        "rational8": network_camera(RATIONAL, S),  # 480 x 480 centre crop of a 640 x 480 camera
        "fisheye": network_camera(FISHEYE.scaled(224, 224), S),  # the CSI pipeline's squeezed frames
    }


@pytest.fixture(scope="module")
def apartments(generated_apartments):
    return generated_apartments(2, CAP)


def _views(scene, n, seed):
    from tvenet_jax.sim.spawn import spawn_points

    rng = np.random.default_rng(seed)
    xy, count = spawn_points(scene, 0.1, 4 * n, seed)
    xy = xy[rng.integers(0, max(int(count), 1), n)]
    return xy.astype(np.float32), rng.uniform(-np.pi, np.pi, n).astype(np.float32)


@pytest.mark.parametrize("name", ["rational8", "fisheye"])
def test_render_depth_is_the_depth_of_opencvs_ray(apartments, name):
    """Fast renderer with our ray table vs the reference renderer casting OpenCV's rays (cv2.undistortPoints /
    cv2.fisheye.undistortPoints): planar depth within 1 mm; and on the floor (top at z = 0) the depth is the
    analytic cam_height / (down slope of OpenCV's ray)."""
    import jax
    import jax.numpy as jnp

    from tvenet_jax.constants import CLASS_ID
    from tvenet_jax.render.fast import render_fast
    from tvenet_jax.render.raycast import render, yaw_camera_rot

    cam = _net_cams()[name]
    table = jnp.asarray(cam.body_ray_table())
    cv_rays = opencv_body_rays(cam)
    cam_h = 0.21
    errs, floor_errs = [], []
    for i, scene in enumerate(apartments):
        g = jax.tree_util.tree_map(jnp.asarray, scene.geoms)
        lights = jax.tree_util.tree_map(jnp.asarray, scene.lights)
        xy, yaw = _views(scene, 3, seed=i)
        pos = np.concatenate([xy, np.full((len(xy), 1), cam_h, np.float32)], axis=1)
        hfov = jnp.float32(1.5)  # unused with a ray table

        def one(fn, p, y, r, g=g, lights=lights, hfov=hfov):
            return fn(g, lights, p, yaw_camera_rot(y), hfov, size=S, far=10.0, chunk=16, rays=r)

        fast = jax.jit(jax.vmap(lambda p, y: one(render_fast, p, y, table)))(pos, yaw)
        ref = jax.jit(jax.vmap(lambda p, y: one(render, p, y, jnp.asarray(cv_rays))))(pos, yaw)
        d_fast, d_ref = np.asarray(fast.depth), np.asarray(ref.depth)
        errs.append(np.abs(d_fast - d_ref))
        assert (np.asarray(fast.seg) == np.asarray(ref.seg)).mean() >= 0.999
        rgb = np.abs(np.asarray(fast.rgb, np.int32) - np.asarray(ref.rgb, np.int32)).max(-1)
        assert (rgb <= 2).mean() >= 0.99
        floor = np.asarray(fast.seg) == CLASS_ID["floor"]
        down = -cv_rays[..., 2] / cv_rays[..., 0]
        analytic = np.where(down > 0, cam_h / np.maximum(down, 1e-9), np.inf)[None]
        floor_errs.append(np.abs(d_fast - analytic)[floor & (analytic < 9.0)])
    err, ferr = np.concatenate([e.ravel() for e in errs]), np.concatenate(floor_errs)
    print(
        f"{name}: depth vs OpenCV rays max {err.max() * 1e3:.4f} mm, within 1 mm {np.mean(err <= 1e-3):.5f}; "
        f"floor vs analytic max {ferr.max() * 1e3:.4f} mm over {ferr.size} px"
    )
    assert np.mean(err <= 1e-3) >= 0.999 and np.median(err) < 1e-4
    assert ferr.size > 100 and np.max(ferr) <= 1e-3


def test_ray_table_culling_is_exact_and_its_key_bounds_every_entry(apartments):
    """A ray table's footprints are tested per scanned chunk and its slots ordered by a cheap per-slot bound
    (`fast._wedge_key`): the bound is below every ray's true entry (the exact per-pixel table's minimum), culls the
    slots outside the view, and small chunks give the single-pass picture."""
    import jax
    import jax.numpy as jnp

    from tvenet_jax.render import fast
    from tvenet_jax.render.raycast import yaw_camera_rot
    from tvenet_jax.sim.geoms import BOX, CYLINDER, type_ranges

    table = jnp.asarray(_net_cams()["fisheye"].body_ray_table())
    lat = table[..., 1] / table[..., 0]
    scene = apartments[1]
    g = jax.tree_util.tree_map(jnp.asarray, scene.geoms)
    lights = jax.tree_util.tree_map(jnp.asarray, scene.lights)
    n = type_ranges(g.capacity)[CYLINDER][1]
    xy, yaw = _views(scene, 4, seed=3)
    # and one view along the longest wall, 0.15 m off its face: inside its bounding circle, the wall seen end-on
    box = np.asarray(scene.geoms.type[:n]) == BOX
    sizes = np.where(box[:, None] & np.asarray(scene.geoms.valid[:n])[:, None], np.asarray(scene.geoms.size[:n]), 0)
    w = int(np.argmax(sizes[:, 0]))
    rot_w, pos_w = np.asarray(scene.geoms.rot[w]), np.asarray(scene.geoms.pos[w])
    xy = np.concatenate([xy, [pos_w[:2] + (sizes[w, 1] + 0.15) * rot_w[:2, 1]]])
    yaw = np.append(yaw, np.arctan2(rot_w[1, 0], rot_w[0, 0]))
    culled = 0
    for p, y in zip(xy, yaw, strict=True):
        o, rot = jnp.array([*p, 0.21]), yaw_camera_rot(jnp.float32(y))
        dh = rot[:2, 0] + lat[..., None] * rot[:2, 1]
        wedge = (rot[:2, 0], rot[:2, 1], jnp.min(lat), jnp.max(lat))
        with jax.default_matmul_precision("float32"):  # as render_fast traces (GPUs default to TF32)
            bound = np.asarray(fast._footprints(g, n, o, dh, wedge).key)
            exact = np.asarray(fast._footprints(g, n, o, dh).key)  # every pixel against every slot, tabled
        met = exact < 1e8
        assert np.all(bound[met] <= np.maximum(exact[met], 0.0) + 1e-5)
        culled += int(np.sum(bound >= 1e8))
        views = [fast.render_fast(g, lights, o, rot, jnp.float32(1.5), size=S, chunk=c, rays=table) for c in (4, n)]
        np.testing.assert_array_equal(np.asarray(views[0].seg), np.asarray(views[1].seg))
        np.testing.assert_allclose(np.asarray(views[0].depth), np.asarray(views[1].depth), atol=1e-6)
        np.testing.assert_array_equal(np.asarray(views[0].rgb), np.asarray(views[1].rgb))
    assert culled > 0  # some drawn slots lie outside the fisheye's ~130-degree wedge or behind it


def test_ideal_pinhole_as_a_table_renders_the_hfov_picture(apartments):
    import jax
    import jax.numpy as jnp

    from tvenet_jax.render import render_view
    from tvenet_jax.render.raycast import yaw_camera_rot

    scene = apartments[0]
    g = jax.tree_util.tree_map(jnp.asarray, scene.geoms)
    lights = jax.tree_util.tree_map(jnp.asarray, scene.lights)
    xy, yaw = _views(scene, 1, seed=5)
    pos, rot, hfov = jnp.array([*xy[0], 0.21]), yaw_camera_rot(jnp.float32(yaw[0])), math.radians(90.0)
    table = jnp.asarray(CameraModel.ideal_pinhole(S, hfov).body_ray_table())
    for method in ("fast", "reference"):
        a = render_view(g, lights, pos, rot, jnp.float32(hfov), size=S, method=method)
        b = render_view(g, lights, pos, rot, jnp.float32(hfov), size=S, method=method, rays=table)
        assert np.mean(np.abs(np.asarray(a.depth) - np.asarray(b.depth)) <= 1e-4) >= 0.999
        assert np.mean(np.asarray(a.seg) == np.asarray(b.seg)) >= 0.999


def test_gt_ego_map_from_a_fisheye_frame_matches_the_allocentric_gt(apartments):
    """The ego map back-projected through the fisheye rays agrees with the allocentric ground truth within the
    view as well as the ideal 90-degree pinhole's does (same poses, same cells)."""
    import jax
    import jax.numpy as jnp

    from tvenet_jax.maps.frames import EgoGeometry, MapGeometry, body_to_world, ego_cell_centers, world_to_cell_index
    from tvenet_jax.maps.ground_truth import FREE, OCCUPIED, allocentric_gt, ego_map_from_depth
    from tvenet_jax.render import render_view
    from tvenet_jax.render.raycast import yaw_camera_rot

    ego, cam_h, cam_f, size = EgoGeometry(64, 0.05), 0.21, 0.05, 64
    hfov = math.radians(90.0)
    cams = {"pinhole": None, "fisheye": network_camera(FISHEYE.scaled(224, 224), size).body_ray_table()}
    stats = {k: {"occ": [], "free": [], "cells": 0} for k in cams}
    for i, scene in enumerate(apartments):
        g = jax.tree_util.tree_map(jnp.asarray, scene.geoms)
        lights = jax.tree_util.tree_map(jnp.asarray, scene.lights)
        valid = np.asarray(scene.geoms.valid)
        centre = np.asarray(scene.geoms.pos)[valid, :2].mean(0)
        mapg = MapGeometry.centered(400, 0.05, tuple(centre))
        labels = np.asarray(jax.jit(allocentric_gt, static_argnums=1)(g, mapg))
        occ_gt = labels == OCCUPIED
        near_occ = occ_gt.copy()  # within one cell of an obstacle: ego and allocentric cells are not aligned
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                near_occ |= np.roll(occ_gt, (di, dj), axis=(0, 1))
        xy, yaw = _views(scene, 6, seed=10 + i)
        body = np.asarray(ego_cell_centers(ego))
        for k in range(len(xy)):
            pose = np.array([xy[k, 0], xy[k, 1], yaw[k]], np.float64)
            cpos = jnp.array([pose[0] + cam_f * np.cos(pose[2]), pose[1] + cam_f * np.sin(pose[2]), cam_h])
            ij = np.asarray(world_to_cell_index(body_to_world(pose, body.astype(np.float64)), mapg))
            lab = labels[ij[..., 0], ij[..., 1]]
            near = near_occ[ij[..., 0], ij[..., 1]]
            for name, rays in cams.items():
                r = None if rays is None else jnp.asarray(rays)
                out = render_view(
                    g,
                    lights,
                    cpos,
                    yaw_camera_rot(jnp.float32(pose[2])),
                    jnp.float32(hfov),
                    size=size,
                    outputs="depth_seg",
                    rays=r,
                )
                m = np.asarray(ego_map_from_depth(out.depth, hfov, cam_h, cam_f, ego, far=10.0 - 1e-3, rays=r))
                occ, free = m[..., 0] > 0.5, (m[..., 1] > 0.5) & ~(m[..., 0] > 0.5)
                stats[name]["occ"].append(near[occ])
                stats[name]["free"].append(lab[free] == FREE)
                stats[name]["cells"] += int((m[..., 1] > 0.5).sum())
    res = {}
    for name, st in stats.items():
        res[name] = (np.concatenate(st["occ"]).mean(), np.concatenate(st["free"]).mean(), st["cells"])
    print("ego vs allocentric GT (occupied within 1 cell of GT obstacles, free on GT free, explored cells):", res)
    for name in cams:
        assert res[name][0] >= 0.9 and res[name][1] >= 0.9, res
    assert res["fisheye"][0] >= res["pinhole"][0] - 0.03 and res["fisheye"][1] >= res["pinhole"][1] - 0.03, res
    assert res["fisheye"][2] > res["pinhole"][2]  # the wider view explores more cells


def test_env_renders_and_projects_through_the_calibration(small_env):
    import jax
    import jax.numpy as jnp

    from tvenet_jax.maps.ground_truth import ego_map_from_depth
    from tvenet_jax.render import render_view
    from tvenet_jax.sim.env import EnvConfig, JetbotEnv

    cfg = dataclasses.replace(small_env.cfg, camera=FISHEYE.scaled(224, 224))
    env = JetbotEnv(cfg)
    assert small_env.rays is None and env.rays.shape == (cfg.image_size, cfg.image_size, 3)
    from tvenet_jax.sim.scene_loader import load_scene

    scene = load_scene(Path(__file__).parent / "data" / "parity_room.xml", capacity=cfg.max_geoms, robot=cfg.robot)
    from tvenet_jax.sim.batch import make_params

    params = make_params(scene, cfg, seed=0)
    app = env.sample_appearance(params, jax.random.key(0))
    assert app.ray_table is not None and small_env.sample_appearance(params, jax.random.key(0)).ray_table is None
    state = jax.jit(env.reset_to)(params, jax.random.key(1), jnp.array([0.0, 0.0, 0.3]), app)
    pos, rot = env.camera(state.pose, app)
    ref = render_view(
        params.geoms,
        params.lights.replace(diffuse=params.lights.diffuse * app.light_scale),
        pos,
        rot,
        app.hfov,
        size=cfg.image_size,
        rgb_scale=app.rgb_scale,
        rays=jnp.asarray(env.rays),
    )
    np.testing.assert_allclose(np.asarray(state.obs.depth), np.asarray(ref.depth), atol=1e-5)
    from tvenet_jax.agents.base import gt_ego_map
    from tvenet_jax.maps.frames import EgoGeometry

    class _Maps:  # the one field gt_ego_map reads
        ego = EgoGeometry(32, 0.05)

    got = np.asarray(gt_ego_map(_Maps, state, cfg.robot.cam_forward, cfg.far))
    want = ego_map_from_depth(
        state.obs.depth,
        app.hfov,
        app.cam_height,
        cfg.robot.cam_forward,
        _Maps.ego,
        far=cfg.far - 1e-3,
        rays=app.ray_table,
    )
    np.testing.assert_array_equal(got, np.asarray(want))
    assert EnvConfig().camera.is_ideal


def test_deploy_camera_option():
    pytest.importorskip("torch")
    from tvenet_jax.deploy.__main__ import _parse
    from tvenet_jax.deploy.virtual import csi_frame_size, frames_camera

    assert csi_frame_size() == (224, 224)
    assert frames_camera(SHIPPED).size == (224, 224)  # the CSI pipeline's frames
    assert frames_camera(SHIPPED, "native") == FISHEYE
    assert frames_camera(SHIPPED, "320x180").size == (320, 180)
    with pytest.raises(ValueError, match="frame size"):
        frames_camera(SHIPPED, "big")
    base = ["--export", "x", "--steps", "1"]
    args = _parse(["--backend", "virtual", "--scene", "s.xml", *base, "--camera", str(SHIPPED)])
    assert args.camera == str(SHIPPED) and args.frame_size == "csi"
    assert _parse(["--backend", "virtual", "--scene", "s.xml", *base]).camera == "sim"
    assert _parse(["--backend", "jetbot", *base]).camera == "csi"
    with pytest.raises(SystemExit):
        _parse(["--backend", "jetbot", *base, "--camera", str(SHIPPED)])
