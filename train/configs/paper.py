"""The paper's hyper-parameters (TVENet IV.C, Table 2): 1000-step episodes, replay 40,000 and mapper batch 180 for
16 envs, 128x128 RGB, V = 64, ResT-Lite TFPM, G = 240 over a 480 x 480 map, GRU 256.

The batch is not the paper's on a GPU: its 16 envs were a limit of its simulator, so on a GPU/TPU this preset runs
GPU_ENVS = 256 envs with the batch-dependent sizes scaled by `training.config.scale_to_envs` (mapper batch 720,
TMF 100 -> 3 updates per phase, replay 160,000, 16 local / 16 global PPO minibatches); the per-env schedule and
learning rates stay the paper's. `--set num_envs=N` rescales the same way for N envs (`--set num_envs=16` is the
paper's batch exactly; past 256 envs the PPO minibatches keep their 256-env size and grow in number, for memory);
any explicit `--set` of a size still wins. On the CPU it stays at the paper's 16 envs.

One addition to the paper's training: the Local Policy starts from an imitation warm start of the planner's
direction and keeps that label in its PPO loss, decaying over 25k steps per env (`ImitationConfig`; pure RL
first learns not to drive, docs/RESULTS.md). `--set imitation.coef=0 --set imitation.warmup_steps=0` is the
paper's pure RL."""

from tvenet_jax.training.config import TrainConfig, scale_to_envs

PAPER_ENVS = 16
GPU_ENVS = 256


def get_config(num_envs: int | None = None) -> TrainConfig:
    """The paper's config for `num_envs` envs (default: GPU_ENVS on an accelerator, PAPER_ENVS on the CPU)."""
    if num_envs is None:
        import jax

        num_envs = PAPER_ENVS if jax.default_backend() == "cpu" else GPU_ENVS
    return scale_to_envs(TrainConfig(num_envs=PAPER_ENVS, total_steps=10_000, episode_steps=1000), num_envs)
