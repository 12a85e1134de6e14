"""On-device ring buffer of mapper training samples (the paper's replay of size 40,000)."""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp


@flax.struct.dataclass
class MapperSample:
    """rgb uint8[..., S, S, 3]; ego_gt float32[..., V, V, 2] (smoothed ground truth); ego_pred and prev_warped
    float16[..., V, V, 2]: the mapper's prediction at rollout time and the previous one warped by odometry (the
    pose estimator's inputs, as the agent saw them); pose_target float32[..., 3]; pose_weight float32[...]: 1 for
    the agent's own steps, 0 for seeded views that have no previous frame (the pose loss skips them)."""

    rgb: jnp.ndarray
    ego_gt: jnp.ndarray
    ego_pred: jnp.ndarray
    prev_warped: jnp.ndarray
    pose_target: jnp.ndarray
    pose_weight: jnp.ndarray


@flax.struct.dataclass
class Replay:
    """data: MapperSample with leading capacity R; ptr int32 next write slot; size int32 filled slots."""

    data: MapperSample
    ptr: jnp.ndarray
    size: jnp.ndarray

    @property
    def capacity(self) -> int:
        return self.data.rgb.shape[0]


def init_replay(capacity: int, image_size: int, ego_size: int) -> Replay:
    s, v = image_size, ego_size
    data = MapperSample(
        rgb=jnp.zeros((capacity, s, s, 3), jnp.uint8),
        ego_gt=jnp.zeros((capacity, v, v, 2), jnp.float32),
        ego_pred=jnp.zeros((capacity, v, v, 2), jnp.float16),
        prev_warped=jnp.zeros((capacity, v, v, 2), jnp.float16),
        pose_target=jnp.zeros((capacity, 3), jnp.float32),
        pose_weight=jnp.zeros((capacity,), jnp.float32),
    )
    return Replay(data=data, ptr=jnp.int32(0), size=jnp.int32(0))


def add(replay: Replay, batch: MapperSample) -> Replay:
    """Append N samples (leading axis N), overwriting the oldest."""
    n = batch.rgb.shape[0]
    idx = (replay.ptr + jnp.arange(n)) % replay.capacity
    data = jax.tree_util.tree_map(lambda buf, x: buf.at[idx].set(x.astype(buf.dtype)), replay.data, batch)
    return Replay(data=data, ptr=(replay.ptr + n) % replay.capacity, size=jnp.minimum(replay.size + n, replay.capacity))


def seed_views(replay: Replay, rgb, ego_gt) -> Replay:
    """Add N single views (rgb uint8[N, S, S, 3], ego_gt float32[N, V, V, 2]) that train the mapper only."""
    n, v = ego_gt.shape[0], ego_gt.shape[1]
    zeros = jnp.zeros((n, v, v, 2), jnp.float16)
    return add(replay, MapperSample(rgb=rgb, ego_gt=ego_gt, ego_pred=zeros, prev_warped=zeros,
                                    pose_target=jnp.zeros((n, 3), jnp.float32), pose_weight=jnp.zeros((n,))))


def sample(replay: Replay, key, batch_size: int) -> MapperSample:
    idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(replay.size, 1))
    return jax.tree_util.tree_map(lambda buf: buf[idx], replay.data)
