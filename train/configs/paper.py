"""The paper's sizes (TVENet IV.C, Table 2): 1000-step episodes, 16 envs, replay 40,000, mapper batch 180,
128x128 RGB, V = 64, ResT-Lite TFPM, G = 240 over a 480 x 480 map, GRU 256. Meant for one GPU.

One addition to the paper's training: the Local Policy starts from an imitation warm start of the planner's
direction and keeps that label in its PPO loss, decaying over 25k steps per env (`ImitationConfig`; pure RL
first learns not to drive, docs/RESULTS.md). `--set imitation.coef=0 --set imitation.warmup_steps=0` is the
paper's pure RL."""

from tvenet_jax.training.config import TrainConfig


def get_config() -> TrainConfig:
    return TrainConfig(num_envs=16, total_steps=10_000, episode_steps=1000)
