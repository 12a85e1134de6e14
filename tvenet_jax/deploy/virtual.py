"""A virtual Jetbot: the camera and motor interfaces of `hardware`, driven by the MuJoCo/JAX simulation.

One `JetbotEnv` episode in a scene file: `motors.execute(action)` runs the jitted single-env `step` (a motor
command is one discrete action), `camera.read()` returns the rendered RGB of the current pose. The simulator
(jax, mujoco) is imported when a `VirtualJetbot` is built, never at module import.

With a calibrated camera (`frames_camera`: a calibration file, scaled to the frames the runtime receives) the
renderer casts one ray per pixel of the model, so the frame is what the robot's own camera would deliver after
the runtime's centre crop and resize (`core.camera.network_camera`, the crop of `runtime.to_square`).
"""

from __future__ import annotations

import functools
import inspect
from pathlib import Path

import numpy as np

from tvenet_jax.core.camera import CameraModel, load_calibration
from tvenet_jax.core.frames import relative


def csi_frame_size() -> tuple[int, int]:
    """(width, height) of the frames `hardware.csi_pipeline()` delivers by default."""
    from tvenet_jax.deploy.hardware import csi_pipeline

    par = inspect.signature(csi_pipeline).parameters
    return int(par["width"].default), int(par["height"].default)


def frames_camera(calibration: str | Path, frame_size: str = "csi") -> CameraModel:
    """The camera model of the frames the runtime receives from a calibrated camera.

    calibration: a calibration file (`core.camera.load_calibration`); frame_size: 'csi' (the CSI pipeline's
    output, `csi_frame_size()`: the capture is scaled to it, aspect not kept), 'native' (frames at the
    calibration's own size, e.g. a USB camera) or 'WxH'.
    """
    cam = load_calibration(calibration)
    if frame_size == "native":
        return cam
    if frame_size == "csi":
        w, h = csi_frame_size()
    else:
        try:
            w, h = (int(v) for v in frame_size.lower().split("x"))
        except ValueError:
            raise ValueError(f"frame size {frame_size!r}: use 'csi', 'native' or WxH, e.g. 224x224") from None
        if w < 1 or h < 1:
            raise ValueError(f"frame size {frame_size!r}: width and height must be >= 1")
    return cam.scaled(w, h)


class VirtualCamera:
    def __init__(self, bot: VirtualJetbot):
        self.bot = bot

    def read(self, timeout_s: float = 1.0) -> np.ndarray | None:
        del timeout_s  # a rendered frame is always there
        if self.bot.coverage is not None:
            self.bot.coverage.observe()
        return self.bot.frame()

    def close(self) -> None:
        pass


class VirtualMotors:
    """Executes actions in the simulation; counts stop() calls (the simulated robot never coasts)."""

    def __init__(self, bot: VirtualJetbot):
        self.bot = bot
        self.stops = 0
        self.actions: list[int] = []

    def execute(self, action: int) -> None:
        self.actions.append(int(action))
        self.bot.apply(int(action))

    def stop(self) -> None:
        self.stops += 1

    def close(self) -> None:
        self.stop()


@functools.lru_cache(maxsize=8)
def _sim_programs(cfg):
    """(env, jitted step, reset, reset_to) of one EnvConfig, shared by every VirtualJetbot built with it (a scene
    is an argument of the programs, so the episodes of a session compile them once)."""
    import jax

    from tvenet_jax.sim.env import JetbotEnv

    env = JetbotEnv(cfg)
    return env, jax.jit(env.step), jax.jit(env.reset), jax.jit(env.reset_to)


@functools.lru_cache(maxsize=8)
def _coverage_programs(maps, cam_forward: float, far: float):
    """Jitted (labels(params), observe(map_state, params, state), area(map_state, labels)) of one map layout."""
    import jax

    from tvenet_jax.agents import base
    from tvenet_jax.maps.metrics import coverage

    def observe(ms, params, state):
        return base.update_ground_truth(maps, ms, params, state, base.gt_ego_map(maps, state, cam_forward, far))

    return (jax.jit(lambda params: base.gt_labels(maps, params)), jax.jit(observe),
            jax.jit(lambda ms, labels: coverage(ms.seen_gt, labels, maps.res)))


class GroundTruthCoverage:
    """The floor area the robot's camera has seen, measured as `train.evaluate`'s coverage_m2: every observation
    (one per frame the runtime reads) projects the true depth image at the true pose into a ground-truth seen map
    in `maps` (the agent's map layout, centred on the scene); the area is that map's ground-truth free cells."""

    def __init__(self, bot: VirtualJetbot, maps):
        import jax

        from tvenet_jax.agents import base

        self.bot = bot
        self._params = jax.device_put(bot.params)
        labels, self._observe, self._area = _coverage_programs(maps, float(bot.cfg.robot.cam_forward),
                                                                float(bot.cfg.far))
        self._labels = labels(self._params)
        self._ms = base.init_map_state(maps, self._params, bot.state)
        self.observations = 0

    def observe(self) -> None:
        self._ms = self._observe(self._ms, self._params, self.bot.state)
        self.observations += 1

    def area_m2(self) -> tuple[float, float]:
        """(seen free area m2, its fraction of the scene's free area)."""
        area, ratio = self._area(self._ms, self._labels)
        return float(area), float(ratio)


class VirtualJetbot:
    """A simulated Jetbot in `scene` (MJCF path).

    sim: the EnvConfig as a dict (`manifest.json["sim"]`, so images and camera match the exported
    networks); None uses `EnvConfig()` with `image_size`. noise_scale scales the LoCoBot actuation/odometry
    noise; seed picks the spawn point and noise; start_pose (x, y, yaw) world pose overrides the random spawn;
    camera: the model of the robot camera's frames (`frames_camera`), replacing the sim config's camera;
    latency_frames: the camera delivers the frame of that many actions ago (the env's camera lag,
    `JetbotEnv._lagged`: a lagging camera pipeline); the sim config's `sensor` settings apply to the frames as
    in training; agent: the exported agent's settings (`RobotAgent.config`), whose map must hold the scene
    (checked before anything compiles); with it, `coverage` (a `GroundTruthCoverage` in the agent's map layout)
    measures the floor the camera has seen, else it is None.
    """

    def __init__(
        self,
        scene: str | Path,
        sim: dict | None = None,
        seed: int = 0,
        noise_scale: float = 1.0,
        start_pose=None,
        image_size: int | None = None,
        camera: CameraModel | None = None,
        latency_frames: int = 0,
        agent=None,
    ):
        import dataclasses

        import jax

        from tvenet_jax.sim import actuation, spawn
        from tvenet_jax.sim.batch import make_params
        from tvenet_jax.sim.env import EnvConfig
        from tvenet_jax.sim.scene_loader import load_scene
        from tvenet_jax.training.config import from_dict

        path = Path(scene)
        if not path.is_file():
            raise FileNotFoundError(
                f"--scene {path}: file not found; pass an MJCF scene (e.g. "
                "scenes/examples/studio.xml or one written by `python -m scenes.generate`)"
            )
        cfg = from_dict(EnvConfig, sim, "manifest.json[sim]") if sim else EnvConfig()
        if image_size:
            cfg = dataclasses.replace(cfg, image_size=int(image_size))
        if camera is not None:
            cfg = dataclasses.replace(cfg, camera=camera)
        self.cfg = cfg
        # a bad scene fails before any compile; one scene: the triangle table that holds its meshes (if any)
        loaded = load_scene(path, capacity=cfg.max_geoms, robot=cfg.robot, triangles=None)
        if agent is not None:
            from tvenet_jax.training.scene_set import check_map_holds, map_multiple

            check_map_holds([loaded], agent.maps.map_size, agent.maps.res, map_multiple(agent.global_map_size),
                            what="the export's map_size",
                            fix="train and export with --set maps.map_size={n} for this scene, or use a smaller one")
        self.env, self._step, reset, reset_to = _sim_programs(cfg)
        self.params = make_params(loaded, cfg, noise=actuation.locobot_noise(noise_scale), seed=seed)
        self._jax = jax
        key = jax.random.key(seed)
        if start_pose is None:
            self.state = reset(self.params, key)
        else:
            spawn.check_pose(loaded, start_pose, cfg.robot.radius)
            k_app, k_ep = jax.random.split(key)
            appearance = self.env.sample_appearance(self.params, k_app)
            self.state = reset_to(self.params, k_ep, np.asarray(start_pose, np.float32), appearance)
        # Compile the step now (the result is discarded: the state is functional), so that the first motor
        # command takes as long as the others and the motion watchdog does not see the compilation.
        jax.block_until_ready(self._step(self.params, self.state, np.int32(0)))
        self.start_pose = np.asarray(self.state.pose, np.float64)
        self.collisions = 0
        if latency_frames < 0:
            raise ValueError(f"latency_frames={latency_frames}: must be >= 0")
        self._frames = [np.asarray(self.state.obs.rgb)] * (int(latency_frames) + 1)  # oldest first
        self.coverage = GroundTruthCoverage(self, agent.maps) if agent is not None else None
        self.camera = VirtualCamera(self)
        self.motors = VirtualMotors(self)

    def frame(self) -> np.ndarray:
        return self._frames[0]

    def apply(self, action: int) -> None:
        self.state = self._step(self.params, self.state, np.int32(action))
        self.collisions += int(bool(self.state.collided))
        self._frames = self._frames[1:] + [np.asarray(self.state.obs.rgb)]

    def odometry(self) -> np.ndarray:
        """float64[3] body-frame motion of the last action as the sim's odometry measured it (the LoCoBot noise
        model; what the JAX agent receives in training and evaluation): `deploy.loop.run_loop`'s `odometry`."""
        return np.asarray(self.state.obs.odom_delta, np.float64)

    def world_pose(self) -> np.ndarray:
        return np.asarray(self.state.pose, np.float64)

    def true_pose(self) -> np.ndarray:
        """True pose in the runtime's map frame (start at the origin, yaw 0)."""
        return relative(self.start_pose, self.world_pose())
