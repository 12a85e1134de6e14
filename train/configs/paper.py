"""The paper's sizes (TVENet IV.C, Table 2): 1000-step episodes, 16 envs, replay 40,000, mapper batch 180,
128x128 RGB, V = 64, ResT-Lite TFPM, G = 240 over a 480 x 480 map, GRU 256. Meant for one GPU."""

from tvenet_jax.training.config import TrainConfig


def get_config() -> TrainConfig:
    return TrainConfig(num_envs=16, total_steps=10_000, episode_steps=1000)
