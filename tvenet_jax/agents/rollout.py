"""Evaluation rollouts: one `jax.jit` over a `lax.scan` over time, `vmap` over envs, the same for every agent.

    run = make_rollout(env, agent, map_cfg, steps=500, every=25)   # compiles on first use ...
    out = run(params, keys)                                         # ... then every batch reuses it

Order of step t (t = 0 .. T-1): `agent.act` folds observation t into its maps and picks an action, then the
env executes it. Metrics row r is measured after observation (r + 1) * every - 1 was folded, so it scores
`steps[r] = (r + 1) * every` observations; the last row scores the whole episode.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from tvenet_jax.agents import base
from tvenet_jax.maps.ground_truth import FREE, OCCUPIED
from tvenet_jax.maps.metrics import classify
from tvenet_jax.sim.env import EnvParams, JetbotEnv


@flax.struct.dataclass
class RolloutResult:
    """A batch of B episodes of T steps, with R = T / every rows of metrics.

    metrics: base.StepMetrics with leaves float32[R, B]; agent_state: final agent states (leading axis B);
    trajectory: float32[T, B, 3] true world poses at which observations 0..T-1 were made; final_pose
    float32[B, 3]; odom_trajectory float32[T, B, 3] odometry poses (world frame); actions int32[T, B];
    collided bool[T, B] (the step's action hit something); first_rgb, last_rgb uint8[B, S, S, 3] the first
    and final observations; labels uint8[B, M, M] ground-truth map labels (map frame); frames: `Frames` of a
    rollout made with `frames=F > 0`, else None.
    """

    metrics: base.StepMetrics
    agent_state: Any
    trajectory: jnp.ndarray
    final_pose: jnp.ndarray
    odom_trajectory: jnp.ndarray
    actions: jnp.ndarray
    collided: jnp.ndarray
    first_rgb: jnp.ndarray
    last_rgb: jnp.ndarray
    labels: jnp.ndarray
    frames: Any = None


@flax.struct.dataclass
class Frames:
    """What an episode video shows, every `stride`-th step (the last step of each window of `stride` steps, so
    frame f is step (f + 1) * stride - 1): rgb uint8[F, B, S, S, 3] the observation; ego uint8[F, B, V, V] the
    agent's newest ego map as labels (`maps.ground_truth` UNKNOWN / FREE / OCCUPIED; UNKNOWN for agents without
    one); global_map uint8[F, B, M, M] its map as labels, after that observation; pose float32[F, B, 3] its pose
    estimate (map frame)."""

    rgb: jnp.ndarray
    ego: jnp.ndarray
    global_map: jnp.ndarray
    pose: jnp.ndarray


def _labels(m):
    """float[..., 2] (occupied, explored) probabilities -> uint8 labels, thresholded as the metrics do."""
    free, occ = classify(m)
    return (free.astype(jnp.uint8) * FREE + occ.astype(jnp.uint8) * OCCUPIED).astype(jnp.uint8)


def _frame(map_cfg: base.MapConfig, state, agent_state):
    maps = agent_maps(agent_state)
    ego = getattr(agent_state, "prev_ego", None)
    v = map_cfg.ego_size
    return Frames(
        rgb=state.obs.rgb,
        ego=_labels(ego) if ego is not None else jnp.zeros((v, v), jnp.uint8),
        global_map=_labels(maps.global_map),
        pose=maps.pose,
    )


def agent_maps(agent_state) -> base.MapState:
    """The MapState of an agent state (a pytree with a `maps` field or key)."""
    if isinstance(agent_state, dict):
        return agent_state["maps"]
    return agent_state.maps


def metric_steps(steps: int, every: int) -> np.ndarray:
    """int[R]: how many observations each metrics row of a rollout scores."""
    return np.arange(1, steps // every + 1) * every


def _check(steps: int, every: int) -> None:
    if int(steps) != steps or steps < 1:
        raise ValueError(f"steps must be a positive int, got {steps!r}")
    if int(every) != every or every < 1 or steps % every:
        raise ValueError(f"every={every!r} must be a positive divisor of steps={steps} (e.g. 25 of 500)")


def _episode(env: JetbotEnv, agent, map_cfg: base.MapConfig, steps: int, every: int, frames: int,
             params: EnvParams, key):
    """One env's episode (time-major outputs without the batch axis); `frames` > 0 also records that many video
    frames (`Frames`, stride ceil(steps / frames)) in a buffer carried through the scan."""
    k_reset, k_init, k_act = jax.random.split(key, 3)
    state = env.reset(params, k_reset)
    ast = agent.init(params, state, k_init)
    labels = base.gt_labels(map_cfg, params)
    stride = -(-steps // frames) if frames else 1
    buf = None
    if frames:
        one = _frame(map_cfg, state, ast)
        buf = jax.tree_util.tree_map(lambda x: jnp.zeros((-(-steps // stride),) + x.shape, x.dtype), one)

    def step(carry, t):
        state, ast, buf = carry
        action, ast = agent.act(params, state, ast, jax.random.fold_in(k_act, t), step=t)
        if buf is not None:  # in place: the window's slot holds its latest step
            buf = jax.tree_util.tree_map(lambda b, x: b.at[t // stride].set(x), buf, _frame(map_cfg, state, ast))
        nxt = env.step(params, state, action)
        return (nxt, ast, buf), (state.pose, state.odom_pose, action, nxt.collided)

    def chunk(carry, r):
        carry, rec = jax.lax.scan(step, carry, r * every + jnp.arange(every))
        return carry, (base.measure(map_cfg, agent_maps(carry[1]), labels), rec)

    rows = jnp.arange(steps // every)
    (last, ast, buf), (metrics, (poses, odom, actions, hits)) = jax.lax.scan(chunk, (state, ast, buf), rows)
    flat = lambda x: x.reshape((steps,) + x.shape[2:])  # noqa: E731
    return RolloutResult(
        metrics=metrics, agent_state=ast, trajectory=flat(poses), final_pose=last.pose,
        odom_trajectory=flat(odom), actions=flat(actions), collided=flat(hits), first_rgb=state.obs.rgb,
        last_rgb=last.obs.rgb, labels=labels, frames=buf,
    )


class EnvKey:
    """A JetbotEnv hashed by what its programs depend on (class, config, calibration), so equal envs built
    separately (e.g. by the CLI and by a test) share compiled rollouts."""

    __slots__ = ("env", "_key")

    def __init__(self, env: JetbotEnv):
        self.env = env
        self._key = (type(env), env.cfg, np.asarray(env.gain).tobytes())

    def __hash__(self):
        return hash(self._key)

    def __eq__(self, other):
        return isinstance(other, EnvKey) and self._key == other._key


def _run(env_key: EnvKey, agent, map_cfg, steps, every, frames, variables, params: EnvParams, keys) -> RolloutResult:
    env = env_key.env
    if variables is not None:  # network weights travel as traced arguments, not as baked-in constants
        agent = dataclasses.replace(agent, variables=variables)
    out = jax.vmap(lambda p, k: _episode(env, agent, map_cfg, steps, every, frames, p, k))(params, keys)
    time_major = lambda x: jnp.swapaxes(x, 0, 1)  # noqa: E731
    return out.replace(
        metrics=jax.tree_util.tree_map(time_major, out.metrics), trajectory=time_major(out.trajectory),
        odom_trajectory=time_major(out.odom_trajectory), actions=time_major(out.actions),
        collided=time_major(out.collided), frames=jax.tree_util.tree_map(time_major, out.frames),
    )


# Hashable agents share compiled programs through jit's cache on the static arguments.
_run_static = jax.jit(_run, static_argnums=(0, 1, 2, 3, 4, 5))


@dataclasses.dataclass(frozen=True)
class Rollout:
    """A rollout compiled on first use: `rollout(params [B], keys [B]) -> RolloutResult`;
    `rollout.compile(params, keys)` compiles ahead of time."""

    fn: Callable
    static: tuple
    variables: Any = None

    def __call__(self, params: EnvParams, keys) -> RolloutResult:
        return self.fn(*self.static, self.variables, params, keys)

    def lower(self, params: EnvParams, keys):
        return self.fn.lower(*self.static, self.variables, params, keys)

    def compile(self, params: EnvParams, keys) -> Callable:
        """Compile for the shapes of (params, keys); the result is called as `compiled(params, keys)`."""
        compiled = self.lower(params, keys).compile()
        return lambda p, k: compiled(self.variables, p, k)


def make_rollout(env: JetbotEnv, agent, map_cfg: base.MapConfig, steps: int, every: int = 25,
                 frames: int = 0) -> Rollout:
    """A jitted rollout of `steps` env steps for batches of envs (`frames` > 0: also `RolloutResult.frames`, that
    many video frames per episode, at most one per step).

    The agent follows `base.Agent` (for one env); everything is vmapped over the batch. Each episode starts
    with `env.reset(params, key)` from the episode's key, so episodes are reproducible from their keys.
    An agent dataclass with a `variables` field (network weights) passes them as traced arguments, so agents
    that differ only in weights (trained vs untrained) share one compiled program; hashable agents share
    programs between calls and between envs of equal config; an unhashable agent gets a new program per call.
    """
    _check(steps, every)
    if int(frames) != frames or not 0 <= frames <= steps:
        raise ValueError(f"frames={frames!r} must be an int in 0..steps={steps} (0: no video frames)")
    variables = None
    if dataclasses.is_dataclass(agent) and any(f.name == "variables" for f in dataclasses.fields(agent)):
        agent, variables = dataclasses.replace(agent, variables=None), agent.variables
    static = (EnvKey(env), agent, map_cfg, int(steps), int(every), int(frames))
    try:
        hash(static)
    except TypeError:
        return Rollout(fn=jax.jit(functools.partial(_run, *static)), static=(), variables=variables)
    return Rollout(fn=_run_static, static=static, variables=variables)


def run_episodes(env: JetbotEnv, agent, params: EnvParams, keys, steps: int, map_cfg: base.MapConfig,
                 every: int = 25) -> RolloutResult:
    """One batch of B episodes: params with a leading batch axis B, keys PRNG keys [B]."""
    keys = jnp.asarray(keys)
    batch = jax.tree_util.tree_leaves(params)[0].shape[0]
    if keys.shape[0] != batch:
        raise ValueError(f"keys has {keys.shape[0]} entries but params holds a batch of {batch} envs")
    return make_rollout(env, agent, map_cfg, steps, every)(params, keys)
