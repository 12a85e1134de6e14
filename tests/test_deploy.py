"""The on-robot runtime: jax-free imports, NumPy maps and the host A* equal the JAX agent's, the settings are the
trainer's agent config, the safety path stops the motors, and the virtual Jetbot loop moves the robot and grows the
map."""

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from tvenet_jax.core import frames  # noqa: E402
from tvenet_jax.core.astar import plan_on_map  # noqa: E402
from tvenet_jax.core.config import AgentConfig, MapConfig, NetworksConfig  # noqa: E402
from tvenet_jax.core.grid import clear_around, inflation_cells, planning_grid  # noqa: E402
from tvenet_jax.core.localize import LocalizeConfig  # noqa: E402
from tvenet_jax.deploy import mapping  # noqa: E402
from tvenet_jax.deploy.hardware import CameraLost, JetbotMotors, MotionCalibration, SafetyStop  # noqa: E402
from tvenet_jax.deploy.loop import run_loop  # noqa: E402
from tvenet_jax.deploy.settings import AgentSettings  # noqa: E402


def tiny_train_config():
    """tests/train_tiny.py's config with V = 24 (the pose estimator's three valid convs need V >= 22) and
    S = 64: at S = 32 ResT's last stage has one token, and the torch mirror's InstanceNorm2d over the 1 x 1
    attention map raises where Flax returns zeros."""
    from train_tiny import tiny_config

    cfg, v, s = tiny_config(), 24, 64
    n = cfg.nets
    mapper = dataclasses.replace(
        n.mapper,
        tfpm=dataclasses.replace(n.mapper.tfpm, map_size=v, image_size=s),
        resnet18=dataclasses.replace(n.mapper.resnet18, map_size=v, image_size=s),
    )
    nets = dataclasses.replace(
        n,
        mapper=mapper,
        pose=dataclasses.replace(n.pose, map_size=v),
        local_policy=dataclasses.replace(n.local_policy, image_size=s),
    )
    return dataclasses.replace(
        cfg,
        nets=nets,
        maps=dataclasses.replace(cfg.maps, ego_size=v),
        env=dataclasses.replace(cfg.env, image_size=s),
    ).validate()


@pytest.fixture(scope="module")
def tiny_export(tmp_path_factory):
    """Export folder of random-weight tiny networks whose mapper sees everything as explored free space, with
    odometry registration (the random pose net would add arbitrary corrections)."""
    from tvenet_jax.bench.deploy import random_modules, write_export

    cfg = tiny_train_config()
    modules = random_modules(cfg, seed=0)
    head = modules["tfpm"].head.conv2
    with torch.no_grad():
        head.weight.mul_(1e-3)
        head.bias.copy_(torch.tensor([-4.0, 4.0]))  # occupied ~0.02, explored ~0.98
    settings = AgentSettings.from_train_config(cfg).replace(register_pose="odometry")
    out = write_export(modules, settings, tmp_path_factory.mktemp("export"), sim=dataclasses.asdict(cfg.env))
    return cfg, out


@pytest.fixture(scope="module")
def agent(tiny_export):
    from tvenet_jax.deploy.runtime import RobotAgent

    # One thread: on a CPU shared with other jobs, torch's 2-thread barriers made a step 100x slower.
    return RobotAgent(tiny_export[1], num_threads=1)


def test_runtime_modules_import_without_jax():
    code = (
        "import sys\n"
        "import tvenet_jax.deploy.runtime, tvenet_jax.deploy.hardware, tvenet_jax.deploy.loop\n"
        "import tvenet_jax.deploy.virtual, tvenet_jax.deploy.record, tvenet_jax.deploy.__main__\n"
        "bad = sorted(m for m in ('jax', 'flax', 'mujoco', 'orbax') if m in sys.modules)\n"
        "assert not bad, bad\n"
        "assert 'torch' in sys.modules and 'cv2' in sys.modules\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr


@pytest.mark.parametrize("mode, beta, explored", [("max", 0.9, 0.6), ("avg", 0.9, 0.6), ("avg", 0.7, 0.3)])
def test_numpy_registration_matches_jax(mode, beta, explored):
    import jax
    import jax.numpy as jnp

    from tvenet_jax.agents import base
    from tvenet_jax.maps.registration import warp_ego_by_delta

    rng = np.random.default_rng(0)
    m, v = 96, 16
    # one MapConfig for both: the agent's registration path (`agents.base.register`) and the runtime's
    maps = MapConfig(map_size=m, ego_size=v, register_mode=mode, register_beta=beta, register_explored=explored)
    g0 = (rng.uniform(0, 1, (m, m, 2)) * (rng.uniform(size=(m, m, 1)) > 0.5)).astype(np.float32)
    e = rng.uniform(0, 1, (v, v, 2)).astype(np.float32)
    ref_register = jax.jit(lambda g, e, p: base.register(maps, g, e, p))
    for pose in ([0.37, -0.81, 2.2], [0.0, 0.0, 0.0], [-2.3, 2.2, -1.0]):  # the last one at the map's edge
        pose = np.array(pose)
        ref = np.asarray(ref_register(g0, e, jnp.asarray(pose, jnp.float32)))
        got = mapping.register(g0.copy(), e, pose, maps)
        np.testing.assert_allclose(got, ref, atol=1e-5)
    delta = np.array([0.25, 0.02, 0.17])
    ref = np.asarray(jax.jit(lambda e, d: warp_ego_by_delta(e, d, maps.ego))(e, jnp.asarray(delta, jnp.float32)))
    np.testing.assert_allclose(mapping.warp_ego_by_delta(e, delta, maps), ref, atol=1e-5)


def test_numpy_poses_and_global_view_match_jax():
    import jax
    import jax.numpy as jnp

    from tvenet_jax.agents import base, tvenet

    rng = np.random.default_rng(1)
    p, d = np.array([0.3, -1.2, 2.9]), np.array([0.25, 0.01, 0.3])
    # one frames module: numpy in, numpy out; jax in (also traced), jax out
    np.testing.assert_allclose(frames.compose(p, d), np.asarray(jax.jit(frames.compose)(p, d)), atol=1e-6)
    assert isinstance(frames.compose(p, d), np.ndarray) and isinstance(frames.compose(jnp.asarray(p), d), jax.Array)
    q = frames.compose(p, d)
    np.testing.assert_allclose(frames.relative(p, q), d, atol=1e-12)
    m = 96
    acfg = AgentConfig(maps=MapConfig(map_size=m, ego_size=16), nets=NetworksConfig.tiny())  # G=32, k=3
    gm = (rng.uniform(size=(m, m, 2)) > 0.4).astype(np.float32) * rng.uniform(size=(m, m, 2)).astype(
        np.float32
    )
    visited = (rng.uniform(size=(m, m)) > 0.98).astype(np.float32)
    for radius in (acfg.marker_radius, 1.0, 3.5):
        cfg_r = dataclasses.replace(acfg, marker_radius=radius)
        ref_view = jax.jit(lambda x, c=cfg_r: tvenet.global_input(c, x))
        # random poses, the map's centre, edge and off the map (not on cell borders, where float32 / float64 floor
        # differently)
        poses = [p + 0.013, np.array([0.0, 0.0, 0.0]), np.array([-2.39, 2.37, 1.0]), np.array([2.61, -0.31, 0.0])]
        poses += [np.r_[rng.uniform(-2.4, 2.4, 2), 0.0] for _ in range(6)]
        for pose in poses:
            ms = base.MapState(
                global_map=jnp.asarray(gm),
                visited=jnp.asarray(visited),
                pose=jnp.asarray(pose, jnp.float32),
                seen_gt=jnp.zeros((m, m), bool),
            )
            got = mapping.global_input(gm, visited, pose.astype(np.float32), acfg.maps, 32, radius)
            np.testing.assert_allclose(got, np.asarray(ref_view(ms)), atol=1e-6)
    got = mapping.global_input(gm, visited, np.zeros(3), acfg.maps, 32, acfg.marker_radius)
    assert got[..., 2].sum() == 13.0  # a disk of radius 2 G cells around the robot, not one pixel
    grid = acfg.nets.global_policy.grid
    ref = np.asarray(jax.jit(jax.vmap(lambda k: tvenet.goal_cell_of(acfg, k)))(jnp.arange(grid * grid)))
    assert [mapping.goal_cell_of(k, m, grid) for k in range(grid * grid)] == [tuple(map(int, c)) for c in ref]


@pytest.mark.parametrize("downsample", [1, 4])
def test_astar_matches_the_jax_distance_field(downsample):
    import jax
    import jax.numpy as jnp

    from tvenet_jax.planning.distance_field import plan_step

    rng = np.random.default_rng(2)
    m = 96
    gm = np.zeros((m, m, 2), np.float32)
    gm[..., 1] = rng.uniform(size=(m, m)) > 0.1  # mostly explored
    gm[..., 0] = rng.uniform(size=(m, m)) > 0.985
    gm[30:33, 8:88, :] = 1.0  # a wall with gaps at both ends
    gm[60:64, :, :] = 1.0  # a wall that closes off the top rows
    mapg = frames.MapGeometry.centered(m, 0.05, (0.0, 0.0))
    pose = np.array([0.12, -0.55, 0.3])
    ref_plan = jax.jit(lambda g, p, c: plan_step(g, p, c, mapg, 0.12, 0.5, downsample))
    found = []
    for goal in [(10, 10), (50, 70), (80, 40), (31, 50)]:
        got = plan_on_map(gm, pose, goal, mapg, 0.12, 0.5, downsample)
        ref = ref_plan(gm, jnp.asarray(pose, jnp.float32), jnp.asarray(goal, jnp.int32))
        assert got.found == bool(ref.found)
        assert got.goal_cell == tuple(int(c) for c in np.asarray(ref.goal_cell))
        found.append(got.found)
        if not got.found:
            assert got.stg_cell == got.start_cell and got.stg_dist_m == 0.0
            continue
        assert got.length_m == pytest.approx(float(ref.goal_dist_m), abs=1e-4)
        assert 0.0 < got.stg_dist_m <= 0.5 + 1e-6 or got.length_m < 1e-9
        free = planning_grid(gm, downsample, 0.12, 0.05)
        free = clear_around(free, got.start_cell, inflation_cells(0.12, 0.05 * downsample))
        path = np.asarray(got.path)
        assert free[path[:, 0], path[:, 1]].all()
        steps = np.diff(path, axis=0)
        assert len(path) == 1 or np.abs(steps).max() == 1  # one cell: the (moved) goal is the robot's cell
        for (i, j), (di, dj) in zip(path[:-1], steps, strict=True):
            if di and dj:
                assert free[i + di, j] and free[i, j + dj]  # no corner cutting
    assert any(found) and not all(found)  # the walls make one goal unreachable


@pytest.mark.parametrize("downsample", [1, 3])
def test_path_nearness_view_matches_jax(downsample):
    """The Global Policy's 5th channel (in_channels 5): the runtime's host Dijkstra view equals the agent's
    wavefront view, is 1 at the robot, and is 0 beyond a wall the robot cannot pass."""
    import jax
    import jax.numpy as jnp

    from tvenet_jax.agents import base, tvenet

    rng = np.random.default_rng(5)
    m = 96
    nets = NetworksConfig.tiny()
    nets = dataclasses.replace(nets, global_policy=dataclasses.replace(nets.global_policy, in_channels=5))
    acfg = AgentConfig(maps=MapConfig(map_size=m, ego_size=16), nets=nets, planner_downsample=downsample)
    gm = np.zeros((m, m, 2), np.float32)
    gm[..., 1] = rng.uniform(size=(m, m)) > 0.2
    gm[..., 0] = (rng.uniform(size=(m, m)) > 0.97).astype(np.float32)
    gm[60:66, :, :] = 1.0  # a closed wall: rows below it are unreachable from the robot above it
    visited = np.zeros((m, m), np.float32)
    ref_view = jax.jit(lambda x: tvenet.global_input(acfg, x))
    for pose in (np.array([0.13, -0.41, 0.3]), np.array([-1.07, -1.9, 0.0])):
        ms = base.MapState(global_map=jnp.asarray(gm), visited=jnp.asarray(visited),
                           pose=jnp.asarray(pose, jnp.float32), seen_gt=jnp.zeros((m, m), bool))
        ref = np.asarray(ref_view(ms))
        got = mapping.policy_view(gm, visited, pose.astype(np.float32), acfg)
        assert got.shape == ref.shape == (32, 32, 5)
        np.testing.assert_allclose(got, ref, atol=1e-5)
        near = got[..., 4]
        i, j = np.clip(frames.world_to_cell_index(pose[:2], acfg.maps.mapg), 0, m - 1) // 3
        assert near[i, j] > 0.9  # the robot's own cell
        assert near[64 // 3 + 1 :].max() == 0.0  # beyond the wall (map rows >= 66)
        assert 0.0 < near[: 60 // 3].mean() < 1.0  # graded on the robot's side
    with pytest.raises(ValueError, match="in_channels=3"):
        dataclasses.replace(nets.global_policy, in_channels=3)


def _random_explored_map(rng, m):
    """A map with explored blobs (free, some obstacles) in unexplored space, so frontiers exist."""
    import cv2

    seeds = (rng.uniform(size=(m // 8, m // 8)) > 0.6).astype(np.float32)
    explored = cv2.resize(seeds, (m, m), interpolation=cv2.INTER_LINEAR) > 0.5
    gm = np.zeros((m, m, 2), np.float32)
    gm[..., 1] = np.where(explored, rng.uniform(0.5, 1.0, (m, m)), rng.uniform(0.0, 0.5, (m, m)))
    gm[..., 0] = np.where(rng.uniform(size=(m, m)) > 0.9, 0.9, rng.uniform(0.0, 0.5, (m, m)))
    return gm


def test_frontier_goal_point_matches_jax():
    """`goal_point` 'frontier': the runtime sends a chosen goal cell to the same frontier cell as the JAX agent
    (the cheapest by path inside the cell; ties may break apart between float32 and float64, so the test compares
    the cost of the chosen cells), and to the cell's centre where it holds no reachable frontier."""
    import jax
    import jax.numpy as jnp

    from tvenet_jax.agents import base, tvenet

    m = 96
    nets = NetworksConfig.tiny()
    nets = dataclasses.replace(nets, global_policy=dataclasses.replace(nets.global_policy, goal_grid=4))
    acfg = AgentConfig(maps=MapConfig(map_size=m, ego_size=16), nets=nets, planner_downsample=2,
                       goal_point="frontier")
    grid = acfg.goal_grid
    rng = np.random.default_rng(11)
    cost_of = jax.jit(lambda ms: tvenet.frontier_cost(acfg, ms, tvenet.FRONTIER_MIN_GOAL_M))
    point = jax.jit(lambda c, i: tvenet.frontier_point(acfg, c, i))
    snapped = centred = 0
    for _ in range(3):
        gm = _random_explored_map(rng, m)
        pose = np.array([*rng.uniform(-1.5, 1.5, 2), 0.0], np.float32)
        ms = base.MapState(global_map=jnp.asarray(gm), visited=jnp.zeros((m, m)), pose=jnp.asarray(pose),
                           seen_gt=jnp.zeros((m, m), bool))
        cost = np.asarray(cost_of(ms))
        for index in range(grid * grid):
            ref = tuple(int(x) for x in point(jnp.asarray(cost), jnp.int32(index)))
            got = mapping.frontier_point(gm, pose, index, acfg)
            centre = mapping.goal_cell_of(index, m, grid)
            if ref == centre:
                assert got == centre
                centred += 1
            else:
                assert got != centre and abs(cost[got] - cost[ref]) < 1e-4
                assert (got[0] * grid) // m == index // grid and (got[1] * grid) // m == index % grid
                snapped += 1
    assert snapped > 0 and centred > 0


@pytest.mark.parametrize("goal_grid", [3, 7, 30])  # 7 and 30 do not divide M = 96
def test_goal_mask_matches_jax(goal_grid):
    import jax
    import jax.numpy as jnp

    from tvenet_jax.agents import base, tvenet
    from tvenet_jax.agents.frontier import frontier_cells

    assert mapping.GOAL_MASKS == tvenet.GOAL_MASKS
    m = 96
    nets = NetworksConfig.tiny()
    nets = dataclasses.replace(nets, global_policy=dataclasses.replace(nets.global_policy, goal_grid=goal_grid))
    acfg = AgentConfig(maps=MapConfig(map_size=m, ego_size=16), nets=nets)
    grid = acfg.nets.global_policy.grid

    def state(gm):
        return base.MapState(global_map=jnp.asarray(gm), visited=jnp.zeros((m, m)), pose=jnp.zeros(3),
                             seen_gt=jnp.zeros((m, m), bool))

    ref_mask = jax.jit(lambda ms: tvenet.goal_mask(acfg, ms))
    ref_frontier = jax.jit(lambda g: frontier_cells(g, 1, acfg.frontier_min_unknown, 1))
    rng = np.random.default_rng(goal_grid)
    partial = 0
    for _ in range(4):
        gm = _random_explored_map(rng, m)
        np.testing.assert_array_equal(mapping.frontier_cells(gm, acfg.frontier_min_unknown),
                                      np.asarray(ref_frontier(jnp.asarray(gm))))
        got = mapping.goal_mask(gm, grid, acfg.goal_mask, acfg.frontier_min_unknown)
        np.testing.assert_array_equal(got, np.asarray(ref_mask(state(gm))))
        partial += int(not got.all())
    assert partial > 0 or grid == 3  # the frontier is a strict subset of the goal cells
    one = np.zeros((m, m, 2), np.float32)
    one[40:60, 10:30, 1] = 1.0  # one explored free square: frontier only on its rim
    got = mapping.goal_mask(one, grid, "frontier")
    np.testing.assert_array_equal(got, np.asarray(ref_mask(state(one))))
    assert got.any() and not got.all()
    for gm in (np.zeros((m, m, 2), np.float32), np.ones((m, m, 2), np.float32)):  # no frontier: every cell
        np.testing.assert_array_equal(mapping.goal_mask(gm, grid, "frontier"), np.ones(grid * grid, bool))
        np.testing.assert_array_equal(np.asarray(ref_mask(state(gm))), np.ones(grid * grid, bool))
    none = dataclasses.replace(acfg, goal_mask="none")
    gm = _random_explored_map(rng, m)
    np.testing.assert_array_equal(mapping.goal_mask(gm, grid, "none"), np.asarray(tvenet.goal_mask(none, state(gm))))


def test_planner_inflation_rounds_up():
    assert inflation_cells(0.12, 0.2) == 1 and inflation_cells(0.1, 0.1) == 1 and inflation_cells(0.12, 0.1) == 2


def _settings(pose_gate=0.0, maps=None, **kw):
    agent = dict(local_steps=5, planner_downsample=2, register_pose="odometry")
    maps = MapConfig(**{"map_size": 64, "ego_size": 32, "register_mode": "max", **(maps or {})})
    return AgentSettings(AgentConfig(maps=maps, nets=NetworksConfig.tiny(), **{**agent, **kw}), pose_gate=pose_gate)


def test_settings_round_trip_and_clear_errors():
    from tvenet_jax.core.pose_rule import REGISTER_POSE_MODES

    s = _settings()
    assert AgentSettings.from_dict(json.loads(json.dumps(s.to_dict()))) == s  # through JSON, as in manifest.json
    d = s.to_dict()
    del d["agent"]["stg_timeout"], d["agent"]["nets"]["aux"]
    assert AgentSettings.from_dict(d).agent.stg_timeout == AgentConfig.stg_timeout  # defaults fill optional keys
    del d["agent"]["maps"]
    with pytest.raises(ValueError, match=r"missing keys \['maps'\].*re-export"):
        AgentSettings.from_dict(d)
    with pytest.raises(ValueError, match=r"unknown keys \['map_size'\]"):  # a manifest of the old flat layout
        AgentSettings.from_dict({"map_size": 64, "agent": s.to_dict()["agent"]})
    with pytest.raises(ValueError, match="register_mode"):
        _settings(maps={"register_mode": "mean"})
    for mode in REGISTER_POSE_MODES:
        assert _settings(register_pose=mode).agent.register_pose == mode
    with pytest.raises(ValueError, match="register_pose"):
        _settings(register_pose="gate")
    with pytest.raises(ValueError, match="pose_gate"):
        _settings(register_pose="gated", pose_gate=0.5)
    with pytest.raises(ValueError, match="goal_mask"):
        _settings(goal_mask="frontiers")
    with pytest.raises(ValueError, match="must divide map_size"):
        _settings(maps={"map_size": 48})
    assert [_settings(register_pose="gated", pose_gate=g).correction_weight for g in (0.0, 1.0)] == [0.0, 1.0]
    assert _settings(register_pose="estimated").correction_weight == 1.0
    assert _settings(register_pose="odometry", pose_gate=1.0).correction_weight == 0.0
    assert s.nominal_deltas[1] == (0.0, 0.0, pytest.approx(math.radians(10)))
    assert s.replace(stg_timeout=3).agent == dataclasses.replace(s.agent, stg_timeout=3)


def test_settings_come_from_the_training_config():
    """The runtime's settings hold the trainer's own AgentConfig (one definition), derived sizes included."""
    from train_tiny import tiny_config

    from tvenet_jax.core.config import agent_config
    from tvenet_jax.training.config import PlannerConfig, RewardConfig

    cfg = tiny_config(
        register_pose="gated",
        goal_mask="none",
        planner=PlannerConfig(downsample=2, stg_timeout=7, robot_radius=0.15),
        rewards=RewardConfig(success_radius=0.3),
    )
    cfg = dataclasses.replace(cfg, maps=dataclasses.replace(cfg.maps, register_beta=0.8, register_explored=0.55))
    a = agent_config(cfg)
    assert (a.image_size, a.lp_image_size) == (cfg.env.image_size, cfg.env.image_size)
    assert a.goal_grid == cfg.nets.global_policy.grid and a.global_map_size == cfg.nets.global_policy.map_size
    for gate in (None, 0.0, 1.0):
        s = AgentSettings.from_train_config(cfg, pose_gate=gate)
        assert s.pose_gate == (gate or 0.0) and s.agent == a
        assert (a.maps.register_mode, a.maps.register_beta, a.maps.register_explored) == ("avg", 0.8, 0.55)
        assert AgentSettings.from_dict(json.loads(json.dumps(s.to_dict()))) == s


class FakeCamera:
    def __init__(self, frames: int, size: int = 32):
        self.left, self.size = frames, size

    def read(self, timeout_s=1.0):
        if self.left == 0:
            return None
        self.left -= 1
        return np.full((self.size + 8, self.size + 20, 3), 100, np.uint8)

    def close(self):
        pass


class FakeMotors:
    """Records the calls; `running` is True between a motion start and a stop."""

    def __init__(self, execute_s: float = 0.0):
        self.calls, self.running, self.execute_s = [], False, execute_s

    def execute(self, action):
        import time

        self.calls.append(("execute", action))
        self.running = True
        time.sleep(self.execute_s)
        self.running = False if self.execute_s == 0 else self.running

    def stop(self):
        self.calls.append(("stop",))
        self.running = False

    def close(self):
        self.stop()


def test_camera_loss_stops_the_motors(agent):
    agent.reset()
    motors = FakeMotors()
    result = run_loop(agent, FakeCamera(frames=3), motors, steps=10, log=None)
    assert result.steps == 3 and result.reason == "camera lost"
    assert [c[0] for c in motors.calls] == ["execute"] * 3 + ["stop"]
    assert not motors.running


def test_exceptions_and_overrunning_motions_stop_the_motors(agent, monkeypatch):
    agent.reset()
    act = agent.act

    def broken(inp, odom_delta=None):
        if agent.t == 2:
            raise RuntimeError("inference failed")
        return act(inp, odom_delta)

    motors = FakeMotors()
    with monkeypatch.context() as mp:
        mp.setattr(agent, "act", broken)
        with pytest.raises(RuntimeError, match="inference failed"):
            run_loop(agent, FakeCamera(frames=10), motors, steps=10, log=None)
    assert motors.calls[-1] == ("stop",) and len(motors.calls) == 3

    agent.reset()
    slow = FakeMotors(execute_s=0.6)  # the wheels would keep turning for 0.6 s
    result = run_loop(agent, FakeCamera(frames=10), slow, steps=10, motion_timeout_s=0.15, log=None)
    assert result.reason == "motion timeout" and result.steps == 1
    assert slow.calls[:2] == [("execute", slow.calls[0][1]), ("stop",)]  # stopped during the motion
    assert not slow.running


def test_runtime_pose_follows_the_shared_rule(agent, monkeypatch):
    """The pose estimator's correction is bounded and weighted by `core.pose_rule`, as in `tvenet.perceive` (map
    matching off: `test_runtime_steps_like_the_jax_agent` covers it)."""
    import jax
    import jax.numpy as jnp

    from tvenet_jax.core.pose_rule import CORRECTION_LIMIT, bounded_correction, correction_weight

    raw = np.array([[0.5, -0.02, -0.4]], np.float32)  # far beyond odometry noise in x and yaw
    monkeypatch.setattr(agent, "pose_net", lambda ego, warped: [raw])
    settings = agent.settings
    rgb = np.full((40, 52, 3), 100, np.uint8)
    delta = np.array([0.25, 0.0, 0.05])
    compose = jax.jit(frames.compose)
    for mode, gate in (("gated", 0.0), ("gated", 1.0), ("estimated", 0.0), ("odometry", 1.0)):
        variant = dataclasses.replace(settings.replace(register_pose=mode, localize=LocalizeConfig(enabled=False)),
                                      pose_gate=gate)
        monkeypatch.setattr(agent, "settings", variant)
        agent.reset()
        first = agent.step(rgb, delta)
        assert not first.correction.any() and not agent.pose.any()  # the first frame is the origin
        before = agent.pose.copy()
        out = agent.step(rgb, delta)
        w = correction_weight(mode, gate)
        np.testing.assert_allclose(out.correction, w * np.clip(raw[0], -np.array(CORRECTION_LIMIT),
                                                               CORRECTION_LIMIT), atol=1e-7)
        ref = compose(compose(jnp.asarray(before, jnp.float32), jnp.asarray(delta, jnp.float32)),
                      w * bounded_correction(jnp.asarray(raw[0])))
        np.testing.assert_allclose(agent.pose, np.asarray(ref), atol=1e-5)


def test_runtime_map_matching_is_the_jax_agents(agent, monkeypatch):
    """With map matching on, the runtime registers each frame at `core.localize.match_pose` (run here by JAX) of
    its map so far, its predicted ego map and the odometry pose, as `tvenet.perceive` does."""
    import jax.numpy as jnp

    from tvenet_jax.core.localize import match_pose

    a = agent.settings.replace(register_pose="odometry", localize=LocalizeConfig(enabled=True, min_overlap=1))
    monkeypatch.setattr(agent, "settings", a)
    cfg = agent.config
    agent.reset(seed=1)
    rgb = np.full((40, 52, 3), 100, np.uint8)
    delta = np.array([0.1, 0.02, 0.05])
    agent.step(rgb, delta)
    moved = 0
    for _ in range(3):
        gmap, before = agent.global_map.copy(), agent.pose.copy()
        out = agent.step(rgb, delta)
        odom = frames.compose(before, delta)
        ref = match_pose(jnp.asarray(gmap), jnp.asarray(out.ego), jnp.asarray(odom, jnp.float32), cfg.maps.mapg,
                         cfg.maps.ego, cfg.localize)
        np.testing.assert_allclose(out.pose, np.asarray(ref), atol=1e-4)
        moved += not np.allclose(out.pose, odom, atol=1e-6)
    assert moved  # the matching did correct some frame (else this compares odometry with odometry)


def test_runtime_ends_a_goal_on_arrival_like_the_jax_agent(agent, monkeypatch):
    """`goal_until` 'arrival': the runtime's test (`RobotAgent._goal_over`) is `tvenet.goal_over` on the same map,
    pose and goal, and a goal that is over is re-decided before the period; with 'period' it is held."""
    import jax.numpy as jnp

    from tvenet_jax.agents import base, tvenet

    rng = np.random.default_rng(3)
    rgb = np.full((40, 52, 3), 100, np.uint8)
    for until in ("period", "arrival"):
        monkeypatch.setattr(agent, "settings", agent.settings.replace(goal_until=until))
        cfg = agent.config
        m = cfg.maps.map_size
        agent.reset(seed=0)
        agent.step(rgb, np.zeros(3))
        over = []
        for _ in range(6):
            agent.global_map = _random_explored_map(rng, m)
            agent.goal_index = int(rng.integers(cfg.goal_grid ** 2))
            agent.goal_cell = tuple(int(c) for c in rng.integers(0, m, 2))
            ms = base.MapState(global_map=jnp.asarray(agent.global_map), visited=jnp.zeros((m, m)),
                               pose=jnp.asarray(agent.pose, jnp.float32), seen_gt=jnp.zeros((m, m), bool))
            ref = bool(tvenet.goal_over(cfg, _goal_state(ms, agent.goal_index, agent.goal_cell)))
            assert agent._goal_over() == ref
            over.append(ref)
        assert any(over) and not all(over)
        agent.goal_cell = tuple(int(c) for c in np.clip(frames.world_to_cell_index(agent.pose[:2], cfg.maps.mapg),
                                                        0, m - 1))  # the robot stands on its goal
        assert agent.t % cfg.local_steps != 0
        assert agent.step(rgb, np.zeros(3)).new_goal == (until == "arrival")


def _goal_state(maps, index, cell):
    import jax.numpy as jnp

    from tvenet_jax.agents.tvenet import TVENetState

    z = jnp.float32(0.0)
    return TVENetState(maps=maps, prev_ego=z, goal_cell=jnp.asarray(cell, jnp.int32), goal_index=jnp.int32(index),
                       new_goal=jnp.bool_(False), stg_xy=maps.pose[:2], stg_valid=jnp.bool_(False), stg_len=z,
                       stg_travelled=z, stg_age=jnp.int32(0), h=z, t=jnp.int32(1))


def test_runtime_steps_like_the_jax_agent(tiny_export, agent, monkeypatch):
    """Perceive first, then choose the goal on the updated map (masked to its frontier), then hold the
    short-term goal until reached / new goal / timeout: the runtime's `act` against `tvenet.track_short_term_goal`
    and `tvenet.plan` (whose planner is the host A* here, so only the holding rule is compared)."""
    import jax.numpy as jnp

    from tvenet_jax.agents import base, tvenet
    from tvenet_jax.core.config import agent_config
    from tvenet_jax.planning.distance_field import PlanStep

    cfg, _ = tiny_export
    timeout = 4
    acfg = dataclasses.replace(agent_config(cfg), stg_timeout=timeout, local_steps=15, register_pose="odometry")
    monkeypatch.setattr(agent, "settings", agent.settings.replace(stg_timeout=timeout, local_steps=15))
    s = agent.config
    assert s == acfg  # the runtime runs the trainer's own agent config

    def host_plan_step(gm, pose, goal, mapg, robot_radius, step_m, downsample, num_iters=None):
        r = plan_on_map(np.asarray(gm), np.asarray(pose, np.float64), tuple(np.asarray(goal)), mapg, robot_radius,
                        step_m, downsample)
        f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
        return PlanStep(stg_xy=f32(r.stg_xy), stg_cell=jnp.asarray(r.stg_cell), goal_cell=jnp.asarray(r.goal_cell),
                        goal_dist_m=f32(r.length_m), stg_dist_m=f32(r.stg_dist_m), found=jnp.bool_(r.found),
                        converged=jnp.bool_(True), field=jnp.zeros((1, 1)))

    monkeypatch.setattr(tvenet, "plan_step", host_plan_step)
    m = s.maps.map_size
    zeros = jnp.zeros((m, m), jnp.float32)
    ast = tvenet.TVENetState(
        maps=base.MapState(global_map=jnp.zeros((m, m, 2)), visited=zeros, pose=jnp.zeros(3), seen_gt=zeros > 0),
        prev_ego=jnp.zeros((s.maps.ego_size, s.maps.ego_size, 2)), goal_cell=jnp.full((2,), m // 2, jnp.int32),
        goal_index=jnp.int32(0), new_goal=jnp.bool_(True), stg_xy=jnp.zeros(2), stg_valid=jnp.bool_(False),
        stg_len=jnp.float32(0.0), stg_travelled=jnp.float32(0.0), stg_age=jnp.int32(0),
        h=jnp.zeros(s.lp_hidden), t=jnp.int32(0),
    )
    agent.reset(seed=5)
    rng = np.random.default_rng(0)
    inp = agent.prepare(np.full((40, 52, 3), 100, np.uint8))
    delta, seen = None, {"reached": 0, "held": 0, "timeout": 0, "new_goal": 0}
    for t in range(40):
        age_before, valid_before = agent.stg_age, agent.stg_valid
        out = agent.act(inp, delta)
        if t == 0:  # the goal was drawn among the frontier cells of the map holding the first frame
            assert out.new_goal and (agent.global_map[..., 1] > 0.5).any()
            np.testing.assert_array_equal(out.goal_mask, mapping.goal_mask(agent.global_map, s.goal_grid))
            assert not out.goal_mask.all() and out.goal_mask[out.goal_cell[0] * s.goal_grid // m * s.goal_grid
                                                             + out.goal_cell[1] * s.goal_grid // m]
        # the JAX agent's step on the same pose, map and long-term goal
        pose = jnp.asarray(agent.pose, jnp.float32)
        ast, reached, _ = tvenet.track_short_term_goal(acfg, ast, pose[:2], t == 0)
        ast = ast.replace(maps=ast.maps.replace(pose=pose, global_map=jnp.asarray(agent.global_map)))
        assert out.new_goal == (t % acfg.local_steps == 0)
        if out.new_goal:
            ast = ast.replace(goal_cell=jnp.asarray(out.goal_cell, jnp.int32), new_goal=jnp.bool_(True))
        ast, _ = tvenet.plan(acfg, ast)
        assert out.reached == bool(reached), t
        assert agent.stg_valid == bool(ast.stg_valid) and agent.stg_age == int(ast.stg_age) == out.stg_age, t
        np.testing.assert_allclose(agent.stg_xy, np.asarray(ast.stg_xy), atol=1e-5)
        np.testing.assert_allclose((out.rho, out.phi), tvenet.goal_polar(pose, ast.stg_xy), atol=1e-4)
        seen["reached"] += out.reached
        seen["held"] += not out.replanned
        seen["new_goal"] += out.new_goal
        seen["timeout"] += out.replanned and valid_before and age_before >= timeout and not out.reached
        # drive: stall for a while (to time out), else turn towards the short-term goal or step 0.2 m to it
        jitter = rng.uniform(-1e-3, 1e-3)
        if 8 <= t < 16:
            delta = np.array([0.0, 0.0, jitter])
        elif abs(out.phi) > 0.3:
            delta = np.array([0.0, 0.0, math.copysign(0.17, out.phi) + jitter])
        else:
            delta = np.array([min(0.2, out.rho) + jitter, 0.0, out.phi * 0.5])
    assert all(seen.values()), seen


def test_jetbot_motors_command_calibrated_motions():
    class Robot:
        def __init__(self):
            self.log = []

        def set_motors(self, left, right):
            self.log.append((left, right))

        def stop(self):
            self.log.append("stop")

    slept = []
    cal = MotionCalibration(forward_speed=0.4, forward_s=1.0, turn_speed=0.3, turn_s=0.2, settle_s=0.0)
    cal = cal.rescaled(measured_forward_m=0.2, measured_turn_deg=8.0)
    assert cal.forward_s == pytest.approx(1.25) and cal.turn_s == pytest.approx(0.25)
    robot = Robot()
    motors = JetbotMotors(cal, robot=robot, sleep=slept.append)
    for a in (0, 1, 2, 3):
        motors.execute(a)
    assert robot.log == [(0.4, 0.4), "stop", (-0.3, 0.3), "stop", (0.3, -0.3), "stop"]
    assert slept == [1.25, 0.0, 0.25, 0.0, 0.25, 0.0, 0.0]
    with pytest.raises(ValueError, match="invalid action"):
        motors.execute(7)
    robot.log.clear()
    with pytest.raises(CameraLost), SafetyStop(motors, log=lambda _m: None):
        raise CameraLost("no frame")
    assert robot.log == ["stop"]


def test_virtual_jetbot_moves_and_the_map_grows(tiny_export, agent, tmp_path):
    from scenes.config import GenConfig
    from scenes.generate import sample_spec, scene_seed
    from scenes.mjcf import write_scene
    from tvenet_jax.agents.base import MapConfig
    from tvenet_jax.deploy.record import Recorder
    from tvenet_jax.deploy.virtual import GroundTruthCoverage, VirtualJetbot

    cfg, _ = tiny_export
    gen = GenConfig(min_rooms=1, max_rooms=1, min_area=15.0, max_area=18.0, max_geoms=cfg.env.max_geoms)
    scene = write_scene(sample_spec(scene_seed("val", 0), "val", gen), tmp_path)
    agent.reset(seed=3)
    bot = VirtualJetbot(scene, agent.manifest["sim"], seed=0, noise_scale=0.0)
    assert bot.coverage is None  # without the agent's settings
    bot.coverage = GroundTruthCoverage(bot, MapConfig(map_size=160, ego_size=24))  # the tiny map cannot hold it
    explored, poses, covered, odometry = [], [], [], []

    class Tracking:
        def read(self, timeout_s=1.0):
            explored.append(agent.explored_cells())
            poses.append(bot.true_pose())
            odometry.append(bot.odometry())
            frame = bot.camera.read(timeout_s)
            covered.append(bot.coverage.area_m2())
            return frame

    rec = Recorder(tmp_path / "run")
    result = run_loop(agent, Tracking(), bot.motors, steps=6, recorder=rec, log=None, keep_outputs=True)
    rec.close()
    poses.append(bot.true_pose())
    assert result.reason == "done" and result.steps == 6 and bot.motors.stops >= 1
    assert explored[0] == 0 and explored[-1] > explored[1] > 0  # the map grows as the robot moves
    # ground-truth coverage: one observation per frame read, growing, within the room's floor
    area = [a for a, _ in covered]
    assert bot.coverage.observations == 6 and area == sorted(area) and 0.2 < area[0] < area[-1] < 18.0
    assert 0.0 < covered[-1][1] <= 1.0
    for out, before, after in zip(result.outputs, poses[:-1], poses[1:], strict=True):
        moved = frames.relative(before, after)
        if out.action == 0:  # FORWARD: 0.25 m ahead unless it hit something
            assert moved[0] == pytest.approx(0.25, abs=0.02) or bot.collisions > 0
        else:  # turns rotate 10 degrees in place
            sign = 1.0 if out.action == 1 else -1.0
            assert moved[2] == pytest.approx(sign * math.radians(10), abs=math.radians(1.5))
            assert np.hypot(*moved[:2]) < 0.02
    # The sim's measured odometry (`--odometry sensor` of train.deploy_check): without noise, the true motion of the
    # last action (none before the first).
    np.testing.assert_array_equal(odometry[0], 0.0)
    for odo, before, after in zip(odometry[1:], poses[:-2], poses[1:-1], strict=True):
        np.testing.assert_allclose(odo, frames.relative(before, after), atol=1e-4)
    # Odometry from the commanded motion tracks the noise-free robot.
    if bot.collisions == 0:  # the agent's last estimate is for the last frame, before the last action
        np.testing.assert_allclose(agent.pose, poses[-2], atol=0.03)
    assert len(list((tmp_path / "run" / "frames").glob("*.png"))) == 6
    assert len((tmp_path / "run" / "trajectory.jsonl").read_text().splitlines()) == 6


def test_virtual_robot_in_a_flat_bigger_than_the_exported_map_is_a_clear_error(tiny_export, capsys):
    from tvenet_jax.deploy.__main__ import main

    flat = Path(__file__).resolve().parents[1] / "scenes" / "examples" / "flat_a.xml"  # 9.1 x 7.1 m
    code = main(["--backend", "virtual", "--scene", str(flat), "--export", str(tiny_export[1]), "--steps", "1",
                 "--threads", "1"])
    err = capsys.readouterr().err
    cfg = tiny_export[0]
    assert code == 1 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert "flat_a.xml" in err and f"the export's map_size={cfg.maps.map_size}" in err, err
    # 208 cells hold the flat; the next size that training accepts with G = 32 is 224
    assert cfg.nets.global_policy.map_size == 32 and "--set maps.map_size=224" in err, err


def test_deploy_cli_sets_the_goal_rules(tiny_export, monkeypatch):
    """`--goal-point` / `--goal-until` reach the runtime's agent config (the export's otherwise)."""
    import tvenet_jax.deploy.__main__ as cli

    seen = []

    def devices(args, agent):
        seen.append(agent.config)
        raise ValueError("no devices in this test")

    monkeypatch.setattr(cli, "_devices", devices)
    argv = ["--backend", "jetbot", "--export", str(tiny_export[1]), "--steps", "1", "--threads", "1"]
    assert cli.main(argv) == 1 and cli.main(argv + ["--goal-point", "frontier", "--goal-until", "arrival"]) == 1
    assert (seen[0].goal_point, seen[0].goal_until) == ("centre", "period")
    assert (seen[1].goal_point, seen[1].goal_until) == ("frontier", "arrival")
