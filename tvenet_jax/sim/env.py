"""The exploration environment: a Jetbot in an apartment, stepped by MJX and rendered by the JAX ray caster.

Functional, explicit-parameter API (Gymnax/Craftax style):

    env = JetbotEnv(EnvConfig())
    state = env.reset(params, key)
    state = env.step(params, state, action)

`params` (EnvParams) holds everything that differs between scenes and episodes' randomisation ranges; it is a
pytree, so a batch of different apartments is `jax.vmap(env.step)(params, state, action)` in one compiled program.
`EnvConfig` holds what fixes shapes (image size, geom capacity, physics slots) and is static.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import flax.struct
import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from tvenet_jax.constants import FORWARD, FORWARD_STEP_M, NUM_ACTIONS, STOP, TURN_LEFT, TURN_RIGHT, TURN_STEP_RAD
from tvenet_jax.core.camera import CameraModel, network_camera, sim_ray_table
from tvenet_jax.maps.frames import compose, relative, wrap_angle
from tvenet_jax.render import render_view
from tvenet_jax.render.raycast import Lights, RenderOut, yaw_camera_rot
from tvenet_jax.sim import actuation
from tvenet_jax.sim import sensor as sensing
from tvenet_jax.sim.geoms import SceneGeoms
from tvenet_jax.sim.jetbot import JetbotConfig
from tvenet_jax.sim.mjx_import import mjx
from tvenet_jax.sim.physics import PhysicsConfig, SlotParams, build_template, with_slots
from tvenet_jax.sim.sensor import SensorConfig, SensorParams


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """Static environment settings."""

    image_size: int = 128
    max_geoms: int = 160
    max_triangles: int = 0  # triangle capacity of the mesh geoms' table (SceneGeoms.mesh); 0: scenes without meshes
    spawn_points: int = 512
    far: float = 10.0
    render_chunk: int = 32
    physics: PhysicsConfig = PhysicsConfig()
    robot: JetbotConfig = JetbotConfig()
    # Renderer (tvenet_jax.render): "fast" (column method, render/fast.py) or "reference" (raycast.py); outputs
    # "rgb_depth_seg" (all), "depth_seg" (no shading) or "rgb_depth" (no segmentation; zeros where not rendered).
    render_method: str = "fast"
    render_outputs: str = "rgb_depth_seg"
    # How the fast renderer finds a pinhole view's nearest box/cylinder hits: "auto" (a Pallas kernel on a CUDA GPU
    # that is the only device; XLA elsewhere and with several devices, which shard the envs), "xla" or "pallas"
    # (render/nearest_kernel.py; interpreted off a GPU). Same pictures; the kernel renders 1.5x faster on an H100.
    render_kernel: str = "auto"
    # The fast renderer's shading (Gouraud vertices, texture, lighting): "auto" (one Pallas kernel,
    # render/shading_kernel.py, as for render_kernel), "xla" or "pallas" (interpreted off a GPU). Pictures within
    # 1/255; with both kernels the render runs 1.76x faster on an H100 than with the nearest-hit kernel alone.
    shade_kernel: str = "auto"
    # Camera (core.camera.CameraModel) of the frames the robot runtime receives, e.g.
    # `load_calibration(path).scaled(224, 224)` for the CSI pipeline's 224x224 frames. The renderer casts one ray
    # per pixel of the image_size network input made from them (the runtime's centre square crop and resize), and
    # the ground-truth ego map back-projects depth through the same rays (Appearance.rays). Default "ideal": the
    # square pinhole of robot.hfov_deg (RandomizationParams.hfov jitters it; it does not apply to a calibration).
    camera: CameraModel = CameraModel()
    # Sensor realism (sim/sensor.py): per-episode ranges of exposure, white balance, noise, JPEG quantisation and
    # motion blur applied to the rendered RGB (not to depth / segmentation); all 0 (the default) = off, no cost.
    sensor: SensorConfig = SensorConfig()


@flax.struct.dataclass
class RandomizationParams:
    """Domain randomisation ranges (0 disables each). Per episode: light intensity ×U(1±light), per-geom colour
    ×U(1±color) per channel, camera height ±cam_height m, horizontal FOV ±hfov rad."""

    light: jnp.ndarray
    color: jnp.ndarray
    cam_height: jnp.ndarray
    hfov: jnp.ndarray


def no_randomization() -> RandomizationParams:
    z = np.float32(0.0)
    return RandomizationParams(light=z, color=z, cam_height=z, hfov=z)


def default_randomization() -> RandomizationParams:
    return RandomizationParams(
        light=np.float32(0.3), color=np.float32(0.15), cam_height=np.float32(0.02), hfov=np.float32(math.radians(5.0))
    )


@flax.struct.dataclass
class EnvParams:
    """Per-scene parameters (one env; a batch has a leading axis on every leaf).

    geoms: SceneGeoms (capacity G); lights: Lights; slots: SlotParams of the physics template;
    spawn_xy: float32[K, 2] reachable spawn positions (first spawn_count valid); spawn_count: int32;
    noise: actuation.NoiseParams; randomization: RandomizationParams; center: float32[2] apartment centre (the
    allocentric map is centred on it).
    """

    geoms: SceneGeoms
    lights: Lights
    slots: SlotParams
    spawn_xy: jnp.ndarray
    spawn_count: jnp.ndarray
    noise: actuation.NoiseParams
    randomization: RandomizationParams
    center: jnp.ndarray


@flax.struct.dataclass
class Appearance:
    """Per-episode randomised appearance: rgb_scale float32[G, 3] (float32[G + T // 32, 3] with a triangle table:
    one row per mesh geom after the primitive slots), light_scale float32, cam_height float32 (m),
    hfov float32 (rad); rays float32[S, S, 3] the body-frame ray table of a calibrated camera (`EnvConfig.camera`),
    a float32[1] placeholder for the ideal pinhole (whose rays come from hfov; not zero-size, which checkpoints
    cannot hold); sensor: the episode's sensor effects
    (`EnvConfig.sensor`; identity when off)."""

    rgb_scale: jnp.ndarray
    light_scale: jnp.ndarray
    cam_height: jnp.ndarray
    hfov: jnp.ndarray
    rays: jnp.ndarray
    sensor: SensorParams

    @property
    def ray_table(self):
        """The ray table for `render_view` / `ego_map_from_depth` (`rays=`), None for the ideal pinhole."""
        return self.rays if self.rays.shape[-1] == 3 else None  # float32[..., 1]: the placeholder


@flax.struct.dataclass
class Observation:
    """What the robot senses: rgb uint8[S, S, 3]; depth float32[S, S] (planar, ground truth only); seg int32[S, S]
    (semantic classes, for the Aux task); odom_delta float32[3] noisy body-frame motion of the last step."""

    rgb: jnp.ndarray
    depth: jnp.ndarray
    seg: jnp.ndarray
    odom_delta: jnp.ndarray


@flax.struct.dataclass
class CameraLag:
    """The camera's lag (`SensorConfig.latency_frames` L > 0): frames, an Observation whose leaves have a leading
    axis L, the last L rendered observations (oldest first), and poses float32[L, 3] the true poses they were taken
    at; lag int32 in 0..L, this episode's delay in steps; seen_pose float32[3] the true pose of the picture the agent
    now has (ground-truth bookkeeping registers it there)."""

    frames: Observation
    poses: jnp.ndarray
    lag: jnp.ndarray
    seen_pose: jnp.ndarray


@flax.struct.dataclass
class EnvState:
    """qpos float32[nq] of the template model; pose float32[3] true (x, y, yaw), for ground truth and metrics only;
    odom_pose float32[3] the pose integrated from noisy odometry; obs Observation; collided bool (the last step was a
    forward move blocked by something); t int32 steps since reset; key PRNG key; appearance Appearance; camera_lag
    CameraLag when the sensor lags (`obs` is then the picture of `lag` steps ago with the current odometry), else
    None."""

    qpos: jnp.ndarray
    pose: jnp.ndarray
    odom_pose: jnp.ndarray
    obs: Observation
    collided: jnp.ndarray
    t: jnp.ndarray
    key: jnp.ndarray
    appearance: Appearance
    camera_lag: Any = None

    @property
    def view_pose(self):
        """float32[3] the true pose at which `obs`'s picture was taken (`pose` unless the camera lags)."""
        return self.pose if self.camera_lag is None else self.camera_lag.seen_pose


_SENSOR_STREAM = 0x5E  # sensor randomness is folded off the env keys, so the other streams stay as they were
_LAG_STREAM = 0x1A6


class JetbotEnv:
    """Holds the static config, the physics template and its calibration; all methods are pure in their args."""

    def __init__(self, cfg: EnvConfig = EnvConfig()):
        self.cfg = cfg
        self.mj_template, self.slot_ids = build_template(cfg.physics, cfg.robot)
        self.mjx_template = mjx.put_model(self.mj_template)
        self.duration = cfg.physics.timestep * cfg.physics.substeps
        self.gain = self._calibrate()
        self.rays = sim_ray_table(cfg.camera, cfg.image_size)  # None (ideal pinhole) or float32[S, S, 3]

    # -- physics -------------------------------------------------------------------------------------------
    def _controls(self, qpos, twist_body, wheels):
        yaw = qpos[2]
        c, s = jnp.cos(yaw), jnp.sin(yaw)
        vx = c * twist_body[0] - s * twist_body[1]
        vy = s * twist_body[0] + c * twist_body[1]
        return jnp.stack([vx, vy, twist_body[2], wheels[0], wheels[1]])

    def _calibrate(self) -> np.ndarray:
        """Servo lag and force limits make a constant command fall short (or overshoot); measure the free-space
        motion of the nominal FORWARD and TURN commands once in C MuJoCo and scale the commands to match."""
        m = self.mj_template
        d = mujoco.MjData(m)
        nominal = np.array([FORWARD_STEP_M, FORWARD_STEP_M, TURN_STEP_RAD]) / self.duration
        gain = np.ones(3, np.float32)
        for axis in range(3):
            mujoco.mj_resetData(m, d)
            twist = np.zeros(3)
            twist[axis] = nominal[axis]
            for _ in range(self.cfg.physics.substeps):
                d.ctrl[:3] = np.asarray(self._controls(jnp.asarray(d.qpos), jnp.asarray(twist), jnp.zeros(2)))[:3]
                mujoco.mj_step(m, d)
            gain[axis] = nominal[axis] * self.duration / d.qpos[axis]
        return gain

    @jax.named_scope("physics")  # names its ops in profiles (bench.trace_top)
    def _physics(self, params: EnvParams, qpos, delta):
        """Run the substeps realising body-frame motion `delta`; returns new qpos and the closest contact distance."""
        cfg = self.cfg
        model = with_slots(self.mjx_template, self.slot_ids, params.slots)
        wheels = actuation.wheel_speeds(delta, self.duration, cfg.robot.wheel_radius, cfg.robot.wheel_base)
        twist = actuation.chassis_twist(wheels, delta[1] / self.duration, cfg.robot.wheel_radius, cfg.robot.wheel_base)
        twist = twist * self.gain
        data = mjx.make_data(model).replace(qpos=qpos)

        def substep(data, _):
            data = data.replace(ctrl=self._controls(data.qpos, twist, wheels))
            data = mjx.step(model, data)
            dist = jnp.min(data._impl.contact.dist, initial=jnp.inf)
            return data, dist

        data, dists = jax.lax.scan(substep, data, None, length=cfg.physics.substeps)
        return data.qpos, jnp.min(dists)

    # -- rendering ----------------------------------------------------------------------------------------
    def camera(self, pose, appearance: Appearance):
        """World camera position float32[3] and rotation float32[3, 3] of the robot at `pose`."""
        fwd = self.cfg.robot.cam_forward
        pos = jnp.stack([pose[0] + fwd * jnp.cos(pose[2]), pose[1] + fwd * jnp.sin(pose[2]), appearance.cam_height])
        return pos, yaw_camera_rot(pose[2])

    @jax.named_scope("render")  # names its ops in profiles (bench.trace_top)
    def render(self, params: EnvParams, pose, appearance: Appearance, outputs: str | None = None) -> RenderOut:
        """One view from `pose`; `outputs` overrides `EnvConfig.render_outputs` (e.g. "depth_seg")."""
        lights = params.lights.replace(diffuse=params.lights.diffuse * appearance.light_scale)
        pos, rot = self.camera(pose, appearance)
        return render_view(
            params.geoms,
            lights,
            pos,
            rot,
            appearance.hfov,
            size=self.cfg.image_size,
            far=self.cfg.far,
            chunk=self.cfg.render_chunk,
            rgb_scale=appearance.rgb_scale,
            method=self.cfg.render_method,
            outputs=outputs or self.cfg.render_outputs,
            kernel=self.cfg.render_kernel,
            shade_kernel=self.cfg.shade_kernel,
            rays=appearance.ray_table,
        )

    def _observe(self, params, pose, appearance, odom_delta, key=None, action=None) -> Observation:
        out = self.render(params, pose, appearance)
        rgb = out.rgb
        if self.cfg.sensor.photometric:  # static: nothing is traced when off
            rgb = self._sense(out, appearance, key, action)
        return Observation(rgb=rgb, depth=out.depth, seg=out.seg, odom_delta=odom_delta)

    def _sense(self, out: RenderOut, appearance: Appearance, key, action):
        """The sensor chain (`sensor.apply`) on a rendered frame; motion blur follows the commanded motion of
        `action` (None: the robot stood still, as at reset)."""
        s = self.cfg.image_size
        if self.cfg.camera.is_ideal:
            fx, c = (s / 2.0) / jnp.tan(appearance.hfov / 2.0), s / 2.0 - 0.5
            fx, cx, cy = fx, c, c
        else:
            net = network_camera(self.cfg.camera, s)
            fx, cx, cy = net.fx, net.cx, net.cy
        if action is None:
            fwd, turn = 0.0, 0.0
        else:
            fwd = jnp.where(action == FORWARD, FORWARD_STEP_M, 0.0)
            turn = jnp.where(action == TURN_LEFT, TURN_STEP_RAD, jnp.where(action == TURN_RIGHT, -TURN_STEP_RAD, 0.0))
        return sensing.apply(key, out.rgb, out.depth, appearance.sensor, fwd, turn, fx, cx, cy)

    # -- API ----------------------------------------------------------------------------------------------
    def sample_appearance(self, params: EnvParams, key) -> Appearance:
        k1, k2, k3, k4 = jax.random.split(key, 4)
        dr = params.randomization
        g = params.geoms.capacity
        u = lambda k, shape=(): jax.random.uniform(k, shape, minval=-1.0, maxval=1.0)  # noqa: E731
        rgb_scale = 1.0 + dr.color * u(k1, (g, 3))
        if params.geoms.mesh is not None:  # one row per mesh geom after the primitive slots (render.mesh)
            owners = params.geoms.mesh.max_owners
            rgb_scale = jnp.concatenate([rgb_scale, 1.0 + dr.color * u(jax.random.fold_in(k1, 1), (owners, 3))])
        return Appearance(
            rgb_scale=rgb_scale,
            light_scale=1.0 + dr.light * u(k2),
            cam_height=self.cfg.robot.cam_height + dr.cam_height * u(k3),
            hfov=jnp.float32(math.radians(self.cfg.robot.hfov_deg)) + dr.hfov * u(k4),
            rays=jnp.zeros((1,), jnp.float32) if self.rays is None else jnp.asarray(self.rays),
            sensor=sensing.sample_params(self.cfg.sensor, jax.random.fold_in(key, _SENSOR_STREAM)),
        )

    def reset(self, params: EnvParams, key) -> EnvState:
        """New episode: a random reachable spawn point, random heading, fresh appearance."""
        key, k_spawn, k_yaw, k_app = jax.random.split(key, 4)
        i = jax.random.randint(k_spawn, (), 0, jnp.maximum(params.spawn_count, 1))
        yaw = jax.random.uniform(k_yaw, (), minval=-jnp.pi, maxval=jnp.pi)
        return self.reset_to(
            params, key, jnp.concatenate([params.spawn_xy[i], yaw[None]]), self.sample_appearance(params, k_app)
        )

    def reset_to(self, params: EnvParams, key, pose, appearance: Appearance) -> EnvState:
        """Episode from a given start pose (x, y, yaw) — validate host-side poses with `spawn.check_pose`."""
        pose = jnp.asarray(pose, jnp.float32)
        qpos = jnp.zeros(self.mj_template.nq, jnp.float32).at[:3].set(pose)
        obs = self._observe(
            params, pose, appearance, jnp.zeros(3, jnp.float32), key=jax.random.fold_in(key, _SENSOR_STREAM)
        )
        lag, n = None, int(self.cfg.sensor.latency_frames)
        if n:  # the frames before the first one are the first one
            frames = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n,) + x.shape), obs)
            d = jax.random.randint(jax.random.fold_in(key, _LAG_STREAM), (), 0, n + 1)
            lag = CameraLag(frames=frames, poses=jnp.broadcast_to(pose, (n, 3)), lag=d, seen_pose=pose)
        return EnvState(
            qpos=qpos,
            pose=pose,
            odom_pose=pose,
            obs=obs,
            collided=jnp.bool_(False),
            t=jnp.int32(0),
            key=key,
            appearance=appearance,
            camera_lag=lag,
        )

    @staticmethod
    def _lagged(lag: CameraLag | None, new: Observation, pose) -> tuple[Observation, CameraLag | None]:
        """The observation the agent gets after a step to true `pose`: the picture of `lag.lag` steps ago with the
        newest odometry."""
        if lag is None:
            return new, None
        frames = jax.tree_util.tree_map(lambda past, x: jnp.concatenate([past, x[None]]), lag.frames, new)
        poses = jnp.concatenate([lag.poses, pose[None]])
        i = poses.shape[0] - 1 - lag.lag
        seen = jax.tree_util.tree_map(lambda f: f[i], frames)
        rest = jax.tree_util.tree_map(lambda f: f[1:], frames)
        return seen.replace(odom_delta=new.odom_delta), lag.replace(frames=rest, poses=poses[1:], seen_pose=poses[i])

    def step(self, params: EnvParams, state: EnvState, action) -> EnvState:
        """Execute one discrete action through the physics, then sense. Invalid ids must be caught by the caller
        (`check_action`); inside jit they are clipped."""
        action = jnp.clip(jnp.asarray(action, jnp.int32), 0, NUM_ACTIONS - 1)
        key, k_act, k_odom = jax.random.split(state.key, 3)
        delta = actuation.noisy_delta(k_act, action, params.noise)
        qpos, min_dist = self._physics(params, state.qpos, delta)
        pose = jnp.stack([qpos[0], qpos[1], wrap_angle(qpos[2])])
        qpos = qpos.at[2].set(pose[2])
        true_delta = relative(state.pose, pose)
        odom_delta = actuation.odometry(k_odom, true_delta, params.noise, action != STOP)
        odom_pose = compose(state.odom_pose, odom_delta)
        # A collision is a blocked forward move (less than half the commanded distance achieved while touching):
        # turning away from a wall in contact with it is not one.
        blocked = (action == FORWARD) & (true_delta[0] < 0.5 * delta[0])
        collided = blocked & (min_dist < 2.0 * self.cfg.robot.contact_margin)
        obs = self._observe(
            params, pose, state.appearance, odom_delta, key=jax.random.fold_in(key, _SENSOR_STREAM), action=action
        )
        obs, lag = self._lagged(state.camera_lag, obs, pose)
        return state.replace(
            qpos=qpos, pose=pose, odom_pose=odom_pose, obs=obs, collided=collided, t=state.t + 1, key=key,
            camera_lag=lag,
        )


def check_action(action) -> None:
    """Host-side validation of action ids (inside jit they cannot raise)."""
    a = np.asarray(action)
    if a.dtype.kind not in "iu" or np.any(a < 0) or np.any(a >= NUM_ACTIONS):
        raise ValueError(
            f"invalid action {a.tolist()}: actions are integers FORWARD=0, TURN_LEFT=1, TURN_RIGHT=2, STOP=3"
        )
