"""The networks built from their configs (`tvenet_jax.core.config`, re-exported here): the mapper selector, the
exportable networks by name, and the agent's four networks (`Nets`).

`NetworksConfig()` holds the paper defaults (S = 128, V = 64, ResT-Lite, G = 240, GRU 256);
`NetworksConfig.small()` a variant that trains on a 2-core CPU (S = 64, V = 32, ResT dims 32/64/128/256,
ResNet widths 32/64/128/256, G = 64, GRU 128); `NetworksConfig.tiny()` the smallest config for tests.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from tvenet_jax.core.config import (  # noqa: F401  (re-exported)
    MAPPER_KINDS,
    MapperConfig,
    NetworksConfig,
    config_for,
    require,
)
from tvenet_jax.networks.base import Network
from tvenet_jax.networks.global_policy import make_global_policy
from tvenet_jax.networks.local_policy import LocalPolicyNetwork, make_local_policy
from tvenet_jax.networks.pose import make_pose
from tvenet_jax.networks.resnet import make_resnet_mapper
from tvenet_jax.networks.tfpm import make_tfpm

_MAKERS = {"tfpm": make_tfpm, "resnet18": make_resnet_mapper, "pose": make_pose,
           "global_policy": make_global_policy, "local_policy": make_local_policy}


def make_mapper(cfg: MapperConfig = MapperConfig()) -> Network:
    """The mapper named by `cfg.kind`: `apply(variables, rgb [B, S, S, 3]) -> MapperOutput`."""
    return make_tfpm(cfg.tfpm) if cfg.kind == "tfpm" else make_resnet_mapper(cfg.resnet18)


def make_networks(cfg: NetworksConfig) -> dict[str, Network]:
    """The exportable networks by name: `tfpm`, `resnet18`, `pose`, `global_policy`, `local_policy`."""
    return {name: make(config_for(name, cfg)) for name, make in _MAKERS.items()}


def make_network(name: str, cfg) -> Network | LocalPolicyNetwork:
    """Factory by name (see `make_networks`); `cfg` is a NetworksConfig or that network's config."""
    require(name in _MAKERS, f"unknown network {name!r}; expected one of {sorted(_MAKERS)}")
    return _MAKERS[name](config_for(name, cfg))


class Nets:
    """The four networks of the agent (configured mapper, pose estimator, global and local policy)."""

    def __init__(self, cfg: NetworksConfig, compute_dtype: str | None = None):
        """compute_dtype: `Network.compute_dtype` of all four (None: float32)."""
        at = lambda net: dataclasses.replace(net, compute_dtype=compute_dtype)  # noqa: E731
        self.mapper = at(make_mapper(cfg.mapper))
        self.pose = at(make_pose(cfg.pose))
        self.global_policy = at(make_global_policy(cfg.global_policy))
        self.local_policy = at(make_local_policy(cfg.local_policy))

    def init(self, key) -> dict:
        """Variables of the agent; `pose_gate` float32 (1 once the pose estimator beats odometry on fresh frames)."""
        k = jax.random.split(key, 4)
        return {
            "mapper": self.mapper.init(k[0]),
            "pose": self.pose.init(k[1]),
            "global_policy": self.global_policy.init(k[2]),
            "local_policy": self.local_policy.init(k[3]),
            "pose_gate": jnp.float32(0.0),
        }
