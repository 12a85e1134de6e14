"""Sensor realism (sim/sensor.py): one test per effect, the whole chain, and the per-episode draw."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tvenet_jax.sim import sensor


def _smooth_image(seed=0, size=64):
    rng = np.random.default_rng(seed)
    base = rng.uniform(0, 255, (size // 8, size // 8, 3)).astype(np.float32)
    import cv2

    img = cv2.resize(base, (size, size), interpolation=cv2.INTER_CUBIC)
    img += rng.normal(0, 6, img.shape)  # some texture
    return np.clip(img, 0, 255).astype(np.uint8)


def test_identity_chain_is_lossless():
    img = _smooth_image()
    out = sensor.apply(
        jax.random.key(0),
        jnp.asarray(img),
        jnp.ones(img.shape[:2]),
        sensor.identity_params(),
        0.25,
        0.1,
        30.0,
        31.5,
        31.5,
    )
    np.testing.assert_array_equal(np.asarray(out), img)
    assert not sensor.SensorConfig().enabled and sensor.SensorConfig(read_noise=0.01).enabled


def test_exposure_and_white_balance_scale_linear_light():
    lin = sensor.to_linear(jnp.asarray(_smooth_image()))
    np.testing.assert_allclose(np.asarray(sensor.expose(lin, 2.0)), 2.0 * np.asarray(lin), rtol=1e-6)
    wb = jnp.array([1.2, 1.0, 0.8])
    np.testing.assert_allclose(np.asarray(sensor.white_balance(lin, wb)), np.asarray(lin) * [1.2, 1.0, 0.8], rtol=1e-6)
    disp = np.asarray(sensor.to_display(sensor.expose(lin, 100.0)))
    assert disp.max() == 1.0 and (disp == 1.0).mean() > 0.9  # over-exposed: the sensor clips


def test_noise_has_read_plus_shot_variance():
    lin = jnp.full((256, 256, 3), 0.25, jnp.float32)
    noisy = np.asarray(sensor.add_noise(jax.random.key(1), lin, 0.02, 0.01))
    assert abs(noisy.mean() - 0.25) < 1e-3
    np.testing.assert_allclose(noisy.std(), np.sqrt(0.02**2 + 0.01 * 0.25), rtol=0.02)


def _psnr(a, b):
    mse = np.mean((np.asarray(a, np.float64) - np.asarray(b, np.float64)) ** 2)
    return 10 * np.log10(255.0**2 / mse)


@pytest.mark.parametrize("quality", [30, 60, 90])
def test_jpeg_quantisation_matches_libjpeg_loss(quality):
    cv2 = pytest.importorskip("cv2")
    img = _smooth_image(seed=quality)
    ours = np.round(np.asarray(sensor.jpeg_quantize(jnp.asarray(img, jnp.float32) / 255.0, jnp.float32(quality))) * 255)
    params = [cv2.IMWRITE_JPEG_QUALITY, quality, cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444]
    ok, buf = cv2.imencode(".jpg", img[..., ::-1], params)
    ref = cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1]
    p_ours, p_ref = _psnr(ours, img), _psnr(ref, img)
    assert abs(p_ours - p_ref) < 1.0, (p_ours, p_ref)
    assert _psnr(ours, ref) > p_ref + 3  # and the same artefacts, not just the same amount
    same = np.asarray(sensor.jpeg_quantize(jnp.asarray(img, jnp.float32) / 255.0, jnp.float32(0.0)))
    np.testing.assert_allclose(same, img / np.float32(255.0), rtol=1e-6)  # quality 0: off


def test_motion_blur_follows_the_commanded_motion():
    h = w = 33
    img = np.zeros((h, w, 3), np.float32)
    img[:, 16] = 1.0  # a vertical line at the centre column
    depth = jnp.full((h, w), 2.0)
    fx, c = 20.0, 16.0
    turn = 0.2  # left turn: fx * turn = 4 px of image motion
    out = np.asarray(sensor.motion_blur(jnp.asarray(img), depth, 0.0, turn, fx, c, c, samples=16))[16, :, 0]
    lit = np.flatnonzero(out > 1e-3)
    assert lit.min() >= 16 - 4 - 1 and lit.max() <= 16 and lit.min() <= 13  # smeared over the 4 px to its left
    np.testing.assert_allclose(out.sum(), 1.0, atol=0.02)  # light is conserved
    still = np.asarray(sensor.motion_blur(jnp.asarray(img), depth, 0.0, 0.0, fx, c, c))
    np.testing.assert_allclose(still, img, atol=1e-6)
    ring = np.zeros((h, w, 3), np.float32)
    ring[16, 16] = 1.0
    ring[16, 26] = 1.0  # 10 px right of the principal point
    fwd = np.asarray(sensor.motion_blur(jnp.asarray(ring), depth, 0.5, 0.0, fx, c, c, samples=16))[..., 0]
    assert fwd[16, 16] == pytest.approx(1.0)  # the focus of expansion stays sharp
    row = fwd[16, 17:]
    # The off-centre point streaks inwards, over 10 * Z / (Z + d) = 8 .. 10 px: the earlier, further-back camera
    # saw it nearer the centre.
    assert row[9] < 0.5 and row[7:10].sum() > 0.85 and row[:7].sum() == 0 and row[10:].sum() == 0


def test_sampled_parameters_are_in_range():
    cfg = sensor.SensorConfig(
        exposure_stops=1.0, white_balance=0.1, read_noise=0.02, shot_noise=0.01, jpeg_quality=40, motion_blur=0.3
    )
    ps = jax.vmap(lambda k: sensor.sample_params(cfg, k))(jax.random.split(jax.random.key(0), 256))
    assert 0.5 <= float(ps.gain.min()) and float(ps.gain.max()) <= 2.0 and float(ps.gain.std()) > 0.2
    assert np.all(np.asarray(ps.wb[:, 1]) == 1.0) and np.all(np.abs(np.asarray(ps.wb) - 1.0) <= 0.1 + 1e-6)
    assert float(ps.read_sigma.max()) <= 0.02 and float(ps.shot.max()) <= 0.01
    assert 40 <= float(ps.quality.min()) and float(ps.quality.max()) <= 95
    assert 0 <= float(ps.blur.min()) and float(ps.blur.max()) <= 0.3
    off = sensor.sample_params(sensor.SensorConfig(), jax.random.key(1))
    assert float(off.gain) == 1.0 and float(off.quality) == 0.0 and float(off.blur) == 0.0
    img = jnp.asarray(_smooth_image())
    out = sensor.apply(
        jax.random.key(2),
        img,
        jnp.ones(img.shape[:2]),
        jax.tree_util.tree_map(lambda x: x[0], ps),
        0.25,
        0.0,
        30.0,
        31.5,
        31.5,
    )
    assert out.dtype == jnp.uint8 and out.shape == img.shape and np.asarray(out != img).mean() > 0.5
    with pytest.raises(ValueError):
        sensor.SensorConfig(read_noise=-1.0)


def test_env_applies_the_sensor_to_rgb_only(small_env, parity_room):
    import dataclasses

    from tvenet_jax.sim.batch import make_params
    from tvenet_jax.sim.env import JetbotEnv
    from tvenet_jax.sim.scene_loader import load_scene

    cfg = dataclasses.replace(
        small_env.cfg, sensor=sensor.SensorConfig(exposure_stops=0.5, read_noise=0.02, jpeg_quality=50, motion_blur=0.5)
    )
    env = JetbotEnv(cfg)
    scene = load_scene(parity_room, capacity=cfg.max_geoms, robot=cfg.robot)
    params = make_params(scene, cfg, seed=0)
    pose = jnp.array([0.0, 0.0, 0.3])
    outs = {}
    for name, e in (("off", small_env), ("on", env)):
        app = e.sample_appearance(params, jax.random.key(0))
        outs[name] = jax.jit(e.reset_to)(params, jax.random.key(1), pose, app)
    off, on = outs["off"].obs, outs["on"].obs
    np.testing.assert_array_equal(np.asarray(off.depth), np.asarray(on.depth))
    np.testing.assert_array_equal(np.asarray(off.seg), np.asarray(on.seg))
    assert np.mean(np.asarray(off.rgb) != np.asarray(on.rgb)) > 0.3
    ref = small_env.render(params, pose, outs["off"].appearance)
    np.testing.assert_array_equal(np.asarray(off.rgb), np.asarray(ref.rgb))  # off: the rendered picture itself


def test_camera_lag_ring_delivers_the_frame_of_lag_steps_ago():
    """`JetbotEnv._lagged` on synthetic frames: lag d gives the picture of d steps ago (the first frame before
    there is one) with the newest odometry, and keeps the last L frames."""
    from tvenet_jax.sim.env import CameraLag, JetbotEnv, Observation

    def frame(i):
        return Observation(rgb=jnp.full((2, 2, 3), i, jnp.uint8), depth=jnp.full((2, 2), float(i)),
                           seg=jnp.full((2, 2), i, jnp.int32), odom_delta=jnp.full((3,), 10.0 + i))

    n = 3
    for d in range(n + 1):
        first = frame(0)
        lag = CameraLag(frames=jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n,) + x.shape), first),
                        poses=jnp.zeros((n, 3)), lag=jnp.int32(d), seen_pose=jnp.zeros(3))
        for t in range(1, 7):
            obs, lag = JetbotEnv._lagged(lag, frame(t), jnp.full((3,), float(t)))
            want = max(t - d, 0)
            assert int(obs.rgb[0, 0, 0]) == want and float(obs.depth[0, 0]) == want and int(obs.seg[0, 0]) == want
            assert float(lag.seen_pose[0]) == want  # the true pose of that picture
            assert float(obs.odom_delta[0]) == 10.0 + t  # odometry is not delayed
            assert lag.frames.rgb.shape[0] == n and int(lag.frames.rgb[-1, 0, 0, 0]) == t
    obs, none = JetbotEnv._lagged(None, frame(5), jnp.zeros(3))
    assert none is None and int(obs.rgb[0, 0, 0]) == 5


def test_lagging_env_steps_show_the_previous_picture(small_env, parity_room):
    """An env with `latency_frames`: the lag is drawn per episode in 0..L; with lag 1 the observation after a step
    is the picture the lag-free env showed one step earlier, with that step's odometry."""
    import dataclasses

    from tvenet_jax.constants import FORWARD, TURN_LEFT
    from tvenet_jax.sim.batch import make_params
    from tvenet_jax.sim.env import JetbotEnv
    from tvenet_jax.sim.scene_loader import load_scene

    cfg = dataclasses.replace(small_env.cfg, sensor=sensor.SensorConfig(latency_frames=2))
    env = JetbotEnv(cfg)
    assert not cfg.sensor.photometric and cfg.sensor.enabled
    with pytest.raises(ValueError, match="latency_frames=1.5"):
        sensor.SensorConfig(latency_frames=1.5)
    scene = load_scene(parity_room, capacity=cfg.max_geoms, robot=cfg.robot)
    params = make_params(scene, cfg, seed=0)
    pose, key = jnp.array([0.0, 0.0, 0.3]), jax.random.key(1)
    app = small_env.sample_appearance(params, jax.random.key(0))
    reset = jax.jit(env.reset_to)
    lags = {int(reset(params, jax.random.key(k), pose, app).camera_lag.lag) for k in range(12)}
    assert lags <= {0, 1, 2} and len(lags) > 1

    def run(e, lag=None):
        s = jax.jit(e.reset_to)(params, key, pose, app)
        if lag is not None:
            s = s.replace(camera_lag=s.camera_lag.replace(lag=jnp.int32(lag)))
        step, out = jax.jit(e.step), [s.obs]
        for a in (TURN_LEFT, FORWARD):
            s = step(params, s, a)
            out.append(s.obs)
        return out

    free, lagged = run(small_env), run(env, lag=1)
    assert small_env.cfg.sensor.latency_frames == 0
    np.testing.assert_array_equal(np.asarray(lagged[0].rgb), np.asarray(free[0].rgb))
    for t in (1, 2):
        np.testing.assert_array_equal(np.asarray(lagged[t].rgb), np.asarray(free[t - 1].rgb))
        np.testing.assert_array_equal(np.asarray(lagged[t].depth), np.asarray(free[t - 1].depth))
        np.testing.assert_array_equal(np.asarray(lagged[t].odom_delta), np.asarray(free[t].odom_delta))
    assert not np.array_equal(np.asarray(free[1].rgb), np.asarray(free[0].rgb))  # the turn changed the view
