"""The configuration, defined once and shared by the trainer, the JAX agent, the export and the robot runtime.

Plain frozen dataclasses (standard library only): the map layout (`MapConfig`), every network's hyper-parameters
(`NetworksConfig` and its parts, which the Flax networks in `tvenet_jax.networks` and their torch mirrors in
`tvenet_jax.deploy.torch_modules` are built from) and the agent's settings (`AgentConfig`, built from a
`TrainConfig` by `agent_config`), and the sections of the TrainConfig that need nothing of the simulator (scenes,
rewards, planner, mapper training, aux, evaluation). Derived values (image sizes, goal grid, map geometries) are
properties computed from the one field that holds them. `to_dict` / `from_dict` round-trip any of them through JSON
(the export's manifest carries the `AgentConfig` the runtime reads back).
"""

from __future__ import annotations

import dataclasses
import math
import typing

from tvenet_jax.constants import MAP_RES_M, NUM_ACTIONS, NUM_SEMANTIC_CLASSES
from tvenet_jax.core.frames import EgoGeometry, MapGeometry, array_namespace
from tvenet_jax.core.localize import LocalizeConfig
from tvenet_jax.core.modes import GOAL_MASKS, GOAL_POINTS, GOAL_UNTIL
from tvenet_jax.core.pose_rule import REGISTER_POSE_MODES

# ImageNet normalisation applied inside every image network (Flax and torch alike), and the norm layers' epsilon.
IMAGE_MEAN = (0.485, 0.456, 0.406)
IMAGE_STD = (0.229, 0.224, 0.225)
NORM_EPS = 1e-5
REGISTER_MODES = ("max", "avg")


class ConfigError(ValueError):
    """A config (file, dotted override or JSON tree) that cannot be used; the message names the key and the fix."""


def require(cond: bool, msg: str) -> None:
    """Config validation: raise a ValueError with `msg` (which names the field and the fix) unless `cond`."""
    if not cond:
        raise ValueError(msg)


# ------------------------------------------------------------------------------------------------- maps


@dataclasses.dataclass(frozen=True)
class MapConfig:
    """Static map layout: global M x M, ego V x V, cell size; registration: 'avg' (OccAnt's moving average with
    weight `register_beta` on the old value where the new view's explored probability exceeds
    `register_explored`) or 'max' (ANS: one false positive is permanent). The map frame puts the map's centre at
    the origin (`mapg`)."""

    map_size: int = 480
    ego_size: int = 64
    res: float = MAP_RES_M
    register_mode: str = "avg"
    register_beta: float = 0.9
    register_explored: float = 0.6

    @property
    def mapg(self) -> MapGeometry:
        return MapGeometry.centered(self.map_size, self.res, (0.0, 0.0))

    @property
    def ego(self) -> EgoGeometry:
        return EgoGeometry(self.ego_size, self.res)


# --------------------------------------------------------------------------------------------- networks

RESNET18_WIDTHS = (64, 128, 256, 512)
MAPPER_KINDS = ("tfpm", "resnet18")


def check_norm(owner: str, norm: str, groups: int, widths: tuple[int, ...]) -> None:
    require(norm in ("batch", "group"), f"{owner}.norm must be 'batch' or 'group', got {norm!r}")
    if norm == "group":
        bad = [w for w in widths if w % groups]
        require(not bad, f"{owner}.groups={groups} must divide every width {widths} (fails for {bad})")


@dataclasses.dataclass(frozen=True)
class ResTConfig:
    """ResT hyper-parameters (defaults: ResT-Lite)."""

    dims: tuple[int, int, int, int] = (64, 128, 256, 512)
    depths: tuple[int, int, int, int] = (2, 2, 2, 2)
    heads: tuple[int, int, int, int] = (1, 2, 4, 8)
    sr_ratios: tuple[int, int, int, int] = (8, 4, 2, 1)
    mlp_ratio: float = 4.0
    qkv_bias: bool = True
    apply_transform: bool = True

    def __post_init__(self):
        for field in ("dims", "depths", "heads", "sr_ratios"):
            v = getattr(self, field)
            require(
                len(v) == 4 and all(int(a) >= 1 for a in v),
                f"ResTConfig.{field} must be 4 positive ints (one per stage), got {v}",
            )
        for i, (d, h) in enumerate(zip(self.dims, self.heads, strict=True)):
            require(d % h == 0, f"ResTConfig.dims[{i}]={d} must be divisible by heads[{i}]={h}")
        require(self.dims[0] % 2 == 0, f"ResTConfig.dims[0]={self.dims[0]} must be even (stem uses C/2)")


def rest_lite(dims: tuple[int, int, int, int] | None = None) -> ResTConfig:
    """ResT-Lite: dims 64/128/256/512, depths 2/2/2/2, heads 1/2/4/8, sr 8/4/2/1 (`dims` overrides widths)."""
    return ResTConfig(dims=tuple(dims) if dims else (64, 128, 256, 512))


def rest_small(dims: tuple[int, int, int, int] | None = None) -> ResTConfig:
    """ResT-Small: as ResT-Lite with depths 2/2/6/2."""
    return ResTConfig(dims=tuple(dims) if dims else (64, 128, 256, 512), depths=(2, 2, 6, 2))


@dataclasses.dataclass(frozen=True)
class TFPMConfig:
    """TFPM mapper settings. `neck_dims` are the merge widths for i = 3, 2, 1 (the last is f_m's width)."""

    image_size: int = 128
    map_size: int = 64
    extractor: ResTConfig = dataclasses.field(default_factory=rest_lite)
    neck_dims: tuple[int, int, int] = (128, 64, 32)
    neck_convs: int = 2
    head_hidden: int = 16

    def __post_init__(self):
        require(
            self.image_size >= 32 and self.image_size % 32 == 0,
            f"TFPMConfig.image_size={self.image_size} must be a positive multiple of 32 (stride of f4)",
        )
        require(self.map_size >= 1, f"TFPMConfig.map_size={self.map_size} must be positive")
        require(len(self.neck_dims) == 3, f"TFPMConfig.neck_dims needs 3 widths, got {self.neck_dims}")


@dataclasses.dataclass(frozen=True)
class ResNetMapperConfig:
    """OccAnt-RGB-style baseline mapper settings (ResNet-18 + U-Net decoder)."""

    image_size: int = 128
    map_size: int = 64
    widths: tuple[int, int, int, int] = RESNET18_WIDTHS
    norm: str = "batch"
    groups: int = 16
    neck_dims: tuple[int, int, int] = (128, 64, 32)
    neck_convs: int = 2
    head_hidden: int = 16

    def __post_init__(self):
        require(
            self.image_size >= 32 and self.image_size % 32 == 0,
            f"ResNetMapperConfig.image_size={self.image_size} must be a positive multiple of 32",
        )
        require(len(self.neck_dims) == 3, f"ResNetMapperConfig.neck_dims needs 3 widths, got {self.neck_dims}")
        check_norm("ResNetMapperConfig", self.norm, self.groups, tuple(self.widths) + tuple(self.neck_dims))


@dataclasses.dataclass(frozen=True)
class PoseConfig:
    map_size: int = 64
    channels: tuple[int, int, int] = (64, 32, 16)
    hidden: int = 1024
    head_hidden: int = 128
    dropout: float = 0.5

    def __post_init__(self):
        require(self.map_size >= 22, f"PoseConfig.map_size={self.map_size} must be >= 22 (three valid 4x4/2 convs)")
        require(len(self.channels) == 3, f"PoseConfig.channels needs 3 widths, got {self.channels}")
        require(0.0 <= self.dropout < 1.0, f"PoseConfig.dropout={self.dropout} must be in [0, 1)")


@dataclasses.dataclass(frozen=True)
class GlobalPolicyConfig:
    """`goal_grid=0` means ceil(G / 8) (30 for G = 240). `in_channels`: 4 is the paper's view (obstacles,
    explored, current position, visited); 5 adds the robot's nearness by path on the planner's grid,
    max(0, 1 - d / `distance_scale_m`) (0 where unreachable), so each goal cell's logit can see how far away it is:
    the actor's receptive field spans a few metres of the map, the robot's marker is outside it for most cells."""

    map_size: int = 240
    in_channels: int = 4
    goal_grid: int = 0
    actor_channels: tuple[int, int, int, int] = (32, 64, 64, 64)
    critic_channels: tuple[int, int, int, int, int] = (32, 64, 64, 64, 32)
    critic_hidden: int = 256
    distance_scale_m: float = 8.0

    def __post_init__(self):
        require(self.map_size >= 16, f"GlobalPolicyConfig.map_size={self.map_size} must be >= 16")
        require(
            len(self.actor_channels) == 4,
            f"GlobalPolicyConfig.actor_channels needs 4 widths, got {self.actor_channels}",
        )
        require(
            len(self.critic_channels) == 5,
            f"GlobalPolicyConfig.critic_channels needs 5 widths, got {self.critic_channels}",
        )
        require(self.goal_grid >= 0, f"GlobalPolicyConfig.goal_grid={self.goal_grid} must be >= 0 (0: G/8)")
        require(
            self.in_channels in (4, 5),
            f"GlobalPolicyConfig.in_channels={self.in_channels}: use 4 (the paper's view) or 5 (plus path nearness)",
        )
        require(
            self.distance_scale_m > 0,
            f"GlobalPolicyConfig.distance_scale_m={self.distance_scale_m}: must be > 0 metres",
        )

    @property
    def distance_channel(self) -> bool:
        """The view's 5th channel: the robot's nearness by path (`in_channels` 5)."""
        return self.in_channels == 5

    @property
    def grid(self) -> int:
        """Goal grid side actually used."""
        return self.goal_grid or math.ceil(self.map_size / 8)


@dataclasses.dataclass(frozen=True)
class Buckets:
    """Value range and bucket count of one bucketed embedding (OccAnt's defaults below)."""

    low: float
    high: float
    count: int
    log_scale: bool = False

    def __post_init__(self):
        require(self.count >= 1 and self.high > self.low, f"Buckets needs count >= 1 and high > low, got {self}")
        require(not self.log_scale or self.low > 0, f"Buckets with log_scale needs low > 0, got {self}")

    def index(self, x):
        """int32 bucket ids of float values `x` (numpy or jax arrays)."""
        xp = array_namespace(x)
        x = x.astype(xp.float32)
        lo, hi = self.low, self.high
        if self.log_scale:
            x, lo, hi = xp.log2(x), math.log2(lo), math.log2(hi)
        x = self.count * (x - lo) / (hi - lo)
        return xp.clip(x, 0, self.count - 1).astype(xp.int32)


@dataclasses.dataclass(frozen=True)
class LocalPolicyConfig:
    image_size: int = 128
    widths: tuple[int, int, int, int] = RESNET18_WIDTHS
    norm: str = "group"
    groups: int = 16
    feature_dim: int = 256
    embed_dim: int = 32
    rho_buckets: Buckets = Buckets(0.0625, 4.0, 6, log_scale=True)
    phi_buckets: Buckets = Buckets(-math.pi, math.pi, 72)
    t_buckets: Buckets = Buckets(0.0, 1001.0, 30)
    hidden: int = 256
    num_actions: int = NUM_ACTIONS

    def __post_init__(self):
        require(self.image_size >= 32, f"LocalPolicyConfig.image_size={self.image_size} must be >= 32")
        check_norm("LocalPolicyConfig", self.norm, self.groups, tuple(self.widths))


@dataclasses.dataclass(frozen=True)
class AuxConfig:
    fpn_dim: int = 64
    num_classes: int = NUM_SEMANTIC_CLASSES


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


@dataclasses.dataclass(frozen=True)
class NetworksConfig:
    """One config object for all networks. `NetworksConfig()` holds the paper defaults (S = 128, V = 64, ResT-Lite,
    G = 240, GRU 256); `small()` a variant that trains on a 2-core CPU; `tiny()` the smallest config for tests."""

    mapper: MapperConfig = MapperConfig()
    pose: PoseConfig = PoseConfig()
    global_policy: GlobalPolicyConfig = GlobalPolicyConfig()
    local_policy: LocalPolicyConfig = LocalPolicyConfig()
    aux: AuxConfig = AuxConfig()

    def __post_init__(self):
        v = self.mapper.map_size
        require(
            self.pose.map_size == v,
            f"NetworksConfig.pose.map_size={self.pose.map_size} must equal the mapper's map_size={v}",
        )

    @classmethod
    def small(cls, kind: str = "tfpm", ego_size: int = 32) -> NetworksConfig:
        """S = 64, V = 32, ResT dims 32/64/128/256, ResNet widths 32/64/128/256, G = 64, GRU 128."""
        s, v, g = 64, ego_size, 64
        dims = (32, 64, 128, 256)
        return cls(
            mapper=MapperConfig(
                kind=kind,
                tfpm=TFPMConfig(image_size=s, map_size=v, extractor=rest_lite(dims)),
                resnet18=ResNetMapperConfig(image_size=s, map_size=v, widths=dims, groups=8),
            ),
            pose=PoseConfig(map_size=v),
            global_policy=GlobalPolicyConfig(
                map_size=g, actor_channels=(16, 32, 32, 32), critic_channels=(16, 32, 32, 32, 16), critic_hidden=64
            ),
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
                tfpm=TFPMConfig(
                    image_size=s,
                    map_size=v,
                    neck_dims=neck,
                    neck_convs=1,
                    head_hidden=8,
                    extractor=ResTConfig(dims=dims, depths=(1, 1, 1, 1)),
                ),
                resnet18=ResNetMapperConfig(
                    image_size=s, map_size=v, widths=dims, groups=4, neck_dims=neck, neck_convs=1, head_hidden=8
                ),
            ),
            pose=PoseConfig(map_size=v, channels=(16, 8, 8), hidden=64, head_hidden=16),
            global_policy=GlobalPolicyConfig(
                map_size=32,
                goal_grid=3,
                actor_channels=(8, 16, 16, 16),
                critic_channels=(8, 16, 16, 16, 8),
                critic_hidden=16,
            ),
            local_policy=LocalPolicyConfig(
                image_size=32, widths=dims, groups=4, feature_dim=32, embed_dim=8, hidden=16
            ),
            aux=AuxConfig(fpn_dim=16),
        )


NETWORK_NAMES = ("tfpm", "resnet18", "pose", "global_policy", "local_policy")


def config_for(name: str, cfg) -> object:
    """The sub-config of network `name` in a NetworksConfig (or `cfg` itself when it is already one)."""
    if not isinstance(cfg, NetworksConfig):
        return cfg
    table = {
        "tfpm": cfg.mapper.tfpm,
        "resnet18": cfg.mapper.resnet18,
        "pose": cfg.pose,
        "global_policy": cfg.global_policy,
        "local_policy": cfg.local_policy,
    }
    require(name in table, f"unknown network {name!r}; expected one of {sorted(table)}")
    return table[name]


# ----------------------------------------------------------------------------------------- training
# The parts of `training.config.TrainConfig` that need nothing of the simulator (TrainConfig itself holds the
# simulator's EnvConfig and the PPO configs, which stay with `sim` and `training.ppo` for now).


@dataclasses.dataclass(frozen=True)
class SceneSetConfig:
    """Procedurally generated scenes for training (split train) and held-out evaluation (split val)."""

    train_count: int = 16
    val_count: int = 4
    min_rooms: int = 1
    max_rooms: int = 8
    min_area: float = 15.0
    max_area: float = 150.0
    cache_dir: str = ""  # default: <workdir>/scenes
    dir: str = ""  # a folder of your own .xml scenes instead of generated ones (`training.scene_set.ensure_scenes`)


@dataclasses.dataclass(frozen=True)
class RewardConfig:
    """Eq. (13) local reward and eq. (14) global reward scales."""

    slack: float = -0.3  # C0 per step
    collision: float = -1.0  # C1
    success_radius: float = 0.25
    coverage: float = 0.02  # C2 per m² newly covered (ANS); OccAnt's 1e-4 per cell is 0.04 per m²
    max_progress: float = 0.35  # |geodesic progress| per step is clipped to this (m): a step moves ~0.25 m


@dataclasses.dataclass(frozen=True)
class ImitationConfig:
    """Local Policy warm start from the planner's direction. On the policy's own rollouts, each step whose
    long-term goal was reachable is labelled with the planner's action (turn towards the short-term goal while
    its bearing exceeds `cone_deg`, else FORWARD), and the local PPO loss adds `coef` x the cross-entropy to it,
    decaying linearly to 0 over `decay_steps` env steps per env (0: constant). RL alone first learns "don't
    drive" (docs/RESULTS.md); ANS trains its local policy by imitation only; this starts like ANS and hands over
    to eq. 13. coef 0 and warmup_steps 0 are the paper's pure RL.

    The Global Policy's counterpart (`agents.tvenet.frontier_goal_index`; off by default): each decision is labelled
    with the goal cell of the frontier nearest by path (at least `global_min_goal_m` away where one is), and the
    global PPO loss adds `global_coef` x the cross-entropy to it, decaying linearly to 0 over `global_decay_steps`
    env steps per env (0: constant)."""

    coef: float = 1.0
    decay_steps: int = 25_000
    cone_deg: float = 15.0
    global_coef: float = 0.0
    global_decay_steps: int = 25_000
    global_min_goal_m: float = 1.0
    # Warm start before the first rollout (`training.imitation.warm_start_local`; 0 steps: none) on the frames
    # the Aux stage renders: cheap, the encoder's features are computed once.
    warmup_steps: int = 300
    warmup_batch: int = 16
    warmup_seq: int = 8
    warmup_lr: float = 1e-3

    def weight(self, env_steps):
        """The Local Policy's coefficient after `env_steps` steps per env (jax or numpy scalar)."""
        return _linear_decay(self.coef, self.decay_steps, env_steps)

    def global_weight(self, env_steps):
        """The Global Policy's coefficient after `env_steps` steps per env."""
        return _linear_decay(self.global_coef, self.global_decay_steps, env_steps)


def _linear_decay(coef: float, decay_steps: int, env_steps):
    if decay_steps <= 0:
        return coef
    return coef * array_namespace(env_steps).clip(1.0 - env_steps / decay_steps, 0.0, 1.0)


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    downsample: int = 4
    num_iters: int = 0  # 0: enough sweeps for an exact field
    step_m: float = 0.5  # short-term goal distance along the path (OccAnt: 0.5 m)
    robot_radius: float = 0.12
    stg_timeout: int = 12  # steps a short-term goal is held before replanning (also on arrival / new goal)


@dataclasses.dataclass(frozen=True)
class TMFConfig:
    """Training Mapper First: mapper updates per mapper epoch = clip(start * (loss / loss0) ** power, min, start)."""

    enabled: bool = True
    start_updates: int = 400
    min_updates: int = 10
    power: float = 2.0
    fixed_updates: int = 10  # used when TMF is off


@dataclasses.dataclass(frozen=True)
class MapperTrainConfig:
    lr: float = 1e-3
    replay_size: int = 40_000
    batch_size: int = 180
    pose_loss_coef: float = 1.0
    max_grad_norm: float = 1.0
    occupied_pos_weight: float = 1.0  # weight of occupied-cell positives in the BCE; 1.0 = the paper's plain BCE
    tmf: TMFConfig = TMFConfig()
    # Put the `aux.frames` random views of the training apartments (rendered for the Aux stage anyway) with their
    # smoothed ground-truth ego maps into the replay before the first rollout: the first TMF phases then see
    # varied views instead of a few hundred frames of one start. Not in the paper (False = the paper).
    seed_views: bool = False
    # Mapper updates on the seeded views before the first rollout (TMF's "mapper first" taken to the random views:
    # the supervised mapper learns from varied views before the policies act on its maps). 0 = none (the paper).
    pretrain_updates: int = 0


@dataclasses.dataclass(frozen=True)
class AuxTrainConfig:
    """Aux task pretraining of the visual encoder (classification + segmentation of rendered frames)."""

    enabled: bool = True
    frames: int = 2048  # rendered frames collected for the stage
    steps: int = 1000
    batch_size: int = 32
    lr: float = 1e-3


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    """End-of-run evaluation: `episodes` episodes of `steps` steps over `scenes` apartments of `split` (test for
    reported numbers; val only for model selection)."""

    episodes: int = 20
    steps: int = 500
    split: str = "test"
    scenes: int = 10


# ------------------------------------------------------------------------------------------------ agent


@dataclasses.dataclass(frozen=True)
class AgentConfig:
    """The agent's settings (a view of the TrainConfig, `agent_config`), read alike by the JAX agent
    (`agents.tvenet`) and the robot runtime (`deploy.runtime`, from the export's manifest). `goal_mask`: 'frontier'
    restricts long-term goals to goal cells holding frontier of the agent's map (all cells while it has none),
    'none' allows every cell; `goal_point`: where a chosen goal cell sends the planner, its centre ('centre', the
    paper) or its frontier cell nearest by path ('frontier', `agents.tvenet.frontier_point`); `goal_until`: how long
    a goal is held, `local_steps` ('period', the paper; the only one training supports) or until it is reached or its
    cell holds no frontier, at most `local_steps` ('arrival', evaluation and runtime only); `register_pose`: one
    of `core.pose_rule.REGISTER_POSE_MODES`; `marker_radius`: the robot's disk in the Global Policy's view (G
    cells); `horizon`: the training episodes' length — the Local Policy's step input is held at `horizon - 1` past
    it, because its step embedding never saw later steps in training (0: no limit); `teacher_cone_deg`: the Local
    Policy's imitation cone (`ImitationConfig.cone_deg`), for the `teacheraction` diagnostic."""

    maps: MapConfig
    nets: NetworksConfig
    local_steps: int = 25
    planner_downsample: int = 4
    planner_iters: int = 0
    step_m: float = 0.5
    robot_radius: float = 0.12
    allow_stop: bool = False
    register_pose: str = "gated"
    cam_forward: float = 0.05
    far: float = 10.0
    success_radius: float = 0.25
    stg_timeout: int = 12
    goal_mask: str = "frontier"
    goal_point: str = "centre"
    goal_until: str = "period"
    frontier_min_unknown: int = 8
    marker_radius: float = 2.0
    localize: LocalizeConfig = LocalizeConfig()
    horizon: int = 0
    teacher_cone_deg: float = ImitationConfig.cone_deg

    def __post_init__(self):
        def need(ok, field, fix):
            require(ok, f"AgentConfig.{field}={getattr(self, field)!r}: {fix}")

        m = self.maps
        require(m.register_mode in REGISTER_MODES, f"MapConfig.register_mode={m.register_mode!r}: use 'max' or 'avg'")
        require(0.0 <= m.register_beta <= 1.0, f"MapConfig.register_beta={m.register_beta!r}: must be in [0, 1]")
        require(
            0.0 <= m.register_explored < 1.0, f"MapConfig.register_explored={m.register_explored!r}: must be in [0, 1)"
        )
        require(
            m.map_size % self.nets.global_policy.map_size == 0,
            f"GlobalPolicyConfig.map_size={self.nets.global_policy.map_size}: must divide map_size={m.map_size}",
        )
        need(self.register_pose in REGISTER_POSE_MODES, "register_pose", f"use one of {REGISTER_POSE_MODES}")
        need(self.goal_mask in GOAL_MASKS, "goal_mask", f"use one of {GOAL_MASKS}")
        need(self.goal_point in GOAL_POINTS, "goal_point", f"use one of {GOAL_POINTS}")
        need(self.goal_until in GOAL_UNTIL, "goal_until", f"use one of {GOAL_UNTIL}")
        need(self.stg_timeout >= 1, "stg_timeout", "must be >= 1")
        need(self.success_radius > 0, "success_radius", "must be > 0 metres")
        need(self.marker_radius >= 0, "marker_radius", "must be >= 0 G cells")
        need(self.planner_downsample >= 1, "planner_downsample", "must be a positive int")
        need(self.planner_iters >= 0, "planner_iters", "must be >= 0 (0 = enough sweeps for an exact field)")
        need(math.isfinite(self.step_m) and self.step_m > 0, "step_m", "must be a finite distance > 0 metres")
        need(math.isfinite(self.robot_radius) and self.robot_radius >= 0, "robot_radius",
             "must be a finite radius >= 0 metres")
        need(self.local_steps >= 1, "local_steps", "must be >= 1")
        need(self.horizon >= 0, "horizon", "must be >= 0 steps (0 = no limit)")
        need(0 < self.teacher_cone_deg < 180, "teacher_cone_deg", "must be in (0, 180) degrees")

    def policy_step(self, t: int) -> int:
        """The step index the Local Policy sees at episode step t (held at `horizon - 1` past the horizon)."""
        return t if self.horizon <= 0 else min(t, self.horizon - 1)

    # derived once from the field that holds each value
    @property
    def mapper_kind(self) -> str:
        return self.nets.mapper.kind

    @property
    def image_size(self) -> int:
        """Square RGB side S of the mapper's input."""
        return self.nets.mapper.image_size

    @property
    def lp_image_size(self) -> int:
        """Square RGB side of the local policy's input."""
        return self.nets.local_policy.image_size

    @property
    def global_map_size(self) -> int:
        """G, the Global Policy's input side."""
        return self.nets.global_policy.map_size

    @property
    def goal_grid(self) -> int:
        return self.nets.global_policy.grid

    @property
    def lp_hidden(self) -> int:
        """GRU width of the local policy."""
        return self.nets.local_policy.hidden


# PlannerConfig field -> the AgentConfig field it sets (`agent_config`); what `planner_overrides` accepts.
PLANNER_FIELDS = {"downsample": "planner_downsample", "num_iters": "planner_iters", "step_m": "step_m",
                  "robot_radius": "robot_radius", "stg_timeout": "stg_timeout"}


def planner_overrides(pairs) -> dict:
    """AgentConfig changes from `KEY=VALUE` strings over PlannerConfig's fields (e.g. ['downsample=2',
    'robot_radius=0.1']), typed as PlannerConfig's defaults; a ValueError names an unknown key or a bad value."""
    defaults = PlannerConfig()
    out = {}
    for pair in pairs or ():
        key, sep, raw = pair.partition("=")
        key = key.strip().removeprefix("planner.")
        require(sep == "=" and key in PLANNER_FIELDS,
                f"planner setting {pair!r}: use KEY=VALUE with KEY one of {', '.join(PLANNER_FIELDS)}")
        kind = type(getattr(defaults, key))
        try:
            value = kind(raw) if kind is float else int(raw)
        except ValueError:
            raise ValueError(f"planner setting {pair!r}: {key} takes {'a number' if kind is float else 'an int'}"
                             ) from None
        out[PLANNER_FIELDS[key]] = value
    return out


def agent_config(cfg) -> AgentConfig:
    """The agent's view of a `training.config.TrainConfig` (read by attribute, so this module needs no import of it)."""
    return AgentConfig(
        maps=cfg.maps,
        nets=cfg.nets,
        local_steps=cfg.local_steps,
        **{field: getattr(cfg.planner, key) for key, field in PLANNER_FIELDS.items()},
        allow_stop=cfg.allow_stop,
        register_pose=cfg.register_pose,
        cam_forward=cfg.env.robot.cam_forward,
        far=cfg.env.far,
        success_radius=cfg.rewards.success_radius,
        goal_mask=cfg.goal_mask,
        goal_point=cfg.goal_point,
        localize=cfg.localize,
        horizon=cfg.episode_steps,
        teacher_cone_deg=cfg.imitation.cone_deg,
    )


# ------------------------------------------------------------------------------------------ JSON round trip


def to_dict(cfg) -> dict:
    return dataclasses.asdict(cfg)


def from_dict(cls, data: dict, where: str = "config"):
    """Rebuild a dataclass tree from `to_dict` output (lists back to tuples); unknown or missing required keys
    raise ConfigError naming the key."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected an object for {cls.__name__}, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{where}: unknown keys {unknown} (written by another version?)")
    missing = sorted(
        n
        for n, f in fields.items()
        if n not in data and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    )
    if missing:
        raise ConfigError(f"{where}: missing keys {missing}")
    kwargs = {}
    for name, value in data.items():
        typ = hints[name]
        if dataclasses.is_dataclass(typ):
            kwargs[name] = from_dict(typ, value, f"{where}.{name}")
        elif isinstance(value, list):
            kwargs[name] = _to_tuple(value)
        else:
            kwargs[name] = value
    return cls(**kwargs)


def _to_tuple(v):
    return tuple(_to_tuple(x) for x in v) if isinstance(v, list) else v
