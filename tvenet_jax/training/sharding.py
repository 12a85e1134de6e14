"""Data-parallel placement: the env axis shards over every visible device, everything else is replicated.

With one device they only commit the arrays to it, so the same command runs unchanged on a laptop, one GPU or a
multi-GPU host.
XLA's SPMD partitioner then splits the vmapped env work and inserts the gradient all-reduces of the updates.
"""

from __future__ import annotations

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec


def env_mesh() -> Mesh:
    return Mesh(np.array(jax.devices()), ("envs",))


def _put(tree, spec):
    if jax.device_count() == 1:
        # Committed to the device, as a restored checkpoint's arrays are: jit compiles committed and uncommitted
        # inputs separately, so a resumed run would otherwise compile its epoch twice.
        return jax.device_put(tree, jax.devices()[0])
    sharding = NamedSharding(env_mesh(), spec)
    return jax.tree_util.tree_map(lambda x: jax.device_put(x, sharding), tree)


def check_divisible(num_envs: int) -> None:
    n = jax.device_count()
    if num_envs % n:
        raise ValueError(f"num_envs={num_envs} must be a multiple of the {n} visible devices (--set num_envs=...)")


def shard_params(params):
    """Env params with leading axis B: split B over devices."""
    return _put(params, PartitionSpec("envs"))


def replicate(tree):
    """Arrays replicated on every device (committed to the one device there is)."""
    return _put(tree, PartitionSpec())


def shard_runner(runner):
    """Env/agent states split over devices along B; networks, optimisers, replay and counters replicated."""
    if jax.device_count() == 1:
        return _put(runner, PartitionSpec())
    check_divisible(runner.true_pose.shape[0])
    batched = {"env": runner.env, "agent": runner.agent, "true_pose": runner.true_pose}
    batched = _put(batched, PartitionSpec("envs"))
    rest = _put(runner.replace(env=None, agent=None, true_pose=None), PartitionSpec())
    return rest.replace(**batched)


def maybe_initialize_distributed() -> None:
    """Join a multi-host run when JAX_COORDINATOR, JAX_NUM_PROCESSES and JAX_PROCESS_ID are set (no-op otherwise)."""
    import os

    addr = os.environ.get("JAX_COORDINATOR")
    if not addr:
        return
    jax.distributed.initialize(coordinator_address=addr, num_processes=int(os.environ["JAX_NUM_PROCESSES"]),
                               process_id=int(os.environ["JAX_PROCESS_ID"]))
