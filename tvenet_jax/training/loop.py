"""The three training loops of the paper (Fig. 5) as one jit-compiled epoch.

One epoch = `global_segments` local segments of `local_steps` env steps (500 by default):
- each segment: `lax.scan` over time of [agent step (vmap over envs) → env step (vmap)], then a Local Policy PPO
  update on the segment (eq. 13 reward), and the segment's frames go into the mapper replay;
- every `mapper_every` segments: Mapper + pose-estimator updates from the replay (count from the TMF schedule);
- at the end: a Global Policy PPO update over the epoch's `global_segments` decisions (eq. 14 reward).
`make_train(cfg, env)` returns pure functions: `init(key, params) -> Runner`, `reset(runner, params) -> Runner`,
`epoch(runner, params) -> (Runner, EpochMetrics)`; the host loop in `train/run.py` only logs and checkpoints.
"""

from __future__ import annotations

import dataclasses

import flax.struct
import jax
import jax.numpy as jnp
import optax

from tvenet_jax.agents import base
from tvenet_jax.agents.tvenet import (
    AgentConfig,
    Nets,
    StepRecord,
    TVENetState,
    agent_step,
    decide_goals,
    global_input,
    goal_polar,
    mask_actions,
)
from tvenet_jax.agents.tvenet import init_state as init_agent_state
from tvenet_jax.maps.frames import compose
from tvenet_jax.sim.env import EnvParams, EnvState, JetbotEnv
from tvenet_jax.training import ppo, replay
from tvenet_jax.training.config import TrainConfig
from tvenet_jax.training.mapper import MapperStats, make_mapper_optimizer, tmf_updates, train_mapper


@flax.struct.dataclass
class Runner:
    """Complete training state (everything a resumed run needs).

    env: EnvState [B]; agent: TVENetState [B]; prev_true float32[B, 3] true map-frame pose before the last action;
    variables: {'mapper','pose','global_policy','local_policy'} Flax variables; opt_mapper / opt_local /
    opt_global optax states; replay: replay.Replay; loss0, loss_ema float32 mapper loss at start / running (TMF);
    key PRNG key; epoch int32 completed epochs; env_steps int32 steps per env since the start.
    """

    env: EnvState
    agent: TVENetState
    prev_true: jnp.ndarray
    variables: dict
    opt_mapper: optax.OptState
    opt_local: optax.OptState
    opt_global: optax.OptState
    replay: replay.Replay
    loss0: jnp.ndarray
    loss_ema: jnp.ndarray
    key: jnp.ndarray
    epoch: jnp.ndarray
    env_steps: jnp.ndarray


@flax.struct.dataclass
class EpochMetrics:
    """Means over the epoch (float32 scalars unless noted)."""

    local_reward: jnp.ndarray
    global_reward: jnp.ndarray
    global_return: jnp.ndarray
    coverage_m2: jnp.ndarray
    collisions: jnp.ndarray
    mapper: MapperStats
    local_ppo: ppo.PPOStats
    global_ppo: ppo.PPOStats
    pose_error: jnp.ndarray
    mapper_updates: jnp.ndarray


def agent_config(cfg: TrainConfig) -> AgentConfig:
    return AgentConfig(
        maps=cfg.maps,
        nets=cfg.nets,
        local_steps=cfg.local_steps,
        planner_downsample=cfg.planner.downsample,
        planner_iters=cfg.planner.num_iters,
        step_m=cfg.planner.step_m,
        robot_radius=cfg.planner.robot_radius,
        allow_stop=cfg.allow_stop,
        register_pose=cfg.register_pose,
        cam_forward=cfg.env.robot.cam_forward,
        far=cfg.env.far,
    )


def _seen_area(agent: TVENetState, res: float):
    return agent.maps.seen_gt.sum(axis=(-1, -2)).astype(jnp.float32) * res * res


@dataclasses.dataclass(frozen=True)
class Trainer:
    """Pure functions of the training program, closed over the static config, env and networks."""

    cfg: TrainConfig
    env: JetbotEnv
    nets: Nets
    acfg: AgentConfig
    opt_mapper: optax.GradientTransformation
    opt_local: optax.GradientTransformation
    opt_global: optax.GradientTransformation

    # -- init / reset -------------------------------------------------------------------------------------
    def init(self, key, params: EnvParams) -> Runner:
        k_net, k_env, k_run = jax.random.split(key, 3)
        variables = self.nets.init(k_net)
        return self.init_from_variables(variables, k_env, k_run, params)

    def init_from_variables(self, variables, k_env, k_run, params: EnvParams) -> Runner:
        cfg = self.cfg
        env_state, agent, prev_true = self._fresh_episode(params, k_env)
        trainable = {"mapper": variables["mapper"]["params"], "pose": variables["pose"]["params"]}
        return Runner(
            env=env_state,
            agent=agent,
            prev_true=prev_true,
            variables=variables,
            opt_mapper=self.opt_mapper.init(trainable),
            opt_local=self.opt_local.init(variables["local_policy"]["params"]),
            opt_global=self.opt_global.init(variables["global_policy"]["params"]),
            replay=replay.init_replay(cfg.mapper.replay_size, cfg.env.image_size, cfg.maps.ego_size),
            loss0=jnp.float32(-1.0),
            loss_ema=jnp.float32(-1.0),
            key=k_run,
            epoch=jnp.int32(0),
            env_steps=jnp.int32(0),
        )

    def _fresh_episode(self, params: EnvParams, key):
        b = params.spawn_count.shape[0]
        env_state = jax.vmap(self.env.reset)(params, jax.random.split(key, b))
        agent = jax.vmap(lambda p, s: init_agent_state(self.acfg, p, s))(params, env_state)
        prev_true = jax.vmap(base.to_map_frame)(env_state.pose, params)
        return env_state, agent, prev_true

    def reset(self, runner: Runner, params: EnvParams) -> Runner:
        """Start new episodes in every env (possibly with other scenes in `params`)."""
        key, k = jax.random.split(runner.key)
        env_state, agent, prev_true = self._fresh_episode(params, k)
        return runner.replace(env=env_state, agent=agent, prev_true=prev_true, key=key)

    # -- one env step (all envs) ----------------------------------------------------------------------------
    def _step(self, params, carry, key):
        env_state, agent, prev_true, variables = carry
        b = prev_true.shape[0]
        keys = jax.random.split(key, b)
        action, agent_next, rec = jax.vmap(
            lambda p, s, a, k, pt: agent_step(self.acfg, self.nets, variables, p, s, a, k, pt)
        )(params, env_state, agent, keys, prev_true)
        new_prev_true = jax.vmap(base.to_map_frame)(env_state.pose, params)
        env_next = jax.vmap(self.env.step)(params, env_state, action)
        reward = self._local_reward(agent_next, env_next, rec)
        carry = (env_next, agent_next, new_prev_true, variables)
        return carry, (rec, reward, env_next.collided, agent_next.maps.pose)

    def _local_reward(self, agent_next: TVENetState, env_next: EnvState, rec: StepRecord):
        """Eq. (13) with the post-step pose estimated from odometry: geodesic progress to the short-term goal
        (straight-line within the 0.5 m look-ahead), slack C0, success x SPL, collision C1."""
        r = self.cfg.rewards
        pose0 = agent_next.maps.pose
        pose1 = jax.vmap(compose)(pose0, env_next.obs.odom_delta)
        d0 = jnp.linalg.norm(agent_next.stg_xy - pose0[:, :2], axis=-1)
        d1 = jnp.linalg.norm(agent_next.stg_xy - pose1[:, :2], axis=-1)
        travelled = jnp.linalg.norm(env_next.obs.odom_delta[:, :2], axis=-1)
        success = d1 < r.success_radius
        spl = d0 / jnp.maximum(jnp.maximum(d0, travelled), 1e-6)
        return (d0 - d1) + r.slack + success * spl + r.collision * env_next.collided

    # -- local segment: rollout + LP PPO ------------------------------------------------------------------
    def _segment(self, params, runner: Runner, seg_index, episode_end):
        cfg = self.cfg
        key, k_roll, k_ppo, k_map, k_goal = jax.random.split(runner.key, 5)
        cov_start = _seen_area(runner.agent, cfg.maps.res)
        h0 = runner.agent.h
        agent, goal = decide_goals(self.acfg, self.nets, runner.variables, runner.agent, k_goal)
        carry = (runner.env, agent, runner.prev_true, runner.variables)
        carry, (rec, reward, collided, _) = jax.lax.scan(
            lambda c, k: self._step(params, c, k), carry, jax.random.split(k_roll, cfg.local_steps)
        )
        env_state, agent, prev_true, variables = carry
        cov_end = _seen_area(agent, cfg.maps.res)

        # Local PPO: env-major sequences [B, T] so minibatches keep whole sequences for the GRU.
        last_value = self._local_value(variables, env_state, agent)
        dones = jnp.zeros_like(reward).at[-1].set(episode_end.astype(jnp.float32))
        adv, ret = ppo.gae(
            reward, rec.value, dones, jnp.where(episode_end, 0.0, last_value), cfg.ppo_local.gamma, cfg.ppo_local.lam
        )
        swap = lambda x: jnp.swapaxes(x, 0, 1)  # noqa: E731
        inputs = {"rgb": swap(rec.rgb), "rho": swap(rec.rho), "phi": swap(rec.phi), "t": swap(rec.t), "h0": h0}
        batch = ppo.PPOBatch(
            inputs=inputs,
            actions=swap(rec.action),
            old_logp=swap(rec.logp),
            advantages=swap(adv),
            returns=swap(ret),
            mask=jnp.ones_like(swap(reward)),
        )
        lp_params, opt_local, lp_stats = ppo.ppo_update(
            variables["local_policy"]["params"],
            runner.opt_local,
            batch,
            k_ppo,
            lambda p, x: self._local_evaluate(variables, p, x),
            self.opt_local,
            cfg.ppo_local,
        )
        variables = {**variables, "local_policy": {**variables["local_policy"], "params": lp_params}}

        # Mapper replay: every frame of the segment.
        flat = lambda x: x.reshape((-1,) + x.shape[2:])  # noqa: E731
        rep = replay.add(
            runner.replay,
            replay.MapperSample(
                rgb=flat(rec.rgb),
                ego_gt=flat(rec.ego_gt),
                prev_warped=flat(rec.prev_warped),
                pose_target=flat(rec.pose_target),
            ),
        )
        runner = runner.replace(
            env=env_state,
            agent=agent,
            prev_true=prev_true,
            variables=variables,
            opt_local=opt_local,
            replay=rep,
            key=key,
            env_steps=runner.env_steps + cfg.local_steps,
        )

        # Mapper update every `mapper_every` segments.
        do_map = (seg_index % cfg.mapper_every) == cfg.mapper_every - 1
        runner, mstats = jax.lax.cond(
            do_map, lambda r: self._mapper_phase(r, k_map), lambda r: (r, _zero_mapper_stats()), runner
        )

        gp = {
            "input": goal.input,
            "action": goal.action,
            "logp": goal.logp,
            "value": goal.value,
            "reward": cfg.rewards.coverage * (cov_end - cov_start),
        }
        pose_err = jnp.mean(jnp.linalg.norm(rec.pose_target[..., :2], axis=-1))
        seg_metrics = {
            "local_reward": reward.mean(),
            "collisions": collided.mean(),
            "coverage": cov_end.mean(),
            "lp": lp_stats,
            "mapper": mstats,
            "do_map": do_map,
            "pose_err": pose_err,
        }
        return runner, (gp, seg_metrics)

    def _local_evaluate(self, variables, lp_params, x):
        v = {**variables["local_policy"], "params": lp_params}
        sw = lambda a: jnp.swapaxes(a, 0, 1)  # noqa: E731
        rgb = sw(x["rgb"]).astype(jnp.float32) / 255.0
        logits, values, _ = self.nets.local_policy.apply_sequence(
            v, rgb, sw(x["rho"]), sw(x["phi"]), sw(x["t"]), x["h0"]
        )
        logits = mask_actions(logits, self.cfg.allow_stop)
        return sw(logits), sw(values)

    def _local_value(self, variables, env_state: EnvState, agent: TVENetState):
        rho, phi = jax.vmap(goal_polar)(agent.maps.pose, agent.stg_xy)
        rgb = env_state.obs.rgb.astype(jnp.float32) / 255.0
        _, value, _ = self.nets.local_policy.apply(variables["local_policy"], rgb, rho, phi, agent.t, agent.h)
        return value

    def _mapper_phase(self, runner: Runner, key):
        cfg = self.cfg
        n = tmf_updates(cfg.mapper.tmf, runner.loss_ema, runner.loss0)
        variables, opt_state, stats = train_mapper(
            self.nets, self.opt_mapper, cfg.mapper, runner.variables, runner.opt_mapper, runner.replay, key, n
        )
        loss0 = jnp.where(runner.loss0 < 0, stats.loss, runner.loss0)
        ema = jnp.where(runner.loss_ema < 0, stats.loss, 0.8 * runner.loss_ema + 0.2 * stats.loss)
        return runner.replace(variables=variables, opt_mapper=opt_state, loss0=loss0, loss_ema=ema), stats

    # -- epoch: segments + GP PPO -------------------------------------------------------------------------
    def epoch(self, runner: Runner, params: EnvParams) -> tuple[Runner, EpochMetrics]:
        cfg = self.cfg
        episode_end_epoch = ((runner.env_steps + cfg.epoch_steps) % cfg.episode_steps) == 0

        def seg(r, i):
            end = episode_end_epoch & (i == cfg.global_segments - 1)
            return self._segment(params, r, i, end)

        runner, (gp, segm) = jax.lax.scan(seg, runner, jnp.arange(cfg.global_segments))
        key, k_ppo = jax.random.split(runner.key)
        variables = runner.variables
        gp_in = jax.vmap(lambda m: global_input(self.acfg, m))(runner.agent.maps)
        _, last_v = self.nets.global_policy.apply(variables["global_policy"], gp_in)
        dones = jnp.zeros_like(gp["reward"]).at[-1].set(episode_end_epoch.astype(jnp.float32))
        adv, ret = ppo.gae(
            gp["reward"],
            gp["value"],
            dones,
            jnp.where(episode_end_epoch, 0.0, last_v),
            cfg.ppo_global.gamma,
            cfg.ppo_global.lam,
        )
        flat = lambda x: x.reshape((-1,) + x.shape[2:])  # noqa: E731
        batch = ppo.PPOBatch(
            inputs=flat(gp["input"]),
            actions=flat(gp["action"]),
            old_logp=flat(gp["logp"]),
            advantages=flat(adv),
            returns=flat(ret),
            mask=jnp.ones_like(flat(adv)),
        )
        gp_params, opt_global, gp_stats = ppo.ppo_update(
            variables["global_policy"]["params"],
            runner.opt_global,
            batch,
            k_ppo,
            lambda p, x: self.nets.global_policy.apply({**variables["global_policy"], "params": p}, x),
            self.opt_global,
            cfg.ppo_global,
        )
        variables = {**variables, "global_policy": {**variables["global_policy"], "params": gp_params}}
        runner = runner.replace(variables=variables, opt_global=opt_global, key=key, epoch=runner.epoch + 1)

        w = segm["do_map"].astype(jnp.float32)
        wsum = jnp.maximum(w.sum(), 1.0)
        mstats = jax.tree_util.tree_map(lambda x: (x * w).sum() / wsum, segm["mapper"])
        metrics = EpochMetrics(
            local_reward=segm["local_reward"].mean(),
            global_reward=gp["reward"].mean(),
            global_return=gp["reward"].sum(0).mean(),
            coverage_m2=segm["coverage"][-1],
            collisions=segm["collisions"].mean(),
            mapper=mstats,
            local_ppo=jax.tree_util.tree_map(jnp.mean, segm["lp"]),
            global_ppo=gp_stats,
            pose_error=segm["pose_err"].mean(),
            mapper_updates=(segm["mapper"].updates * w).sum(),
        )
        return runner, metrics


def _zero_mapper_stats() -> MapperStats:
    z = jnp.float32(0.0)
    return MapperStats(loss=z, bce=z, pose=z, updates=jnp.int32(0))


def make_trainer(cfg: TrainConfig, env: JetbotEnv) -> Trainer:
    cfg.validate()
    return Trainer(
        cfg=cfg,
        env=env,
        nets=Nets(cfg.nets),
        acfg=agent_config(cfg),
        opt_mapper=make_mapper_optimizer(cfg.mapper),
        opt_local=ppo.make_optimizer(cfg.ppo_local),
        opt_global=ppo.make_optimizer(cfg.ppo_global),
    )
