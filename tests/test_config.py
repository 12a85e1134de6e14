"""Config presets, dotted overrides with clear errors, and the JSON round trip."""

import dataclasses

import pytest

from train.run import load_config
from tvenet_jax.training import config as C


def test_presets_validate_and_round_trip(tmp_path):
    for name in ("default", "debug", "paper"):
        cfg = load_config(name, [])
        C.save_json(cfg, tmp_path / f"{name}.json")
        assert C.load_json(tmp_path / f"{name}.json") == cfg


def test_dotted_overrides():
    cfg = load_config("debug", ["ppo_local.lr=1e-4", "mapper.tmf.enabled=false", "maps.register_mode=avg"])
    assert cfg.ppo_local.lr == 1e-4 and cfg.mapper.tmf.enabled is False and cfg.maps.register_mode == "avg"


def test_typo_in_key_suggests_the_fix():
    with pytest.raises(C.ConfigError, match="did you mean ppo_local"):
        load_config("debug", ["ppo_locl.lr=1e-4"])
    with pytest.raises(C.ConfigError, match="expected a number"):
        load_config("debug", ["ppo_local.lr=fast"])
    with pytest.raises(C.ConfigError, match="is a section"):
        load_config("debug", ["ppo_local=1"])
    with pytest.raises(C.ConfigError, match="unknown preset"):
        load_config("nope", [])


def test_inconsistent_config_is_an_error():
    with pytest.raises(C.ConfigError, match="episode_steps"):
        load_config("debug", ["episode_steps=33"])
    with pytest.raises(C.ConfigError, match="ppo_local.minibatches"):
        load_config("debug", ["ppo_local.minibatches=3"])
    with pytest.raises(C.ConfigError, match="goal_point.*use one of"):
        load_config("debug", ["goal_point=center"])
    assert load_config("debug", ["goal_point=frontier"]).goal_point == "frontier"
    with pytest.raises(C.ConfigError, match="env.render_kernel.*use one of"):
        load_config("debug", ["env.render_kernel=palas"])
    assert load_config("debug", ["env.render_kernel=auto"]).env.render_kernel == "auto"
    # goal_until 'arrival' is an evaluation / runtime rule: a trainer refuses it (fixed-period decisions).
    from tvenet_jax.sim.env import JetbotEnv
    from tvenet_jax.training.loop import make_trainer

    cfg = load_config("debug", [])
    trainer = make_trainer(cfg, JetbotEnv(cfg.env))
    with pytest.raises(ValueError, match="goal_until='arrival'"):
        dataclasses.replace(trainer, agent_cfg=dataclasses.replace(trainer.agent_cfg, goal_until="arrival"))


def test_paper_preset_scales_its_batch_with_the_env_count():
    """16 envs is the paper's batch exactly; more envs keep the per-env schedule and learning rates, grow the
    mapper batch and replay, shrink TMF's update counts by the batch factor and add PPO minibatches."""
    paper = load_config("paper", ["num_envs=16"])
    assert (paper.mapper.batch_size, paper.mapper.replay_size, paper.mapper.tmf.start_updates) == (180, 40_000, 400)
    big = load_config("paper", ["num_envs=256"])
    m = big.mapper
    assert (m.batch_size, m.replay_size, m.tmf.start_updates, m.tmf.min_updates) == (720, 160_000, 100, 3)
    assert m.batch_size * m.tmf.start_updates == 180 * 400  # same samples per mapper phase
    assert (big.ppo_local.minibatches, big.ppo_global.minibatches) == (16, 16)
    assert (big.local_steps, big.mapper_every, big.global_segments) == (25, 4, 20)
    huge = load_config("paper", ["num_envs=1024"])  # minibatches stop growing at 256 envs' size (memory)
    assert (huge.ppo_local.minibatches, huge.ppo_global.minibatches) == (64, 64)
    assert huge.mapper == m
    assert (big.ppo_local.lr, big.mapper.lr) == (paper.ppo_local.lr, paper.mapper.lr)
    odd = load_config("paper", ["num_envs=24"])  # minibatch counts that divide the batch
    assert 24 % odd.ppo_local.minibatches == 0 and odd.ppo_local.minibatches > 4
    assert load_config("paper", ["num_envs=256", "mapper.batch_size=300"]).mapper.batch_size == 300  # --set wins
    assert C.scale_to_envs(paper, 8).mapper == paper.mapper  # fewer envs: the sizes stay


def test_init_from_widens_the_global_policy_view_and_nothing_else():
    """--init-from a 4-channel checkpoint into `nets.global_policy.in_channels=5` widens its Global Policy
    (`session._widens_view`); any other network difference is still refused."""
    from tvenet_jax.training.session import _widens_view

    base = load_config("debug", [])
    wide = load_config("debug", ["nets.global_policy.in_channels=5", "nets.global_policy.distance_scale_m=6"])
    other = load_config("debug", ["nets.global_policy.in_channels=5", "nets.global_policy.critic_hidden=8"])
    nets = lambda c: C.to_dict(c)["nets"]  # noqa: E731
    assert _widens_view(nets(base), nets(wide))
    assert not _widens_view(nets(wide), nets(base))
    assert not _widens_view(nets(base), nets(other))
    assert not _widens_view(nets(base), nets(base))


def test_planner_overrides_cover_the_planner_config():
    """`train.evaluate --planner KEY=VALUE` accepts every PlannerConfig field, each onto the AgentConfig field
    `agent_config` fills from it."""
    from tvenet_jax.core.config import PLANNER_FIELDS, PlannerConfig, agent_config, planner_overrides
    from tvenet_jax.training.config import TrainConfig

    assert set(PLANNER_FIELDS) == {f.name for f in dataclasses.fields(PlannerConfig)}
    planner = PlannerConfig(downsample=3, num_iters=7, step_m=0.4, robot_radius=0.2, stg_timeout=5)
    agent = agent_config(dataclasses.replace(TrainConfig(), planner=planner))
    assert {f: getattr(agent, f) for f in PLANNER_FIELDS.values()} == planner_overrides(
        [f"{k}={getattr(planner, k)}" for k in PLANNER_FIELDS])


def test_compile_ahead_is_on_with_an_accelerator_and_off_on_a_cpu(monkeypatch):
    import jax

    from train.run import compile_ahead, parse_args

    assert parse_args([]).compile_ahead == "auto"
    assert parse_args(["--compile-ahead"]).compile_ahead == "on"
    assert parse_args(["--compile-ahead", "off"]).compile_ahead == "off"
    assert compile_ahead("on") and not compile_ahead("off")
    monkeypatch.setattr(jax, "default_backend", lambda: "cpu")
    assert not compile_ahead("auto")
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert compile_ahead("auto")
