"""One config object for all networks, and the mapper selector.

`NetworksConfig()` holds the paper defaults (S = 128, V = 64, ResT-Lite, G = 240, GRU 256);
`NetworksConfig.small()` a variant that trains on a 2-core CPU (S = 64, V = 32, ResT dims 32/64/128/256,
ResNet widths 32/64/128/256, G = 64, GRU 128); `NetworksConfig.tiny()` the smallest config for tests.
"""

from __future__ import annotations

import dataclasses

from tvenet_jax.networks.aux import AuxConfig
from tvenet_jax.networks.base import Network, require
from tvenet_jax.networks.global_policy import GlobalPolicyConfig, make_global_policy
from tvenet_jax.networks.local_policy import LocalPolicyConfig, LocalPolicyNetwork, make_local_policy
from tvenet_jax.networks.pose import PoseConfig, make_pose
from tvenet_jax.networks.resnet import ResNetMapperConfig, make_resnet_mapper
from tvenet_jax.networks.rest import ResTConfig, rest_lite
from tvenet_jax.networks.tfpm import TFPMConfig, make_tfpm

MAPPER_KINDS = ("tfpm", "resnet18")


@dataclasses.dataclass(frozen=True)
class MapperConfig:
    """`kind` picks `tfpm` (TVENet) or `resnet18` (OccAnt-RGB baseline); both keep their own settings."""

    kind: str = "tfpm"
    tfpm: TFPMConfig = TFPMConfig()
    resnet18: ResNetMapperConfig = ResNetMapperConfig()

    def __post_init__(self):
        require(self.kind in MAPPER_KINDS, f"MapperConfig.kind must be one of {MAPPER_KINDS}, got {self.kind!r}")

    @property
    def active(self) -> TFPMConfig | ResNetMapperConfig:
        return self.tfpm if self.kind == "tfpm" else self.resnet18

    @property
    def image_size(self) -> int:
        return self.active.image_size

    @property
    def map_size(self) -> int:
        return self.active.map_size


def make_mapper(cfg: MapperConfig = MapperConfig()) -> Network:
    """The mapper named by `cfg.kind`: `apply(variables, rgb [B, S, S, 3]) -> MapperOutput`."""
    return make_tfpm(cfg.tfpm) if cfg.kind == "tfpm" else make_resnet_mapper(cfg.resnet18)


@dataclasses.dataclass(frozen=True)
class NetworksConfig:
    mapper: MapperConfig = MapperConfig()
    pose: PoseConfig = PoseConfig()
    global_policy: GlobalPolicyConfig = GlobalPolicyConfig()
    local_policy: LocalPolicyConfig = LocalPolicyConfig()
    aux: AuxConfig = AuxConfig()

    def __post_init__(self):
        v = self.mapper.map_size
        require(self.pose.map_size == v,
                f"NetworksConfig.pose.map_size={self.pose.map_size} must equal the mapper's map_size={v}")

    @classmethod
    def small(cls, kind: str = "tfpm", ego_size: int = 32) -> NetworksConfig:
        s, v, g = 64, ego_size, 64
        dims = (32, 64, 128, 256)
        return cls(
            mapper=MapperConfig(
                kind=kind,
                tfpm=TFPMConfig(image_size=s, map_size=v, extractor=rest_lite(dims)),
                resnet18=ResNetMapperConfig(image_size=s, map_size=v, widths=dims, groups=8)),
            pose=PoseConfig(map_size=v),
            global_policy=GlobalPolicyConfig(map_size=g, actor_channels=(16, 32, 32, 32),
                                             critic_channels=(16, 32, 32, 32, 16), critic_hidden=64),
            local_policy=LocalPolicyConfig(image_size=s, widths=dims, groups=8, feature_dim=128, hidden=128),
            aux=AuxConfig(fpn_dim=32),
        )

    @classmethod
    def tiny(cls, kind: str = "tfpm") -> NetworksConfig:
        """The smallest config that still runs every code path (ResT sr 8/4/2/1 and multi-head transform,
        BN and GN, goal-grid resize): S = 64, V = 32, ResT dims 16/32/64/128 with one block per stage, G = 32.
        For tests and smoke runs; compiles several times faster than `small()`."""
        s, v = 64, 32
        dims = (16, 32, 64, 128)
        neck = (32, 16, 16)
        return cls(
            mapper=MapperConfig(
                kind=kind,
                tfpm=TFPMConfig(image_size=s, map_size=v, neck_dims=neck, neck_convs=1, head_hidden=8,
                                extractor=ResTConfig(dims=dims, depths=(1, 1, 1, 1))),
                resnet18=ResNetMapperConfig(image_size=s, map_size=v, widths=dims, groups=4, neck_dims=neck,
                                            neck_convs=1, head_hidden=8)),
            pose=PoseConfig(map_size=v, channels=(16, 8, 8), hidden=64, head_hidden=16),
            global_policy=GlobalPolicyConfig(map_size=32, goal_grid=3, actor_channels=(8, 16, 16, 16),
                                             critic_channels=(8, 16, 16, 16, 8), critic_hidden=16),
            local_policy=LocalPolicyConfig(image_size=32, widths=dims, groups=4, feature_dim=32, embed_dim=8,
                                           hidden=16),
            aux=AuxConfig(fpn_dim=16),
        )

    def networks(self) -> dict[str, Network]:
        """The exportable networks by name: `tfpm`, `resnet18`, `pose`, `global_policy`, `local_policy`."""
        return {
            "tfpm": make_tfpm(self.mapper.tfpm),
            "resnet18": make_resnet_mapper(self.mapper.resnet18),
            "pose": make_pose(self.pose),
            "global_policy": make_global_policy(self.global_policy),
            "local_policy": make_local_policy(self.local_policy),
        }


def config_for(name: str, cfg) -> object:
    """The sub-config of network `name` in a NetworksConfig (or `cfg` itself when it is already one)."""
    if not isinstance(cfg, NetworksConfig):
        return cfg
    table = {"tfpm": cfg.mapper.tfpm, "resnet18": cfg.mapper.resnet18, "pose": cfg.pose,
             "global_policy": cfg.global_policy, "local_policy": cfg.local_policy}
    require(name in table, f"unknown network {name!r}; expected one of {sorted(table)}")
    return table[name]


def make_network(name: str, cfg) -> Network | LocalPolicyNetwork:
    """Factory by name (see `NetworksConfig.networks`); `cfg` is a NetworksConfig or that network's config."""
    makers = {"tfpm": make_tfpm, "resnet18": make_resnet_mapper, "pose": make_pose,
              "global_policy": make_global_policy, "local_policy": make_local_policy}
    require(name in makers, f"unknown network {name!r}; expected one of {sorted(makers)}")
    return makers[name](config_for(name, cfg))
