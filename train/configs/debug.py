"""A tiny configuration for tests: runs in about a minute on a CPU."""

import dataclasses

from train.configs import default
from tvenet_jax.agents.base import MapConfig
from tvenet_jax.networks.factory import NetworksConfig
from tvenet_jax.sim.env import EnvConfig
from tvenet_jax.sim.physics import PhysicsConfig
from tvenet_jax.training.config import AuxTrainConfig, EvalConfig, MapperTrainConfig, SceneSetConfig, TMFConfig
from tvenet_jax.training.ppo import PPOConfig


def get_config():
    cfg = default.get_config()
    return dataclasses.replace(
        cfg,
        num_envs=2,
        total_steps=200,
        episode_steps=100,
        local_steps=10,
        mapper_every=2,
        global_segments=10,
        env=EnvConfig(
            image_size=64,
            max_geoms=96,
            spawn_points=64,
            physics=PhysicsConfig.for_capacity(96),
        ),
        maps=MapConfig(map_size=128, ego_size=32),
        nets=NetworksConfig.small(ego_size=32),
        scenes=SceneSetConfig(train_count=2, val_count=1, min_rooms=1, max_rooms=1, min_area=15.0, max_area=20.0),
        mapper=MapperTrainConfig(replay_size=400, batch_size=16, tmf=TMFConfig(start_updates=10, min_updates=2)),
        aux=AuxTrainConfig(frames=32, steps=10, batch_size=8),
        ppo_local=PPOConfig(entropy_coef=1e-2, minibatches=2),
        ppo_global=PPOConfig(entropy_coef=1e-3, minibatches=2),
        eval=EvalConfig(episodes=2, steps=50, scenes=1),
        video=False,
    )
