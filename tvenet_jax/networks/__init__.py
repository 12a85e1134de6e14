"""Learnable networks (Flax linen, NHWC): mappers (TFPM, ResNet-18), pose estimator, global/local policies, aux.

Each factory `make_<name>(cfg) -> Network` returns a frozen `(init, apply)` pair; see `base.Network`.
"""

from tvenet_jax.networks.aux import AuxConfig, AuxModel, AuxOutput, make_aux_model, transfer_encoder
from tvenet_jax.networks.base import Network, TensorSpec, param_count
from tvenet_jax.networks.factory import (
    MapperConfig,
    Nets,
    NetworksConfig,
    config_for,
    make_mapper,
    make_network,
    make_networks,
)
from tvenet_jax.networks.global_policy import GlobalPolicy, GlobalPolicyConfig, make_global_policy
from tvenet_jax.networks.layers import IMAGE_MEAN, IMAGE_STD, MapperOutput
from tvenet_jax.networks.local_policy import (
    Buckets,
    LocalPolicy,
    LocalPolicyConfig,
    LocalPolicyNetwork,
    make_local_policy,
)
from tvenet_jax.networks.pose import PoseConfig, PoseEstimator, make_pose
from tvenet_jax.networks.resnet import (
    ResNet18,
    ResNetEncoder,
    ResNetMapper,
    ResNetMapperConfig,
    make_resnet_mapper,
)
from tvenet_jax.networks.rest import ResT, ResTConfig, rest_lite, rest_reference_param_count, rest_small
from tvenet_jax.networks.tfpm import TFPM, TFPMConfig, make_tfpm

__all__ = [
    "AuxConfig", "AuxModel", "AuxOutput", "Buckets", "GlobalPolicy", "GlobalPolicyConfig", "IMAGE_MEAN",
    "IMAGE_STD", "LocalPolicy", "LocalPolicyConfig", "LocalPolicyNetwork", "MapperConfig", "MapperOutput", "Nets",
    "Network", "NetworksConfig", "PoseConfig", "PoseEstimator", "ResNet18", "ResNetEncoder", "ResNetMapper",
    "ResNetMapperConfig", "ResT", "ResTConfig", "TFPM", "TFPMConfig", "TensorSpec", "config_for", "make_aux_model",
    "make_global_policy", "make_local_policy", "make_mapper", "make_network", "make_networks", "make_pose",
    "make_resnet_mapper", "make_tfpm", "param_count", "rest_lite", "rest_reference_param_count", "rest_small",
    "transfer_encoder",
]
