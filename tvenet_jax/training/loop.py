"""The three training loops of the paper (Fig. 5) as one jit-compiled epoch.

One epoch = `global_segments` local segments of `local_steps` env steps (500 by default):
- each segment: the Global Policy picks goals on maps that hold the newest frame, then `lax.scan` over time of
  [plan + Local Policy (vmap over envs) → env step (vmap) → perceive the new frame], then a Local Policy PPO
  update on the segment (eq. 13 reward), and the segment's frames go into the mapper replay; the pose gate is
  updated from the estimator's error on these fresh frames;
- every `mapper_every` segments: Mapper + pose-estimator updates from the replay (count from the TMF schedule);
- at the end: a Global Policy PPO update over the epoch's `global_segments` decisions (eq. 14 reward).
`make_trainer(cfg, env)` returns a `Trainer` of pure functions: `init(key, params) -> Runner`,
`reset(runner, params) -> Runner`, `epoch(runner, params) -> (Runner, EpochMetrics)`; the host loop in
`training/session.py` only logs and checkpoints.
"""

from __future__ import annotations

import dataclasses

import flax.struct
import jax
import jax.numpy as jnp
import optax

from tvenet_jax.agents import base
from tvenet_jax.agents.tvenet import (
    ActRecord,
    Nets,
    Percept,
    TVENetState,
    decide_goals,
    frontier_goal_index,
    global_input,
    mask_actions,
    masked_logits,
    perceive,
    plan_and_act,
)
from tvenet_jax.agents.tvenet import init_state as init_agent_state
from tvenet_jax.constants import FORWARD
from tvenet_jax.core.config import AgentConfig, agent_config
from tvenet_jax.maps.frames import compose, relative
from tvenet_jax.networks.base import resolve_compute_dtype
from tvenet_jax.planning.distance_field import distance_at
from tvenet_jax.sim.env import EnvParams, EnvState, JetbotEnv
from tvenet_jax.training import ppo, replay
from tvenet_jax.training.config import TrainConfig
from tvenet_jax.training.imitation import teacher_actions
from tvenet_jax.training.mapper import MapperStats, make_mapper_optimizer, tmf_updates, train_mapper
from tvenet_jax.training.rewards import global_reward, local_reward

POSE_GATE_MARGIN = 0.9  # the estimator is used once its squared error is below 90 % of odometry's
POSE_EMA = 0.9


@flax.struct.dataclass
class Runner:
    """Complete training state (everything a resumed run needs).

    env: EnvState [B]; agent: TVENetState [B] (its maps already hold the current observation); true_pose
    float32[B, 3] true map-frame pose of the current observation (pose-estimator targets only); variables:
    {'mapper','pose','global_policy','local_policy','pose_gate'}; opt_mapper / opt_local / opt_global optax
    states; replay: replay.Replay; loss0, loss_ema float32 mapper loss at start / running (TMF); pose_sq
    float32[2] running mean squared pose error (estimator, odometry) on fresh rollout frames (-1 before any);
    vnorm_local / vnorm_global: return statistics the value heads are normalised by (ppo.ValueNorm);
    key PRNG key; epoch int32 completed epochs; env_steps int32 steps per env since the start.
    """

    env: EnvState
    agent: TVENetState
    true_pose: jnp.ndarray
    variables: dict
    opt_mapper: optax.OptState
    opt_local: optax.OptState
    opt_global: optax.OptState
    replay: replay.Replay
    loss0: jnp.ndarray
    loss_ema: jnp.ndarray
    pose_sq: jnp.ndarray
    vnorm_local: ppo.ValueNorm
    vnorm_global: ppo.ValueNorm
    key: jnp.ndarray
    epoch: jnp.ndarray
    env_steps: jnp.ndarray


@flax.struct.dataclass
class StepOut:
    """One env step of all envs, as `lax.scan` stacks it (leading axis B here, T after the scan).

    act: ActRecord of the action taken; percept: Percept of the observation it led to, whose rgb uint8[S, S, 3]
    is `rgb`; pose_target float32[3] the true correction of that observation's odometry pose; reward float32
    (eq. 13); collided bool; plan_found bool (the long-term goal was reachable on the agent's map)."""

    act: ActRecord
    percept: Percept
    rgb: jnp.ndarray
    pose_target: jnp.ndarray
    reward: jnp.ndarray
    collided: jnp.ndarray
    plan_found: jnp.ndarray


@flax.struct.dataclass
class GlobalStep:
    """One Global Policy decision of all envs (leading axis B): input [G, G, 4] in the Global Policy's compute dtype
    (float32, or bfloat16 under mixed precision), mask bool[grid^2],
    action int32, logp, value and reward float32 (eq. 14 over the segment that followed), expert int32 the
    frontier teacher's goal cell (`agents.tvenet.frontier_goal_index`; -1: no label, always while
    `imitation.global_coef` is 0)."""

    input: jnp.ndarray
    mask: jnp.ndarray
    action: jnp.ndarray
    logp: jnp.ndarray
    value: jnp.ndarray
    reward: jnp.ndarray
    expert: jnp.ndarray


@flax.struct.dataclass
class SegmentMetrics:
    """Per-segment scalars (stacked over the epoch's segments): means over steps and envs, except expert_hits
    (the number of steps whose action was the teacher's label)."""

    local_reward: jnp.ndarray
    collisions: jnp.ndarray
    coverage: jnp.ndarray
    successes: jnp.ndarray
    plan_found: jnp.ndarray
    forward: jnp.ndarray
    expert_hits: jnp.ndarray
    imitation_coef: jnp.ndarray
    lp: ppo.PPOStats
    mapper: MapperStats
    do_map: jnp.ndarray
    pose_err_odom: jnp.ndarray
    pose_err_est: jnp.ndarray


@flax.struct.dataclass
class EpochMetrics:
    """Means over the epoch (float32 scalars unless noted). pose_err_odom / pose_err_est: mean xy error (m) of
    the odometry pose increment and of the estimator-corrected one, on fresh frames; pose_gate: whether the agent
    registers with the estimator; successes: short-term goals reached per env step; plan_found: fraction of steps
    whose long-term goal was reachable on the agent's map (no progress reward otherwise); forward: fraction of
    FORWARD actions (a local policy that stops driving shows here first); expert_agree: fraction of those steps
    whose action is the planner's direction (the imitation teacher, `ImitationConfig`); imitation_coef: its
    weight in the local PPO loss this epoch; global_expert_agree / global_imitation_coef: the same for the Global
    Policy and its frontier teacher (the fraction of labelled decisions choosing the teacher's goal cell; 0
    without labels)."""

    local_reward: jnp.ndarray
    global_reward: jnp.ndarray
    global_return: jnp.ndarray
    coverage_m2: jnp.ndarray
    collisions: jnp.ndarray
    successes: jnp.ndarray
    plan_found: jnp.ndarray
    forward: jnp.ndarray
    expert_agree: jnp.ndarray
    imitation_coef: jnp.ndarray
    global_expert_agree: jnp.ndarray
    global_imitation_coef: jnp.ndarray
    mapper: MapperStats
    local_ppo: ppo.PPOStats
    global_ppo: ppo.PPOStats
    pose_err_odom: jnp.ndarray
    pose_err_est: jnp.ndarray
    pose_gate: jnp.ndarray
    mapper_updates: jnp.ndarray


def _seen_area(agent: TVENetState, res: float):
    return agent.maps.seen_gt.sum(axis=(-1, -2)).astype(jnp.float32) * res * res


def _ema(old, new):
    return jnp.where(old < 0, new, POSE_EMA * old + (1.0 - POSE_EMA) * new)


@dataclasses.dataclass(frozen=True)
class Trainer:
    """Pure functions of the training program, closed over the static config, env and networks."""

    cfg: TrainConfig
    env: JetbotEnv
    nets: Nets
    agent_cfg: AgentConfig
    opt_mapper: optax.GradientTransformation
    opt_local: optax.GradientTransformation
    opt_global: optax.GradientTransformation

    def __post_init__(self):
        if self.agent_cfg.goal_until != "period":  # the global PPO's segments are fixed local_steps decisions
            raise ValueError(f"AgentConfig.goal_until={self.agent_cfg.goal_until!r}: training supports 'period' only "
                             "('arrival' is for evaluation and the robot runtime)")

    # -- init / reset -------------------------------------------------------------------------------------
    def init(self, key, params: EnvParams) -> Runner:
        """A runner before its first episodes: networks, optimizer states, replay; its env, agent and true-pose
        fields are zeros of their shapes until `start_episodes(runner, params, first_episode_key(key))` fills
        them. (Two programs instead of one, so the first episodes and every `reset` share one compiled program.)"""
        k_net, k_env, k_run = jax.random.split(key, 3)
        variables = self.nets.init(k_net)
        shapes = jax.eval_shape(self._fresh_episode, params, k_env, variables)
        env_state, agent, true_pose = jax.tree_util.tree_map(lambda x: jnp.zeros(x.shape, x.dtype), shapes)
        cfg = self.cfg
        trainable = {"mapper": variables["mapper"]["params"], "pose": variables["pose"]["params"]}
        return Runner(
            env=env_state,
            agent=agent,
            true_pose=true_pose,
            variables=variables,
            opt_mapper=self.opt_mapper.init(trainable),
            opt_local=self.opt_local.init(variables["local_policy"]["params"]),
            opt_global=self.opt_global.init(variables["global_policy"]["params"]),
            replay=replay.init_replay(cfg.mapper.replay_size, cfg.env.image_size, cfg.maps.ego_size),
            loss0=jnp.float32(-1.0),
            loss_ema=jnp.float32(-1.0),
            pose_sq=jnp.full((2,), -1.0, jnp.float32),
            vnorm_local=ppo.value_norm_init(),
            vnorm_global=ppo.value_norm_init(),
            key=k_run,
            epoch=jnp.int32(0),
            env_steps=jnp.int32(0),
        )

    @staticmethod
    def first_episode_key(key):
        """The key of the first episodes of the runner `init(key, ...)` makes."""
        return jax.random.split(key, 3)[1]

    def _fresh_episode(self, params: EnvParams, key, variables):
        """New episodes whose first observation the agents have already perceived."""
        b = params.spawn_count.shape[0]
        env_state = jax.vmap(self.env.reset)(params, jax.random.split(key, b))
        agent = jax.vmap(lambda p, s: init_agent_state(self.agent_cfg, p, s))(params, env_state)
        agent, _ = jax.vmap(lambda p, s, a: perceive(self.agent_cfg, self.nets, variables, p, s, a))(
            params, env_state, agent
        )
        true_pose = jax.vmap(base.to_map_frame)(env_state.pose, params)
        return env_state, agent, true_pose

    def start_episodes(self, runner: Runner, params: EnvParams, key) -> Runner:
        """New episodes from `key` in every env (possibly with other scenes in `params`)."""
        env_state, agent, true_pose = self._fresh_episode(params, key, runner.variables)
        return runner.replace(env=env_state, agent=agent, true_pose=true_pose)

    def reset(self, runner: Runner, params: EnvParams) -> Runner:
        """Start new episodes in every env from the runner's key (possibly with other scenes in `params`)."""
        key, k = jax.random.split(runner.key)
        return self.start_episodes(runner.replace(key=key), params, k)

    # -- one env step (all envs) ----------------------------------------------------------------------------
    def _step(self, params, carry, key):
        """Plan and act on the perceived observation, step the envs, perceive the new observation, reward."""
        env_state, agent, true_pose, variables = carry
        agent_cfg = self.agent_cfg
        keys = jax.random.split(key, true_pose.shape[0])
        action, agent, act, plan = jax.vmap(lambda s, a, k: plan_and_act(agent_cfg, self.nets, variables, s, a, k))(
            env_state, agent, keys
        )
        env_next = jax.vmap(self.env.step)(params, env_state, action)
        origin, cell_m = agent_cfg.maps.mapg.origin, agent_cfg.maps.res * agent_cfg.planner_downsample
        at = jax.vmap(lambda f, xy: distance_at(f, xy, origin, cell_m))
        dist_before = at(plan.field, agent.maps.pose[:, :2])
        agent, percept = jax.vmap(lambda p, s, a: perceive(agent_cfg, self.nets, variables, p, s, a))(
            params, env_next, agent
        )
        dist_after = at(plan.field, agent.maps.pose[:, :2])
        true_next = jax.vmap(base.to_map_frame)(env_next.pose, params)
        # Target correction: the true pose in the frame of (true previous pose + odometry reading).
        pose_target = jax.vmap(lambda tp, d, tn: relative(compose(tp, d), tn))(
            true_pose, env_next.obs.odom_delta, true_next
        )
        reward = local_reward(
            self.cfg.rewards, dist_before, dist_after, plan.found, percept.reached, percept.spl, env_next.collided
        )
        out = StepOut(
            act=act,
            percept=percept,
            rgb=env_next.obs.rgb,
            pose_target=pose_target,
            reward=reward,
            collided=env_next.collided,
            plan_found=plan.found,
        )
        return (env_next, agent, true_next, variables), out

    # -- local segment: rollout + LP PPO ------------------------------------------------------------------
    def _segment(self, params, runner: Runner, seg_index, episode_end):
        cfg = self.cfg
        key, k_roll, k_ppo, k_map, k_goal, k_boot = jax.random.split(runner.key, 6)
        cov_start = _seen_area(runner.agent, cfg.maps.res)
        h0 = runner.agent.h
        agent, goal = decide_goals(self.agent_cfg, self.nets, runner.variables, runner.agent, k_goal)
        if cfg.imitation.global_coef > 0:
            teach = lambda m, mask: frontier_goal_index(self.agent_cfg, m, mask, cfg.imitation.global_min_goal_m)  # noqa: E731
            goal_expert = jax.vmap(teach)(runner.agent.maps, goal.mask)
        else:  # static: the default program computes no labels
            goal_expert = jnp.full_like(goal.action, -1)
        carry = (runner.env, agent, runner.true_pose, runner.variables)
        carry, out = jax.lax.scan(
            lambda c, k: self._step(params, c, k), carry, jax.random.split(k_roll, cfg.local_steps)
        )
        env_state, agent, true_pose, variables = carry
        cov_end = _seen_area(agent, cfg.maps.res)
        rec, reward = out.act, out.reward

        # Local PPO: env-major sequences [B, T] so minibatches keep whole sequences for the GRU. The bootstrap
        # value is that of the state reached, still driving to this segment's goal.
        last_value = self._local_value(variables, env_state, agent, k_boot)
        dones = jnp.zeros_like(reward).at[-1].set(episode_end.astype(jnp.float32))
        adv, ret, vnorm_local = ppo.value_targets(
            cfg.ppo_local, runner.vnorm_local, reward, rec.value, dones, last_value
        )
        # Imitation labels: the planner's direction on the steps whose long-term goal was reachable.
        expert = teacher_actions(cfg.imitation, rec.phi, out.plan_found)
        swap = lambda x: jnp.swapaxes(x, 0, 1)  # noqa: E731
        inputs = {"rgb": swap(rec.rgb), "rho": swap(rec.rho), "phi": swap(rec.phi), "t": swap(rec.t), "h0": h0}
        batch = ppo.PPOBatch(
            inputs=inputs,
            actions=swap(rec.action),
            old_logp=swap(rec.logp),
            advantages=swap(adv),
            returns=swap(ret),
            mask=jnp.ones_like(swap(reward)),
            expert=swap(expert),
        )
        imitation_coef = jnp.float32(cfg.imitation.weight(runner.env_steps.astype(jnp.float32)))
        lp_params, opt_local, lp_stats = ppo.ppo_update(
            variables["local_policy"]["params"],
            runner.opt_local,
            batch,
            k_ppo,
            lambda p, x: self._local_evaluate(variables, p, x),
            self.opt_local,
            cfg.ppo_local,
            imitation_coef,
        )
        variables = {**variables, "local_policy": {**variables["local_policy"], "params": lp_params}}

        # Pose gate: the estimator's error on these fresh frames (not yet trained on) vs odometry's.
        pc = out.percept
        est_sq = jnp.mean(jnp.sum((pc.pose_pred - out.pose_target) ** 2, axis=-1))
        odom_sq = jnp.mean(jnp.sum(out.pose_target**2, axis=-1))
        pose_sq = jnp.stack([_ema(runner.pose_sq[0], est_sq), _ema(runner.pose_sq[1], odom_sq)])
        variables = {**variables, "pose_gate": (pose_sq[0] < POSE_GATE_MARGIN * pose_sq[1]).astype(jnp.float32)}

        # Mapper replay: every observation of the segment.
        flat = lambda x: x.reshape((-1,) + x.shape[2:])  # noqa: E731
        rep = replay.add(
            runner.replay,
            replay.MapperSample(
                rgb=flat(out.rgb),
                ego_gt=flat(pc.ego_gt),
                ego_pred=flat(pc.ego_pred),
                prev_warped=flat(pc.prev_warped),
                pose_target=flat(out.pose_target),
                pose_weight=jnp.ones(out.pose_target.shape[:2], jnp.float32).reshape(-1),
            ),
        )
        runner = runner.replace(
            env=env_state,
            agent=agent,
            true_pose=true_pose,
            variables=variables,
            opt_local=opt_local,
            replay=rep,
            pose_sq=pose_sq,
            vnorm_local=vnorm_local,
            key=key,
            env_steps=runner.env_steps + cfg.local_steps,
        )

        # Mapper update every `mapper_every` segments.
        do_map = (seg_index % cfg.mapper_every) == cfg.mapper_every - 1
        runner, mstats = jax.lax.cond(
            do_map, lambda r: self._mapper_phase(r, k_map), lambda r: (r, _zero_mapper_stats()), runner
        )

        gp = GlobalStep(
            # Stored in the network's compute dtype, to which its apply casts it anyway (half the bytes in bf16).
            input=goal.input.astype(self.nets.global_policy.compute_dtype or goal.input.dtype),
            mask=goal.mask,
            action=goal.action,
            logp=goal.logp,
            value=goal.value,
            reward=global_reward(cfg.rewards, cov_start, cov_end),
            expert=goal_expert,
        )
        xy_err = lambda e: jnp.mean(jnp.linalg.norm(e[..., :2], axis=-1))  # noqa: E731
        seg_metrics = SegmentMetrics(
            local_reward=reward.mean(),
            collisions=out.collided.mean(),
            coverage=cov_end.mean(),
            successes=pc.reached.mean(),
            plan_found=out.plan_found.mean(),
            forward=(rec.action == FORWARD).mean(),
            expert_hits=((rec.action == expert) & out.plan_found).sum().astype(jnp.float32),
            imitation_coef=imitation_coef,
            lp=lp_stats,
            mapper=mstats,
            do_map=do_map,
            pose_err_odom=xy_err(out.pose_target),
            pose_err_est=xy_err(out.pose_target - pc.pose_pred),
        )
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

    def _local_value(self, variables, env_state: EnvState, agent: TVENetState, key):
        keys = jax.random.split(key, agent.t.shape[0])
        _, _, rec, _ = jax.vmap(lambda s, a, k: plan_and_act(self.agent_cfg, self.nets, variables, s, a, k))(
            env_state, agent, keys
        )
        return rec.value

    @jax.named_scope("mapper_phase")  # names its ops in profiles (bench.trace_top)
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
    def _global_update(self, runner: Runner, gp: GlobalStep, episode_end, imitation_coef):
        """Global PPO on the epoch's decisions gp (leading axes [global_segments, B]); the bootstrap value is that
        of the maps reached; `imitation_coef` weighs the frontier teacher's term. Returns (runner with the new
        Global Policy, its PPO stats)."""
        cfg = self.cfg
        key, k_ppo = jax.random.split(runner.key)
        variables = runner.variables
        gp_in = jax.vmap(lambda m: global_input(self.agent_cfg, m))(runner.agent.maps)
        _, last_v = self.nets.global_policy.apply(variables["global_policy"], gp_in)
        dones = jnp.zeros_like(gp.reward).at[-1].set(episode_end.astype(jnp.float32))
        adv, ret, vnorm_global = ppo.value_targets(
            cfg.ppo_global, runner.vnorm_global, gp.reward, gp.value, dones, last_v
        )
        flat = lambda x: x.reshape((-1,) + x.shape[2:])  # noqa: E731
        batch = ppo.PPOBatch(
            inputs={"maps": flat(gp.input), "mask": flat(gp.mask)},
            actions=flat(gp.action),
            old_logp=flat(gp.logp),
            advantages=flat(adv),
            returns=flat(ret),
            mask=jnp.ones_like(flat(adv)),
            expert=flat(gp.expert) if cfg.imitation.global_coef > 0 else None,
        )

        def gp_evaluate(p, x):
            logits, value = self.nets.global_policy.apply({**variables["global_policy"], "params": p}, x["maps"])
            return masked_logits(logits, x["mask"]), value

        gp_params, opt_global, gp_stats = ppo.ppo_update(
            variables["global_policy"]["params"],
            runner.opt_global,
            batch,
            k_ppo,
            gp_evaluate,
            self.opt_global,
            cfg.ppo_global,
            imitation_coef,
        )
        variables = {**variables, "global_policy": {**variables["global_policy"], "params": gp_params}}
        return runner.replace(
            variables=variables, opt_global=opt_global, vnorm_global=vnorm_global, key=key, epoch=runner.epoch + 1
        ), gp_stats

    def epoch(self, runner: Runner, params: EnvParams) -> tuple[Runner, EpochMetrics]:
        cfg = self.cfg
        episode_end_epoch = ((runner.env_steps + cfg.epoch_steps) % cfg.episode_steps) == 0

        def seg(r, i):
            end = episode_end_epoch & (i == cfg.global_segments - 1)
            return self._segment(params, r, i, end)

        runner, (gp, segments) = jax.lax.scan(seg, runner, jnp.arange(cfg.global_segments))
        global_coef = jnp.float32(cfg.imitation.global_weight(runner.env_steps.astype(jnp.float32)))
        runner, gp_stats = self._global_update(runner, gp, episode_end_epoch, global_coef)
        variables = runner.variables

        w = segments.do_map.astype(jnp.float32)
        wsum = jnp.maximum(w.sum(), 1.0)
        mstats = jax.tree_util.tree_map(lambda x: (x * w).sum() / wsum, segments.mapper)
        metrics = EpochMetrics(
            local_reward=segments.local_reward.mean(),
            global_reward=gp.reward.mean(),
            global_return=gp.reward.sum(0).mean(),
            coverage_m2=segments.coverage[-1],
            collisions=segments.collisions.mean(),
            successes=segments.successes.mean(),
            plan_found=segments.plan_found.mean(),
            forward=segments.forward.mean(),
            # over all labelled steps of the epoch (a segment without a plan labels none)
            expert_agree=segments.expert_hits.sum()
            / jnp.maximum(segments.plan_found.sum() * cfg.local_steps * self.cfg.num_envs, 1.0),
            imitation_coef=segments.imitation_coef.mean(),
            global_expert_agree=((gp.action == gp.expert) & (gp.expert >= 0)).sum()
            / jnp.maximum((gp.expert >= 0).sum(), 1).astype(jnp.float32),
            global_imitation_coef=global_coef,
            mapper=mstats,
            local_ppo=jax.tree_util.tree_map(jnp.mean, segments.lp),
            global_ppo=gp_stats,
            pose_err_odom=segments.pose_err_odom.mean(),
            pose_err_est=segments.pose_err_est.mean(),
            pose_gate=variables["pose_gate"],
            mapper_updates=(segments.mapper.updates * w).sum(),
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
        nets=Nets(cfg.nets, resolve_compute_dtype(cfg.precision)),
        agent_cfg=agent_config(cfg),
        opt_mapper=make_mapper_optimizer(cfg.mapper),
        opt_local=ppo.make_optimizer(cfg.ppo_local),
        opt_global=ppo.make_optimizer(cfg.ppo_global),
    )
