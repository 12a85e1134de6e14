"""The training program: a tiny run lowers the mapper loss; kill-and-resume equals an uninterrupted run; TMF; Aux."""

import copy
import dataclasses
import json

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from train_tiny import tiny_config

from tvenet_jax.training import ppo
from tvenet_jax.training.checkpoint import Checkpointer, load_variables
from tvenet_jax.training.config import ConfigError, TMFConfig
from tvenet_jax.training.logger import Logger
from tvenet_jax.training.mapper import tmf_updates
from tvenet_jax.training.sharding import shard_runner


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    from tvenet_jax.training.session import TrainingSession

    base = tiny_config()
    aux, mapper = dataclasses.replace(base.aux, enabled=False), dataclasses.replace(base.mapper, seed_views=True)
    # The Global Policy's frontier teacher on, so training, resume and report run the labelled program too.
    imitation = dataclasses.replace(base.imitation, global_coef=1.0)
    cfg = tiny_config(aux=aux, mapper=mapper, imitation=imitation)
    s = TrainingSession(cfg, tmp_path_factory.mktemp("run_a"))
    s.prepare(compile_ahead=True)
    s.initial_runner = jax.device_get(s.runner)
    return s


def _rows(path):
    return [json.loads(r) for r in path.read_text().splitlines()]


def test_training_lowers_mapper_loss_and_resume_is_exact(session, tmp_path):
    s = session
    s.wait_for_epoch_compile()  # prepare() compiled the epoch on a thread: its first call must find it
    compiled = []

    def listen(event, seconds, **kw):
        if event == "/jax/core/compile/backend_compile_duration":
            compiled.append(kw.get("fun_name"))

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        s.train()
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
    assert "jit(epoch)" not in compiled, compiled
    rows = [r for r in _rows(s.workdir / "metrics.jsonl") if "mapper/bce" in r]
    assert len(rows) == s.cfg.num_epochs
    assert rows[-1]["mapper/bce"] < rows[0]["mapper/bce"]
    assert all(np.isfinite(r["local_ppo/loss"]) for r in rows)
    assert all(r["perf/wall_s"] >= r["perf/epoch_s"] > 0 for r in rows)  # wall clock covers the epoch and more
    assert cv2.imread(str(s.workdir / "curves.png")) is not None  # the learning curves, rewritten every epoch
    final_a = jax.device_get(s.runner)
    # Same seed, but killed after one epoch and resumed from the checkpoint.
    s.runner = shard_runner(jax.tree_util.tree_map(jnp.asarray, s.initial_runner))
    s.ckpt = Checkpointer(tmp_path)
    s.logger = Logger(tmp_path, tensorboard=False)
    s.train(stop_after=1)
    assert s.ckpt.latest() == 1
    s.runner = None  # the "kill": nothing survives but the checkpoint
    s.runner = s.ckpt.restore_runner(jax.tree_util.tree_map(jnp.asarray, s.initial_runner), s.cfg)
    assert int(s.runner.epoch) == 1
    s.train()
    assert s.epoch_fn._cache_size() == 1  # the resumed runner reuses the compiled epoch
    assert s.start_fn._cache_size() == 1  # the first episodes and the resets share one program
    final_b = jax.device_get(s.runner)
    for a, b in zip(
        jax.tree_util.tree_leaves(final_a.variables), jax.tree_util.tree_leaves(final_b.variables), strict=True
    ):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(final_a.env.pose, final_b.env.pose)
    # Export/eval path: variables come back from the checkpoint folder alone.
    cfg, variables = load_variables(tmp_path)
    assert cfg == s.cfg
    np.testing.assert_array_equal(
        jax.tree_util.tree_leaves(variables)[0], jax.tree_util.tree_leaves(final_b.variables)[0]
    )


def test_checkpoint_of_another_architecture_is_a_clear_error(session, tmp_path):
    s = session
    ck = Checkpointer(tmp_path)
    ck.save(1, jax.tree_util.tree_map(jnp.asarray, s.initial_runner), s.cfg)
    other = tiny_config(maps=s.cfg.maps.__class__(map_size=96, ego_size=24))
    with pytest.raises(ConfigError, match="another architecture.*maps.map_size"):
        ck.restore_runner(s.initial_runner, other)


def test_background_save_survives_donation_and_reports_failures(session, tmp_path, monkeypatch):
    """`save(background=True)` (what training uses): the arrays are on the host when it returns, so the next
    epoch may donate them; the step is complete with its integrity record after `finish()`; a failed write is
    raised by `finish()`, not lost on the thread."""
    from tvenet_jax.training import checkpoint as ckmod

    s = session
    runner = jax.tree_util.tree_map(jnp.asarray, s.initial_runner)
    want = jax.device_get(runner)
    ck = Checkpointer(tmp_path)
    ck.save(3, runner, s.cfg, background=True)
    for leaf in jax.tree_util.tree_leaves(runner):
        leaf.delete()  # what a donating epoch does to the buffers
    assert ck.steps() == [3]  # waits for the write
    assert (tmp_path / "checkpoints" / "3" / ckmod.INTEGRITY).is_file()
    back = ck.restore_runner(s.initial_runner, s.cfg)
    for a, b in zip(jax.tree_util.tree_leaves(want), jax.tree_util.tree_leaves(jax.device_get(back)), strict=True):
        np.testing.assert_array_equal(a, b)

    def broken(step_dir):
        raise OSError("disk full")

    monkeypatch.setattr(ckmod, "write_integrity", broken)
    ck.save(4, jax.tree_util.tree_map(jnp.asarray, s.initial_runner), s.cfg, background=True)
    with pytest.raises(ConfigError, match="saving a checkpoint failed.*disk full"):
        ck.finish()
    ck.finish()  # reported once


def test_init_from_starts_a_new_run_from_the_given_networks(session, tmp_path):
    """`train.run --init-from RUN`: a new run whose networks are RUN's (no Aux stage or imitation warm start);
    networks of another architecture are a clear error before anything is written."""
    from tvenet_jax.networks.factory import NetworksConfig
    from tvenet_jax.training.session import TrainingSession

    src = tmp_path / "src"
    Checkpointer(src).save(1, jax.tree_util.tree_map(jnp.asarray, session.initial_runner), session.cfg)
    _, source = load_variables(src)
    other = dataclasses.replace(session.cfg, nets=NetworksConfig.tiny(kind="resnet18"))
    with pytest.raises(ConfigError, match="--init-from .*networks differ.*nets.mapper"):
        TrainingSession(other, tmp_path / "other").prepare(init_from=src)
    assert not (tmp_path / "other").exists()
    s = TrainingSession(session.cfg, tmp_path / "run_b")
    s.prepare(init_from=src)
    for a, b in zip(jax.tree_util.tree_leaves(source), jax.tree_util.tree_leaves(jax.device_get(s.runner.variables)),
                    strict=True):
        np.testing.assert_array_equal(a, b)
    assert int(s.runner.epoch) == 0
    logged = _rows(s.workdir / "metrics.jsonl") if (s.workdir / "metrics.jsonl").exists() else []
    assert not any("imitation/warmup_acc_last" in r or "aux/loss_last" in r for r in logged)


def test_local_warm_start_ran_before_training(session):
    rows = [r for r in _rows(session.workdir / "metrics.jsonl") if "imitation/warmup_acc_last" in r]
    assert rows and rows[0]["imitation/warmup_acc_last"] > 0.9
    row = [r for r in _rows(session.workdir / "metrics.jsonl") if "expert_agree" in r][0]
    assert 0.0 <= row["expert_agree"] <= 1.0 and row["imitation_coef"] > 0.0 and row["local_ppo/imitation"] > 0.0


def test_global_teacher_labels_decisions_and_enters_the_global_loss(session):
    rows = [r for r in _rows(session.workdir / "metrics.jsonl") if "global_expert_agree" in r]
    assert rows and all(0.0 <= r["global_expert_agree"] <= 1.0 for r in rows)
    assert rows[0]["global_imitation_coef"] > 0.0 and max(r["global_ppo/imitation"] for r in rows) > 0.0


def test_seeded_views_fill_the_replay_before_training(session):
    rep = session.initial_runner.replay
    n = session.cfg.aux.frames
    rgb, _, ego = session._pretrain_frames(session.params_for_epoch(0))
    assert int(rep.size) == n and ego.shape == (n, *rep.data.ego_gt.shape[1:])
    np.testing.assert_array_equal(rep.data.rgb[:n], rgb)
    np.testing.assert_array_equal(rep.data.ego_gt[:n], ego)
    np.testing.assert_array_equal(rep.data.pose_weight[:n], 0.0)
    free, occ = (ego[..., 1] > 0.5) & (ego[..., 0] < 0.5), ego[..., 0] > 0.5
    assert free.mean() > 0.02 and occ.mean() > 0.005  # real views, not empty maps


def test_mapper_pretraining_trains_only_the_mapper_on_the_seeded_views(session, tmp_path):
    s = session
    cfg0, logger0 = s.cfg, s.logger
    s.cfg = dataclasses.replace(cfg0, mapper=dataclasses.replace(cfg0.mapper, pretrain_updates=24))
    s.logger = Logger(tmp_path, tensorboard=False)
    try:
        before = jax.tree_util.tree_map(jnp.asarray, s.initial_runner)
        after = jax.device_get(s._mapper_pretrain(before, chunks=3))
    finally:
        s.cfg, s.logger = cfg0, logger0
    row = [r for r in _rows(tmp_path / "metrics.jsonl") if "mapper/pretrain_bce_last" in r][-1]
    assert row["mapper/pretrain_bce_last"] < row["mapper/pretrain_bce_first"]

    def changed(a, b):
        pairs = zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b), strict=True)
        return any(not np.array_equal(x, y) for x, y in pairs)

    assert changed(after.variables["mapper"]["params"], s.initial_runner.variables["mapper"]["params"])
    for name in ("global_policy", "local_policy"):
        assert not changed(after.variables[name], s.initial_runner.variables[name])
    assert not changed((after.replay, after.env, after.loss0), (s.initial_runner.replay, s.initial_runner.env,
                                                                 s.initial_runner.loss0))
    with pytest.raises(ConfigError, match="mapper.seed_views"):
        dataclasses.replace(cfg0, mapper=dataclasses.replace(cfg0.mapper, pretrain_updates=5,
                                                             seed_views=False)).validate()


def test_aux_stage_runs_and_transfers_the_encoder(session):
    s = session
    runner = jax.tree_util.tree_map(jnp.asarray, s.initial_runner)
    before = jax.tree_util.tree_leaves(runner.variables["mapper"]["params"]["encoder"])
    rgb, seg, _ = s._pretrain_frames(s.params_for_epoch(0))
    after_runner = s._aux_stage(runner, rgb, seg)
    after = jax.tree_util.tree_leaves(after_runner.variables["mapper"]["params"]["encoder"])
    assert any(not np.array_equal(a, b) for a, b in zip(before, after, strict=True))
    rows = _rows(s.logger.path)
    aux = [r for r in rows if "aux/loss_first" in r][-1]
    assert aux["aux/loss_last"] < aux["aux/loss_first"]


def test_mapper_frame_scores_compare_mappers_on_the_same_views(session):
    from tvenet_jax.training.report import ego_map_scores

    s = session
    _, val_params = s._scene_params("val", 1, randomize=False)
    untrained = s.untrained_variables["mapper"]
    scores = ego_map_scores(s, val_params, {"a": untrained, "b": untrained}, frames=8)
    assert scores["a"] == scores["b"]  # same views for every mapper
    assert all(0.0 <= v <= 1.0 for v in scores["a"].values())
    assert set(scores["a"]) == {"ego_iou_free", "ego_iou_occ"}


def test_tmf_schedule_shrinks_with_the_mapper_loss():
    cfg = TMFConfig(start_updates=400, min_updates=10, power=2.0)
    n = [int(tmf_updates(cfg, jnp.float32(x), jnp.float32(1.0))) for x in (1.0, 0.5, 0.2, 0.01)]
    assert n == [400, 100, 16, 10]
    assert int(tmf_updates(cfg, jnp.float32(-1.0), jnp.float32(-1.0))) == 400  # before the first measurement
    assert int(tmf_updates(TMFConfig(enabled=False, fixed_updates=7), jnp.float32(0.1), jnp.float32(1.0))) == 7


def test_global_policy_ppo_learns_a_synthetic_coverage_bandit():
    """The real Global Policy network and PPO update on a synthetic one-step bandit (not the env's reward): goals
    in the unexplored half of the map pay 1, goals in the explored half 0; the expected payoff must rise."""
    from tvenet_jax.networks.global_policy import GlobalPolicyConfig, make_global_policy

    g = 32
    net = make_global_policy(
        GlobalPolicyConfig(map_size=g, actor_channels=(8, 8, 8, 8), critic_channels=(8, 8, 8, 8, 8), critic_hidden=16)
    )
    grid = net.cfg.grid
    maps = jnp.zeros((16, g, g, 4)).at[:, :, : g // 2, 1].set(1.0)  # explored left half
    variables = net.init(jax.random.PRNGKey(0), maps[:1])
    opt = ppo.make_optimizer(ppo.PPOConfig(lr=3e-3))
    params, opt_state = variables["params"], opt.init(variables["params"])
    cfg = ppo.PPOConfig(lr=3e-3, epochs=4, minibatches=2, entropy_coef=0.0)
    reward_of = lambda a: (a % grid >= grid // 2).astype(jnp.float32)  # noqa: E731

    def expected_return(p):
        logits, _ = net.apply({"params": p}, maps)
        return float((jax.nn.softmax(logits) * reward_of(jnp.arange(grid * grid))[None]).sum(-1).mean())

    start = expected_return(params)
    key = jax.random.PRNGKey(1)
    for _ in range(5):
        key, k1, k2 = jax.random.split(key, 3)
        logits, value = net.apply({"params": params}, maps)
        actions = jax.random.categorical(k1, logits)
        logp = jnp.take_along_axis(jax.nn.log_softmax(logits), actions[:, None], -1)[:, 0]
        r = reward_of(actions)
        batch = ppo.PPOBatch(
            inputs=maps, actions=actions, old_logp=logp, advantages=r - value, returns=r, mask=jnp.ones(16)
        )
        params, opt_state, _ = ppo.ppo_update(
            params, opt_state, batch, k2, lambda p, x: net.apply({"params": p}, x), opt, cfg
        )
    assert expected_return(params) > start + 0.1




def test_report_runs_two_programs_and_its_frontier_row_is_the_baseline(session):
    """The end-of-run report compiles one rollout for the five TVENet agents (which also record the episode video)
    and one for the two frontier agents; the 'frontier (GT depth)' row, a switch of the frontier-learned program,
    maps from the depth projection as the plain frontier baseline does."""
    from tvenet_jax.training import report

    s, cfg = session, session.cfg
    compiled = []

    def listen(event, duration, **kw):
        if event == "/jax/core/compile/backend_compile_duration":
            compiled.append(kw.get("fun_name", "?"))

    jax.monitoring.register_event_duration_secs_listener(listen)
    s.cfg = dataclasses.replace(cfg, video=True)
    try:
        table = s.evaluate_and_report()
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
        s.cfg = cfg
    assert compiled.count("jit(_run)") == 2, compiled
    assert list(table) == ["tvenet (trained)", "gtmap", "randomgoal", "randomgoal-any", "untrained",
                           "frontier-learned", "frontier (GT depth)"]
    rows = json.loads((s.workdir / "eval.json").read_text())["per_episode"]
    assert len(rows["gtmap"]["iou_mean"]) == cfg.eval.episodes
    for name in table:  # the final maps are also scored against OccAnt's environment layout
        assert len(rows[name]["layout_iou_mean"]) == cfg.eval.episodes
        assert all(0.0 <= v <= 1.0 for v in rows[name]["layout_iou_mean"] + rows[name]["layout_iou_occ"])
    video = s.workdir / "episode.png"
    assert video.exists() and cv2.imread(str(video)).shape == (256, 3 * 256, 3)
    # The baseline row's agent registers exactly the depth projection the plain baseline registers.
    from tvenet_jax.agents.base import gt_ego_map
    from tvenet_jax.agents.registry import frontier_on_gt_depth

    agents = report.report_agents(s, s.untrained_variables)
    assert agents["frontier (GT depth)"] == frontier_on_gt_depth(agents) and plain_frontier(cfg).mapper is None
    state = jax.tree_util.tree_map(lambda x: x[0], s.runner.env)  # an env state at hand (no reset to compile)

    @jax.jit
    def egos(state):
        gt = gt_ego_map(cfg.maps, state, cfg.env.robot.cam_forward, cfg.env.far)
        mapped = s.trainer.nets.mapper.apply(s.untrained_variables["mapper"], state.obs.rgb[None] / 255.0).probs[0]
        return gt, mapped, agents["frontier (GT depth)"].ego_map(state), agents["frontier-learned"].ego_map(state)

    gt, mapped, on_depth, learned = egos(state)
    np.testing.assert_array_equal(on_depth, gt)
    np.testing.assert_array_equal(learned, mapped)
    assert not np.array_equal(gt, mapped)  # the switch matters

    # The switches skip the mapper instead of discarding its prediction: the baseline on depth and the TVENet agent
    # on ground-truth maps never call it (a branch, not a select, under the envs' vmap).
    from tvenet_jax.agents.tvenet import perceive

    calls = []
    counting = _CountingMapper(s.trainer.nets.mapper, calls)
    batched = lambda f: jax.jit(jax.vmap(f))  # noqa: E731
    states = jax.tree_util.tree_map(lambda x: x[:2], s.runner.env)
    for name, called in (("frontier (GT depth)", False), ("frontier-learned", True)):
        calls.clear()
        jax.block_until_ready(batched(dataclasses.replace(agents[name], mapper=counting).ego_map)(states))
        assert bool(calls) == called, name
    nets = copy.copy(s.trainer.nets)
    nets.mapper = counting
    params = jax.tree_util.tree_map(lambda x: x[:2], s.params_for_epoch(0))
    ast = jax.tree_util.tree_map(lambda x: x[:2], s.runner.agent)
    for name, called in (("gtmap", False), ("untrained", True)):
        calls.clear()
        variables = agents[name].variables
        step = lambda p, st, a, v=variables: perceive(s.trainer.agent_cfg, nets, v, p, st, a)  # noqa: E731
        jax.block_until_ready(batched(step)(params, states, ast))
        assert bool(calls) == called, name


def test_evaluation_agent_runs_the_global_policy_only_on_decision_steps(session):
    """With the batch's step index (as rollouts pass it), TVENetAgent.act branches on the decision step instead of
    evaluating the Global Policy every step and selecting; both ways give the same actions and states."""
    from tvenet_jax.agents.tvenet import TVENetAgent

    s = session
    calls = []
    nets = copy.copy(s.trainer.nets)
    nets.global_policy = _CountingMapper(s.trainer.nets.global_policy, calls)
    agent = TVENetAgent(s.trainer.agent_cfg, nets, s.untrained_variables)
    params = jax.tree_util.tree_map(lambda x: x[:2], s.params_for_epoch(0))
    states = jax.tree_util.tree_map(lambda x: x[:2], s.runner.env)
    keys = jax.random.split(jax.random.key(3), 2)
    act_by_step = jax.jit(jax.vmap(agent.act, in_axes=(0, 0, 0, 0, None)))
    act_per_env = jax.jit(jax.vmap(agent.act))
    for t in (25, 26):
        ast = jax.tree_util.tree_map(lambda x: x[:2], s.runner.agent)
        ast = ast.replace(t=jnp.full_like(ast.t, t))
        calls.clear()
        by_step = jax.block_until_ready(act_by_step(params, states, ast, keys, jnp.int32(t)))
        assert bool(calls) == (t % s.trainer.agent_cfg.local_steps == 0), t
        per_env = act_per_env(params, states, ast, keys)
        jax.tree_util.tree_map(np.testing.assert_array_equal, by_step, per_env)


class _CountingMapper:
    """A mapper Network that counts its calls at run time."""

    def __init__(self, net, calls):
        self.net, self.calls = net, calls

    def apply(self, variables, rgb):
        jax.debug.callback(lambda: self.calls.append(1))
        return self.net.apply(variables, rgb)


def plain_frontier(cfg):
    from tvenet_jax.agents.frontier import FrontierAgent

    return FrontierAgent(cfg.maps, cfg.env.robot.cam_forward, cfg.env.far)
