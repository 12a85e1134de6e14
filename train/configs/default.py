"""The embedded default: a small TVENet that trains on a 2-core CPU in about 10 minutes.

`--set num_envs=N` (N > 4, e.g. 256 on a GPU) keeps these networks and per-env schedule and scales the
batch-dependent sizes as the paper preset does (`training.config.scale_to_envs`: mapper batch x min(N/4, 4),
TMF's update counts / the same factor, replay x N/4 up to 160,000 frames, more PPO minibatches); any explicit
`--set` of a size still wins."""

import dataclasses

from tvenet_jax.agents.base import MapConfig
from tvenet_jax.networks.factory import NetworksConfig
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
    scale_to_envs,
)
from tvenet_jax.training.ppo import PPOConfig


def _networks() -> NetworksConfig:
    nets = NetworksConfig.small(ego_size=64)
    return dataclasses.replace(nets, local_policy=dataclasses.replace(nets.local_policy, widths=(16, 32, 64, 128)))


CPU_ENVS = 4


def get_config(num_envs: int = CPU_ENVS) -> TrainConfig:
    """The CPU default, resized for `num_envs` envs."""
    return scale_to_envs(_cpu_config(), num_envs)


def _cpu_config() -> TrainConfig:
    return TrainConfig(
        seed=0,
        num_envs=CPU_ENVS,
        total_steps=600,
        episode_steps=200,
        local_steps=25,
        mapper_every=2,
        global_segments=8,
        env=EnvConfig(
            image_size=64,
            max_geoms=96,
            spawn_points=256,
            physics=PhysicsConfig.for_capacity(96),
        ),
        maps=MapConfig(map_size=192, ego_size=64),
        # The Local Policy's ResNet at half the small widths: the policies explore as well on ground-truth maps
        # (docs/RESULTS.md) and an epoch costs a third less; the mapper keeps the small widths (halved, it learns
        # almost nothing in 2,400 frames).
        nets=_networks(),
        scenes=SceneSetConfig(train_count=8, val_count=2, min_rooms=1, max_rooms=2, min_area=15.0, max_area=35.0),
        planner=PlannerConfig(downsample=2),  # 0.1 m planning cells: 0.8 m doorways stay open after inflation
        # Occupied cells are a few percent of an ego map: with this little data plain BCE predicts none of them, so
        # their positives weigh 8x; TMF starts at 48 mapper updates per phase (docs/RESULTS.md).
        # seed_views: the Aux stage's 512 random views also enter the mapper replay (free IoU 0.19 -> 0.30 alone).
        mapper=MapperTrainConfig(
            replay_size=3000, batch_size=32, occupied_pos_weight=8.0, tmf=TMFConfig(start_updates=48, min_updates=8),
            seed_views=True,
        ),
        aux=AuxTrainConfig(frames=512, steps=100, batch_size=16),
        # Value heads learn normalised returns (ppo.PPOConfig.normalize_value), so the policy gets its share of
        # the clipped gradient; at 2,400 frames a slower local policy keeps exploring (docs/RESULTS.md).
        ppo_local=PPOConfig(entropy_coef=1e-2, minibatches=2, epochs=1, lr=1e-4),
        ppo_global=PPOConfig(entropy_coef=1e-3, minibatches=2),
        eval=EvalConfig(episodes=8, steps=100, scenes=4),
    )
