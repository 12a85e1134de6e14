"""The training configuration: one tree of frozen dataclasses, dotted overrides, JSON round trip.

Presets live in `train/configs/{default,debug,paper}.py` (`get_config()`); the command line overrides any leaf with
`--set a.b.c=value`. Unknown keys and values of the wrong type are errors that name the key and suggest the fix.
"""

from __future__ import annotations

import ast
import dataclasses
import difflib
import json
import typing
from pathlib import Path

from tvenet_jax.agents.base import MapConfig
from tvenet_jax.networks.factory import NetworksConfig
from tvenet_jax.sim.env import EnvConfig
from tvenet_jax.training.ppo import PPOConfig


class ConfigError(ValueError):
    pass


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


@dataclasses.dataclass(frozen=True)
class RewardConfig:
    """Eq. (13) local reward and eq. (14) global reward scales."""

    slack: float = -0.3  # C0 per step
    collision: float = -1.0  # C1
    success_radius: float = 0.25
    coverage: float = 0.02  # C2 per m² newly covered (ANS); OccAnt's 1e-4 per cell is 0.04 per m²


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    downsample: int = 4
    num_iters: int = 0  # 0: enough sweeps for an exact field
    step_m: float = 0.5  # short-term goal distance along the path (OccAnt: 0.5 m)
    robot_radius: float = 0.12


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
    episodes: int = 4
    steps: int = 500
    split: str = "val"


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    seed: int = 0
    num_envs: int = 16
    total_steps: int = 1_000_000  # env steps per env... total = total_steps (per env) * num_envs
    episode_steps: int = 1000
    local_steps: int = 25  # local policy update period (and global goal period)
    mapper_every: int = 4  # local segments between mapper updates (100 steps)
    global_segments: int = 20  # local segments per global policy update (500 steps)
    noise_scale: float = 1.0
    randomize: bool = True
    allow_stop: bool = False
    register_pose: str = "estimated"  # 'estimated' (pose estimator) or 'odometry'
    env: EnvConfig = EnvConfig()
    maps: MapConfig = MapConfig()
    nets: NetworksConfig = NetworksConfig()
    scenes: SceneSetConfig = SceneSetConfig()
    rewards: RewardConfig = RewardConfig()
    planner: PlannerConfig = PlannerConfig()
    ppo_local: PPOConfig = PPOConfig(entropy_coef=1e-2)
    ppo_global: PPOConfig = PPOConfig(entropy_coef=1e-3)
    mapper: MapperTrainConfig = MapperTrainConfig()
    aux: AuxTrainConfig = AuxTrainConfig()
    eval: EvalConfig = EvalConfig()
    checkpoint_every: int = 1  # epochs (one epoch = one global update = local_steps * global_segments env steps)
    keep_checkpoints: int = 2
    video: bool = True

    @property
    def epoch_steps(self) -> int:
        return self.local_steps * self.global_segments

    @property
    def num_epochs(self) -> int:
        return max(1, self.total_steps // self.epoch_steps)

    def validate(self) -> TrainConfig:
        def need(ok, key, msg):
            if not ok:
                raise ConfigError(f"config {key}: {msg}")

        need(
            self.global_segments % self.mapper_every == 0,
            "global_segments",
            f"must be a multiple of mapper_every={self.mapper_every}",
        )
        need(
            self.episode_steps % self.epoch_steps == 0,
            "episode_steps",
            f"must be a multiple of local_steps*global_segments={self.epoch_steps}",
        )
        need(
            self.nets.mapper.image_size == self.env.image_size,
            "nets.mapper.*.image_size",
            f"{self.nets.mapper.image_size} must equal env.image_size={self.env.image_size}",
        )
        need(
            self.nets.local_policy.image_size == self.env.image_size,
            "nets.local_policy.image_size",
            f"must equal env.image_size={self.env.image_size}",
        )
        need(
            self.nets.mapper.map_size == self.maps.ego_size,
            "maps.ego_size",
            f"{self.maps.ego_size} must equal the mapper's map_size={self.nets.mapper.map_size}",
        )
        need(
            self.maps.map_size % self.nets.global_policy.map_size == 0,
            "nets.global_policy.map_size",
            f"G={self.nets.global_policy.map_size} must divide maps.map_size={self.maps.map_size}",
        )
        need(self.register_pose in ("estimated", "odometry"), "register_pose", "use 'estimated' or 'odometry'")
        need(
            self.num_envs % self.ppo_local.minibatches == 0,
            "ppo_local.minibatches",
            f"must divide num_envs={self.num_envs} (local-policy minibatches split whole env sequences)",
        )
        need(
            (self.num_envs * self.global_segments) % self.ppo_global.minibatches == 0,
            "ppo_global.minibatches",
            f"must divide num_envs*global_segments={self.num_envs * self.global_segments}",
        )
        need(self.mapper.batch_size <= self.mapper.replay_size, "mapper.batch_size", "must be <= mapper.replay_size")
        need(self.mapper.occupied_pos_weight > 0, "mapper.occupied_pos_weight", "must be > 0 (1.0 = plain BCE)")
        return self


# ---------------------------------------------------------------------------------------------- overrides


def _fields(obj):
    return {f.name: f for f in dataclasses.fields(obj)}


def _parse(text: str, current, key: str):
    typ = type(current)
    if isinstance(current, bool):
        low = text.lower()
        if low in ("1", "true", "yes", "on"):
            return True
        if low in ("0", "false", "no", "off"):
            return False
        raise ConfigError(f"--set {key}={text}: expected a boolean (true/false)")
    if isinstance(current, (int, float)):
        try:
            value = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            raise ConfigError(f"--set {key}={text}: expected a number like {current!r}") from None
        if isinstance(current, int) and not (isinstance(value, int) or float(value).is_integer()):
            raise ConfigError(f"--set {key}={text}: expected an integer like {current!r}")
        return typ(value)
    if isinstance(current, str):
        return text
    if isinstance(current, tuple):
        try:
            value = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            raise ConfigError(f"--set {key}={text}: expected a tuple like {current!r}") from None
        return tuple(value)
    raise ConfigError(f"--set {key}: cannot override a {typ.__name__} value")


def override(cfg, key: str, text: str):
    """A copy of `cfg` with the dotted leaf `key` set from its string form."""
    head, _, rest = key.partition(".")
    fields = _fields(cfg)
    if head not in fields:
        close = difflib.get_close_matches(head, list(fields), n=3)
        hint = f" — did you mean {', '.join(close)}?" if close else f" (valid: {', '.join(sorted(fields))})"
        raise ConfigError(f"unknown config key {key!r}{hint}")
    current = getattr(cfg, head)
    if rest:
        if not dataclasses.is_dataclass(current):
            raise ConfigError(f"config key {key!r}: {head} is a value, not a section")
        return dataclasses.replace(cfg, **{head: override(current, rest, text)})
    if dataclasses.is_dataclass(current):
        raise ConfigError(
            f"config key {key!r} is a section; set one of its fields, e.g. {key}.{next(iter(_fields(current)))}"
        )
    try:
        return dataclasses.replace(cfg, **{head: _parse(text, current, key)})
    except ConfigError:
        raise
    except (ValueError, TypeError) as e:
        raise ConfigError(f"--set {key}={text}: {e}") from e


def apply_overrides(cfg, items: list[str]):
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected key=value, e.g. --set ppo_local.lr=1e-4")
        key, text = item.split("=", 1)
        cfg = override(cfg, key.strip(), text.strip())
    return cfg


# ---------------------------------------------------------------------------------------------- JSON


def to_dict(cfg) -> dict:
    return dataclasses.asdict(cfg)


def from_dict(cls, data: dict, where: str = "config"):
    """Rebuild a dataclass tree from `to_dict` output; unknown or missing keys are errors."""
    hints = typing.get_type_hints(cls)
    fields = _fields(cls)
    unknown = set(data) - set(fields)
    if unknown:
        raise ConfigError(f"{where}: unknown keys {sorted(unknown)} (written by another version?)")
    kwargs = {}
    for name in fields:
        if name not in data:
            continue
        value, typ = data[name], hints[name]
        if dataclasses.is_dataclass(typ):
            kwargs[name] = from_dict(typ, value, f"{where}.{name}")
        elif isinstance(value, list):
            kwargs[name] = _to_tuple(value)
        else:
            kwargs[name] = value
    return cls(**kwargs)


def _to_tuple(v):
    return tuple(_to_tuple(x) for x in v) if isinstance(v, list) else v


def save_json(cfg, path: str | Path) -> None:
    path = Path(path)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(to_dict(cfg), indent=2, sort_keys=True))
    tmp.replace(path)


def load_json(path: str | Path) -> TrainConfig:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no config.json; is this a tvenet_jax checkpoint directory?")
    return from_dict(TrainConfig, json.loads(path.read_text()), str(path))
