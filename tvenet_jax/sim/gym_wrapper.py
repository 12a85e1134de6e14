"""A Gymnasium view of one Jetbot env: one apartment, numpy observations, coverage reward.

    from tvenet_jax.sim.gym_wrapper import JetbotGymEnv, register_envs
    env = JetbotGymEnv("data/scenes/train/train_00000.xml")  # or JetbotGymEnv(scene_index=0, split="train")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(0)  # FORWARD

    register_envs()  # then gymnasium.make("TVENetJetbot-v0", scene=...)

The reward of a step is the ground-truth free area (m²) that became "seen" (OccAnt/ANS coverage: cells of
the allocentric ground truth labelled FREE that fall into the explored channel of the ground-truth ego map,
registered with the true pose), minus `collision_penalty` when the step hit something. STOP ends the episode
(terminated); `max_episode_steps` truncates it. Training uses the batched JAX API (`JetbotEnv` + vmap); this
wrapper is for single-env tools, baselines and debugging.
"""

from __future__ import annotations

import functools
import math
import tempfile
from pathlib import Path
from typing import Any

import flax.struct
import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces

from tvenet_jax.constants import MAP_RES_M, NUM_ACTIONS, STOP
from tvenet_jax.maps.frames import EgoGeometry, MapGeometry
from tvenet_jax.maps.ground_truth import allocentric_gt, ego_map_from_depth, update_seen
from tvenet_jax.maps.metrics import coverage
from tvenet_jax.sim import actuation
from tvenet_jax.sim.batch import make_params
from tvenet_jax.sim.env import EnvConfig, EnvParams, EnvState, JetbotEnv, RandomizationParams, check_action
from tvenet_jax.sim.scene_loader import LoadedScene, load_scene
from tvenet_jax.sim.spawn import check_pose

ENV_ID = "TVENetJetbot-v0"
_MAP_MARGIN_M = 1.0  # room around the apartment in the coverage map


@flax.struct.dataclass
class Episode:
    """Device-side episode state: env EnvState; seen bool[M, M] ground-truth cells seen so far; covered
    float32 m² of ground-truth free area seen so far."""

    env: EnvState
    seen: jnp.ndarray
    covered: jnp.ndarray


@flax.struct.dataclass
class StepOut:
    """What crosses to the host each step: rgb uint8[S, S, 3], depth float32[S, S], odom_delta float32[3],
    pose / odom_pose float32[3], collided bool, new_area float32 (m²), covered float32 (m²), t int32."""

    rgb: jnp.ndarray
    depth: jnp.ndarray
    odom_delta: jnp.ndarray
    pose: jnp.ndarray
    odom_pose: jnp.ndarray
    collided: jnp.ndarray
    new_area: jnp.ndarray
    covered: jnp.ndarray
    t: jnp.ndarray


def coverage_map_geometry(scene: LoadedScene, ego: EgoGeometry, size: int | None = None) -> MapGeometry:
    """The allocentric map centred on the apartment; `size` None picks the apartment plus a 1 m margin (and at
    least the registration window of `ego`)."""
    if size is None:
        x0, y0, x1, y1 = scene.bounds
        half = 0.5 * max(x1 - x0, y1 - y0) + _MAP_MARGIN_M
        size = max(ego.window, 2 * math.ceil(half / MAP_RES_M))
    if size < ego.window:
        raise ValueError(
            f"map_size={size} is below the registration window {ego.window} of the ego map; use >= it"
        )
    return MapGeometry.centered(size, MAP_RES_M, scene.center)


def _load_generated(index: int, split: str, cfg: EnvConfig) -> LoadedScene:
    from scenes.config import GenConfig
    from scenes.generate import sample_spec, scene_seed
    from scenes.mjcf import write_scene

    spec = sample_spec(scene_seed(split, index), split, GenConfig(max_geoms=cfg.max_geoms))
    with tempfile.TemporaryDirectory(prefix="tvenet_scene_") as tmp:
        # The compiled model holds the textures, so the files are not needed after loading.
        return load_scene(write_scene(spec, tmp), capacity=cfg.max_geoms, robot=cfg.robot, triangles=cfg.max_triangles)


class SimKey:
    """A JetbotEnv as a jit static argument, hashed and compared by its config: envs built from equal configs
    are interchangeable (the physics template and its calibration are deterministic in the config), so every
    wrapper with the same config and scene map reuses one compiled reset/step — the MJX step alone takes tens
    of seconds to compile."""

    def __init__(self, sim: JetbotEnv):
        self.sim = sim

    def __hash__(self) -> int:
        return hash(self.sim.cfg)

    def __eq__(self, other) -> bool:
        return isinstance(other, SimKey) and other.sim.cfg == self.sim.cfg


def _observe(
    state: EnvState, gt, seen, covered_before, *, sim: JetbotEnv, mapg: MapGeometry, ego: EgoGeometry
):
    cfg = sim.cfg
    ego_gt = ego_map_from_depth(
        state.obs.depth,
        math.radians(cfg.robot.hfov_deg),
        state.appearance.cam_height,
        cfg.robot.cam_forward,
        ego,
        far=cfg.far,
        rays=state.appearance.ray_table,  # a calibrated camera's rays (EnvConfig.camera)
    )
    seen = update_seen(seen, ego_gt, state.pose, mapg, ego)
    covered, _ = coverage(seen, gt, mapg.res)
    out = StepOut(
        rgb=state.obs.rgb,
        depth=jnp.clip(state.obs.depth, 0.0, cfg.far),
        odom_delta=state.obs.odom_delta,
        pose=state.pose,
        odom_pose=state.odom_pose,
        collided=state.collided,
        new_area=covered - covered_before,
        covered=covered,
        t=state.t,
    )
    return Episode(env=state, seen=seen, covered=covered), out


@functools.partial(jax.jit, static_argnames=("sim", "mapg", "ego"))
def reset_episode(
    params: EnvParams, gt, key, pose, use_pose, *, sim: SimKey, mapg: MapGeometry, ego: EgoGeometry
):
    """(Episode, StepOut) of a new episode; the start pose is `pose` float32[3] where `use_pose`, else sampled
    like `JetbotEnv.reset`. gt: uint8[M, M] ground-truth labels of the scene on `mapg`."""
    # The sampled episode's own render is dead code (only its pose, key and appearance are used), so XLA drops
    # it; without `use_pose` the episode is exactly `sim.reset(params, key)`.
    env = sim.sim
    sampled = env.reset(params, key)
    pose = jnp.where(use_pose, pose, sampled.pose)
    state = env.reset_to(params, sampled.key, pose, sampled.appearance)
    seen = jnp.zeros((mapg.size, mapg.size), bool)
    return _observe(state, gt, seen, jnp.float32(0.0), sim=env, mapg=mapg, ego=ego)


@functools.partial(jax.jit, static_argnames=("sim", "mapg", "ego"))
def step_episode(
    params: EnvParams, gt, episode: Episode, action, *, sim: SimKey, mapg: MapGeometry, ego: EgoGeometry
):
    """(Episode, StepOut) after one action (int32 scalar, validated by the caller)."""
    state = sim.sim.step(params, episode.env, action)
    return _observe(state, gt, episode.seen, episode.covered, sim=sim.sim, mapg=mapg, ego=ego)


_gt_labels = jax.jit(allocentric_gt, static_argnames=("mapg",))


class JetbotGymEnv(gymnasium.Env):
    """One Jetbot env over one scene, with the Gymnasium API (see the module docstring).

    Args:
        scene: path of a scene MJCF; or None and give `scene_index`.
        scene_index: index of a generated apartment of `split` (the scene that `python -m scenes.generate`
            writes as `<split>_<index>`); it is generated into a temporary folder.
        split: split of `scene_index`.
        cfg: static env settings (image size, capacities, physics); wrappers with equal configs and scene
            maps share their compiled reset/step.
        noise: actuation/odometry noise (LoCoBot model at scale 1 by default).
        randomization: domain randomisation (off by default); its `hfov` range must be 0 because the reward
            back-projects depth with the nominal field of view.
        max_episode_steps: episodes are truncated after this many steps.
        collision_penalty: subtracted from the reward (m²) on a step that hits something.
        map_size: cells of the coverage map (None: fit the apartment).
        render_mode: None or "rgb_array".

    Observations: rgb uint8[S, S, 3], depth float32[S, S] (planar metres, `cfg.far` where nothing is hit)
    and odom_delta float32[3] (noisy body-frame motion of the last step). `info` holds the true `pose`
    (x, y, yaw), `odom_pose`, `collided`, `new_area_m2`, `coverage_m2` and `t`.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        scene: str | Path | None = None,
        *,
        scene_index: int | None = None,
        split: str = "train",
        cfg: EnvConfig | None = None,
        noise: actuation.NoiseParams | None = None,
        randomization: RandomizationParams | None = None,
        max_episode_steps: int = 500,
        collision_penalty: float = 0.05,
        map_size: int | None = None,
        render_mode: str | None = None,
    ):
        cfg = EnvConfig() if cfg is None else cfg
        if (scene is None) == (scene_index is None):
            raise ValueError(
                "give exactly one of `scene` (an MJCF path) and `scene_index` (a generated scene)"
            )
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode={render_mode!r} is not supported; use None or 'rgb_array'")
        if int(max_episode_steps) != max_episode_steps or max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be a positive int, got {max_episode_steps!r}")
        if randomization is not None and float(np.asarray(randomization.hfov)) != 0.0:
            raise ValueError(
                "randomization.hfov must be 0 for JetbotGymEnv: the coverage reward back-projects depth with "
                "the nominal field of view (use randomization.replace(hfov=np.float32(0)))"
            )
        self.render_mode = render_mode
        self.max_episode_steps = int(max_episode_steps)
        self.collision_penalty = float(collision_penalty)
        self.scene = (
            load_scene(scene, capacity=cfg.max_geoms, robot=cfg.robot, triangles=cfg.max_triangles)
            if scene is not None
            else _load_generated(int(scene_index), split, cfg)
        )
        self.sim = JetbotEnv(cfg)
        self.ego = EgoGeometry()
        self.mapg = coverage_map_geometry(self.scene, self.ego, map_size)
        self._params: EnvParams = jax.device_put(make_params(self.scene, cfg, noise, randomization))
        self._gt = _gt_labels(self._params.geoms, mapg=self.mapg)

        s, far = cfg.image_size, np.float32(cfg.far)
        self.action_space = spaces.Discrete(NUM_ACTIONS)
        self.observation_space = spaces.Dict(
            {
                "rgb": spaces.Box(0, 255, (s, s, 3), np.uint8),
                "depth": spaces.Box(np.float32(0.0), far, (s, s), np.float32),
                "odom_delta": spaces.Box(-np.inf, np.inf, (3,), np.float32),
            }
        )
        static = {"sim": SimKey(self.sim), "mapg": self.mapg, "ego": self.ego}
        self._reset_jit = functools.partial(reset_episode, **static)
        self._step_jit = functools.partial(step_episode, **static)
        self._episode: Episode | None = None
        self._done = False
        self._last: StepOut | None = None

    # -- Gymnasium API --------------------------------------------------------------------------------------
    def _obs(self, out: StepOut) -> dict[str, np.ndarray]:
        return {"rgb": out.rgb, "depth": out.depth, "odom_delta": out.odom_delta}

    def _info(self, out: StepOut) -> dict[str, Any]:
        return {
            "pose": out.pose.copy(),
            "odom_pose": out.odom_pose.copy(),
            "collided": bool(out.collided),
            "new_area_m2": float(out.new_area),
            "coverage_m2": float(out.covered),
            "t": int(out.t),
        }

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """New episode at a random reachable spawn point; `options={"pose": (x, y, yaw)}` starts at a given
        pose (checked to be reachable free floor)."""
        super().reset(seed=seed)
        options = {} if options is None else options
        unknown = set(options) - {"pose"}
        if unknown:
            raise ValueError(
                f"unknown reset options {sorted(unknown)}; the only option is 'pose': (x, y, yaw)"
            )
        key = jax.random.PRNGKey(int(self.np_random.integers(0, 2**31 - 1)))
        pose = np.zeros(3, np.float32)
        if "pose" in options:
            pose = np.asarray(options["pose"], np.float32)
            if pose.shape != (3,) or not np.all(np.isfinite(pose)):
                raise ValueError(f"options['pose'] must be finite (x, y, yaw), got {options['pose']!r}")
            check_pose(self.scene, pose, self.sim.cfg.robot.radius)
        self._episode, out = self._reset_jit(self._params, self._gt, key, pose, np.bool_("pose" in options))
        self._last = jax.device_get(out)
        self._done = False
        return self._obs(self._last), self._info(self._last)

    def step(self, action):
        if self._episode is None:
            raise RuntimeError("call reset() before step()")
        if self._done:
            raise RuntimeError("the episode is over (terminated or truncated); call reset() before step()")
        if np.ndim(action) != 0:
            raise ValueError(f"action must be one integer id (Discrete(4)), got shape {np.shape(action)}")
        check_action(action)
        a = int(action)
        self._episode, out = self._step_jit(self._params, self._gt, self._episode, jnp.int32(a))
        self._last = out = jax.device_get(out)
        reward = float(out.new_area) - (self.collision_penalty if bool(out.collided) else 0.0)
        terminated = a == STOP
        truncated = (not terminated) and int(out.t) >= self.max_episode_steps
        self._done = terminated or truncated
        return self._obs(out), reward, terminated, truncated, self._info(out)

    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn(
                "render() called with render_mode=None; create the env with render_mode='rgb_array'"
            )
            return None
        if self._last is None:
            raise RuntimeError("call reset() before render()")
        return np.array(self._last.rgb)


def register_envs(env_id: str = ENV_ID) -> str:
    """Register JetbotGymEnv with Gymnasium under `env_id` (idempotent); returns the id."""
    if env_id not in gymnasium.registry:
        gymnasium.register(id=env_id, entry_point=f"{__name__}:JetbotGymEnv")
    return env_id


__all__ = [
    "ENV_ID",
    "Episode",
    "JetbotGymEnv",
    "SimKey",
    "StepOut",
    "coverage_map_geometry",
    "register_envs",
    "reset_episode",
    "step_episode",
]
