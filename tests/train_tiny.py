"""A tiny training configuration shared by the training tests (compiles in about a minute on 2 CPU cores)."""

import dataclasses

from tvenet_jax.agents.base import MapConfig
from tvenet_jax.networks.aux import AuxConfig
from tvenet_jax.networks.factory import MapperConfig, NetworksConfig
from tvenet_jax.networks.global_policy import GlobalPolicyConfig
from tvenet_jax.networks.local_policy import LocalPolicyConfig
from tvenet_jax.networks.pose import PoseConfig
from tvenet_jax.networks.resnet import ResNetMapperConfig
from tvenet_jax.networks.rest import rest_lite
from tvenet_jax.networks.tfpm import TFPMConfig
from tvenet_jax.sim.env import EnvConfig
from tvenet_jax.sim.physics import PhysicsConfig
from tvenet_jax.training.config import (
    AuxTrainConfig,
    EvalConfig,
    MapperTrainConfig,
    PlannerConfig,
    SceneSetConfig,
    TMFConfig,
    TrainConfig,
)
from tvenet_jax.training.ppo import PPOConfig


def tiny_config(**kw) -> TrainConfig:
    s, v, dims = 32, 24, (16, 32, 64, 128)
    nets = NetworksConfig(
        mapper=MapperConfig(
            kind="tfpm",
            tfpm=TFPMConfig(image_size=s, map_size=v, extractor=rest_lite(dims), neck_dims=(32, 16, 16)),
            resnet18=ResNetMapperConfig(image_size=s, map_size=v, widths=dims, groups=8),
        ),
        pose=PoseConfig(map_size=v, channels=(16, 16, 8), hidden=64, head_hidden=16),
        global_policy=GlobalPolicyConfig(
            map_size=32, actor_channels=(8, 8, 8, 8), critic_channels=(8, 8, 8, 8, 8), critic_hidden=16
        ),
        local_policy=LocalPolicyConfig(image_size=s, widths=dims, groups=8, feature_dim=32, hidden=32),
        aux=AuxConfig(fpn_dim=16),
    )
    cfg = TrainConfig(
        seed=0,
        num_envs=2,
        total_steps=40,  # 2 epochs of 20 steps, an episode each: the resumed epoch starts with a reset
        episode_steps=20,
        local_steps=5,
        mapper_every=2,
        global_segments=4,
        env=EnvConfig(
            image_size=s,
            max_geoms=96,
            spawn_points=64,
            physics=PhysicsConfig(box_slots=48, cylinder_slots=32, sphere_slots=8, substeps=4, timestep=0.1),
        ),
        maps=MapConfig(map_size=64, ego_size=v),
        nets=nets,
        scenes=SceneSetConfig(train_count=2, val_count=1, min_rooms=1, max_rooms=1, min_area=15.0, max_area=18.0),
        planner=PlannerConfig(downsample=2),
        ppo_local=PPOConfig(entropy_coef=1e-2, minibatches=2, epochs=2),
        ppo_global=PPOConfig(entropy_coef=1e-3, minibatches=2, epochs=2),
        mapper=MapperTrainConfig(replay_size=200, batch_size=8, tmf=TMFConfig(start_updates=8, min_updates=2)),
        aux=AuxTrainConfig(frames=16, steps=6, batch_size=4),
        eval=EvalConfig(episodes=2, steps=25, scenes=1),
        video=False,
    )
    return dataclasses.replace(cfg, **kw).validate()
