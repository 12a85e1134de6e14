"""The training configuration: one tree of frozen dataclasses, dotted overrides, JSON round trip.

Presets live in `train/configs/{default,debug,paper}.py` (`get_config()`); the command line overrides any leaf with
`--set a.b.c=value`. Unknown keys and values of the wrong type are errors that name the key and suggest the fix.
"""

from __future__ import annotations

import ast
import dataclasses
import difflib
import fnmatch
import json
import math
from pathlib import Path

from tvenet_jax.core.config import (  # noqa: F401  (the sections of TrainConfig and the JSON round trip, re-exported)
    AuxTrainConfig,
    ConfigError,
    EvalConfig,
    ImitationConfig,
    MapConfig,
    MapperTrainConfig,
    NetworksConfig,
    PlannerConfig,
    RewardConfig,
    SceneSetConfig,
    TMFConfig,
    from_dict,
    to_dict,
)
from tvenet_jax.core.localize import LocalizeConfig
from tvenet_jax.core.modes import GOAL_MASKS, GOAL_POINTS, PRECISIONS
from tvenet_jax.core.pose_rule import REGISTER_POSE_MODES
from tvenet_jax.render import METHODS as RENDER_METHODS
from tvenet_jax.render import OUTPUTS as RENDER_OUTPUTS
from tvenet_jax.render.fast import KERNELS as RENDER_KERNELS
from tvenet_jax.sim.env import EnvConfig
from tvenet_jax.training.ppo import PPOConfig

EVAL_EVERY = 25  # steps between map measurements in evaluation rollouts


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
    # 'gated': the pose estimator's correction is used once its error on fresh frames beats odometry's;
    # 'estimated': always; 'odometry': never
    register_pose: str = "gated"
    goal_mask: str = "frontier"  # long-term goals: 'frontier' cells of the agent's map, or 'none' (any cell)
    goal_point: str = "centre"  # a chosen goal cell drives to its 'centre' (the paper) or its nearest 'frontier'
    localize: LocalizeConfig = LocalizeConfig()  # map matching of the pose before registration (core.localize)
    # Network compute: 'bfloat16' (float32 parameters, gradients and optimizer state; bf16 convolutions, attention
    # and matmuls), 'float32', or 'auto' = bfloat16 on a GPU/TPU and float32 on the CPU.
    precision: str = "auto"
    env: EnvConfig = EnvConfig()
    maps: MapConfig = MapConfig()
    nets: NetworksConfig = NetworksConfig()
    scenes: SceneSetConfig = SceneSetConfig()
    rewards: RewardConfig = RewardConfig()
    planner: PlannerConfig = PlannerConfig()
    ppo_local: PPOConfig = PPOConfig(entropy_coef=1e-2)
    imitation: ImitationConfig = ImitationConfig()  # the policies' teachers: planner direction, nearest frontier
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

        check_values(self)  # every leaf: finite, in range (before the cross-field checks divide by any of them)
        check_cross_fields(self)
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
        need(self.register_pose in REGISTER_POSE_MODES, "register_pose", f"use one of {REGISTER_POSE_MODES}")
        need(self.goal_mask in GOAL_MASKS, "goal_mask", f"use one of {GOAL_MASKS}")
        need(self.goal_point in GOAL_POINTS, "goal_point", f"use one of {GOAL_POINTS}")
        need(self.precision in PRECISIONS, "precision", f"use one of {PRECISIONS}")
        need(self.env.render_method in RENDER_METHODS, "env.render_method", f"use one of {RENDER_METHODS}")
        need(self.env.render_outputs in RENDER_OUTPUTS, "env.render_outputs", f"use one of {RENDER_OUTPUTS}")
        need(self.env.render_kernel in RENDER_KERNELS, "env.render_kernel", f"use one of {RENDER_KERNELS}")
        need(self.env.shade_kernel in RENDER_KERNELS, "env.shade_kernel", f"use one of {RENDER_KERNELS}")
        need(
            self.eval.steps % EVAL_EVERY == 0,
            "eval.steps",
            f"{self.eval.steps} must be a multiple of {EVAL_EVERY} (the evaluation measures the maps every "
            f"{EVAL_EVERY} steps), e.g. --set eval.steps={max(EVAL_EVERY, self.eval.steps // EVAL_EVERY * EVAL_EVERY)}",
        )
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
        need(
            not self.mapper.pretrain_updates or self.mapper.seed_views,
            "mapper.pretrain_updates",
            "trains on the seeded views: also pass --set mapper.seed_views=true (or --set mapper.pretrain_updates=0)",
        )
        need(self.mapper.occupied_pos_weight > 0, "mapper.occupied_pos_weight", "must be > 0 (1.0 = plain BCE)")
        return self


def scale_to_envs(cfg: TrainConfig, num_envs: int, max_replay: int = 160_000, max_factor: int = 4,
                  max_minibatch_factor: int = 16) -> TrainConfig:
    """`cfg`, whose batch sizes were chosen for `cfg.num_envs` envs, resized for `num_envs` envs.

    The per-env schedule (local update every `local_steps`, mapper every `mapper_every` segments, global every
    epoch) and every learning rate stay. With k = num_envs / cfg.num_envs and f = min(k, max_factor), both at least 1:
    - the mapper batch grows by f and TMF's update counts shrink by f: the same samples per mapper phase in f times
      fewer sequential updates;
    - the replay holds k times the frames, up to `max_replay` (about 115 kB a frame at 128^2 with V = 64:
      160,000 frames = 18 GB of GPU memory);
    - both PPO updates split their batch into f * max(1, k / max_minibatch_factor) times the minibatches (the largest
      count up to that which divides the batch), so a minibatch holds k / f times the samples it did, but no more
      than at k = max_minibatch_factor: the activations of one minibatch's gradient grow with its size (a Global
      Policy minibatch of 640 maps at 240^2 needs about 8 GB), and beyond 256 paper-sized envs more minibatches
      keep them at the size that fits beside the replay.
    Fewer envs than `cfg.num_envs` change only `num_envs` (and the minibatch counts where they must divide it).
    """
    n0 = cfg.num_envs
    k = max(1.0, num_envs / n0)
    f = min(k, float(max_factor))
    m, t = cfg.mapper, cfg.mapper.tmf

    def fewer(updates: int) -> int:
        return max(1, math.ceil(updates / f))

    def minibatches(base: int, samples: int) -> int:
        want = max(1, round(base * f * max(1.0, k / max_minibatch_factor)))
        return max(d for d in range(1, want + 1) if samples % d == 0)

    tmf = dataclasses.replace(t, start_updates=fewer(t.start_updates), min_updates=fewer(t.min_updates),
                              fixed_updates=fewer(t.fixed_updates))
    replay = max(m.replay_size, min(round(m.replay_size * k), max_replay))
    mapper = dataclasses.replace(m, batch_size=min(round(m.batch_size * f), replay), replay_size=replay, tmf=tmf)
    return dataclasses.replace(
        cfg,
        num_envs=num_envs,
        mapper=mapper,
        ppo_local=dataclasses.replace(cfg.ppo_local, minibatches=minibatches(cfg.ppo_local.minibatches, num_envs)),
        ppo_global=dataclasses.replace(
            cfg.ppo_global,
            minibatches=minibatches(cfg.ppo_global.minibatches, num_envs * cfg.global_segments),
        ),
    )


# ---------------------------------------------------------------------------------------------- value checks

# Range rules by dotted key (fnmatch patterns; the first matching rule of a leaf applies). Leaves no rule names
# (e.g. fields added later) are still checked for finiteness and int32 range by `check_values`.
_GE1 = (1, None, False, "must be an integer >= 1")
_GE0 = (0, None, False, "must be >= 0")
_POS = (0, None, True, "must be > 0")
_PROB = (0, 1, False, "must be a probability in [0, 1]")
RULES: tuple[tuple[str, tuple], ...] = (
    ("seed", (0, 2**32 - 1, False, "must be in 0..2**32-1")),
    ("planner.num_iters", (0, None, False, "must be >= 0 (0 = enough sweeps for an exact field)")),
    ("nets.global_policy.goal_grid", (0, None, False, "must be >= 0 (0 = map_size / 8)")),
    ("env.physics.*_slots", _GE0),
    ("env.max_triangles", (0, None, False, "must be >= 0 (0 = scenes without mesh geoms)")),
    ("env.sensor.latency_frames", (0, 16, False, "must be 0..16 frames (0 = no camera lag)")),
    ("nets.*neck_convs", _GE0),
    ("*_coef", _GE0),
    ("imitation.coef", _GE0),
    ("imitation.decay_steps", (0, None, False, "must be >= 0 env steps per env (0 = constant)")),
    ("imitation.cone_deg", (0, 180, True, "must be in (0, 180) degrees")),
    ("imitation.warmup_steps", (0, None, False, "must be >= 0 (0 = no warm start)")),
    ("imitation.warmup_batch", _GE1),
    ("imitation.warmup_seq", _GE1),
    ("imitation.global_coef", _GE0),
    ("imitation.global_decay_steps", (0, None, False, "must be >= 0 env steps per env (0 = constant)")),
    ("imitation.global_min_goal_m", _GE0),
    ("noise_scale", (0, None, False, "must be >= 0 (0 = no actuation/odometry noise)")),
    ("mapper.tmf.power", _GE0),
    ("mapper.pretrain_updates", (0, None, False, "must be >= 0 (0 = no mapper pretraining)")),
    ("env.robot.contact_margin", _GE0),
    ("planner.robot_radius", _GE0),
    ("env.robot.cam_forward", (None, None, False, "")),
    ("env.robot.hfov_deg", (0, 180, True, "must be in (0, 180) degrees")),
    ("env.robot.servo_response", (0, 1, True, "must be a fraction in (0, 1]")),
    ("*dropout", (0, 1, False, "must be a fraction in [0, 1)")),
    ("*gamma", _PROB),
    ("*lam", _PROB),
    ("*prob", _PROB),
    ("*_prob*", _PROB),
    ("*frac*", _PROB),
    ("*lr", (0, None, True, "must be a learning rate > 0, e.g. 1e-4")),
    ("*.clip", _POS),
    ("*max_grad_norm", _POS),
    ("mapper.occupied_pos_weight", (0, None, True, "must be > 0 (1.0 = plain BCE)")),
    ("maps.res", _POS),
    ("env.far", _POS),
    ("env.physics.timestep", _POS),
    ("env.robot.*", _POS),
    ("rewards.success_radius", _POS),
    ("planner.step_m", _POS),
    ("scenes.*_area", _POS),
    ("nets.*mlp_ratio", _POS),
    ("rewards.*", (None, None, False, "")),
    ("nets.*_buckets.count", _GE1),
    ("nets.*_buckets.*", (None, None, False, "")),
    # counts, sizes, periods
    ("num_envs", _GE1),
    ("total_steps", _GE1),
    ("episode_steps", _GE1),
    ("local_steps", _GE1),
    ("mapper_every", _GE1),
    ("global_segments", _GE1),
    ("checkpoint_every", (1, None, False, "must be >= 1 epoch")),
    ("keep_checkpoints", (1, None, False, "must be >= 1 (2 or more lets a resume fall back past a damaged one)")),
    ("scenes.*_count", _GE1),
    ("scenes.*_rooms", _GE1),
    ("env.*", _GE1),
    ("maps.*_size", _GE1),
    ("planner.downsample", _GE1),
    ("*.epochs", _GE1),
    ("*.minibatches", _GE1),
    ("*_size", _GE1),
    ("*_updates", _GE1),
    ("aux.frames", _GE1),
    ("*.steps", _GE1),
    ("*.episodes", _GE1),
    ("*count", _GE1),
    ("*num_*", _GE1),
    ("*_every", _GE1),
    ("nets.*", _GE1),  # network widths, depths, heads, ratios (also each element of a tuple)
)
_INT32 = 2**31 - 1


def _leaves(obj, prefix=""):
    """(dotted key, value) of every leaf of a dataclass tree; tuples/lists are leaves (their items checked)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        for f in dataclasses.fields(obj):
            yield from _leaves(getattr(obj, f.name, None), f"{prefix}{f.name}.")
    elif isinstance(obj, dict):
        for k, v in obj.items():
            yield from _leaves(v, f"{prefix}{k}.")
    else:
        yield prefix[:-1], obj


def _numbers(value):
    if isinstance(value, bool):
        return []
    if isinstance(value, (int, float)):
        return [value]
    if isinstance(value, (tuple, list)):
        return [x for v in value for x in _numbers(v)]
    return []


def _rule(key: str):
    for pattern, rule in RULES:
        if fnmatch.fnmatchcase(key, pattern):
            return rule
    return None


def check_values(cfg) -> None:
    """Every numeric leaf of the config tree (known or not) is finite and fits int32 if an int; known keys are in
    range (counts >= 1, probabilities in [0, 1], learning rates > 0, ...). Raises ConfigError naming the key."""
    for key, value in _leaves(cfg):
        for x in _numbers(value):
            shown = value if not isinstance(value, (tuple, list)) else f"{value!r} (item {x!r})"
            if isinstance(x, float) and not math.isfinite(x):
                raise ConfigError(f"config {key}={shown}: must be a finite number; set it with --set {key}=<number>")
            if isinstance(x, int) and abs(x) > _INT32 and key != "seed":
                raise ConfigError(f"config {key}={shown}: too large (limit {_INT32}); use a smaller value")
            rule = _rule(key)
            if rule is None:
                continue
            lo, hi, open_lo, fix = rule
            if fix.startswith("must be an integer") and not isinstance(x, int):
                continue  # count rules are about ints; a float leaf of that name has no known range
            bad = (lo is not None and (x <= lo if open_lo else x < lo)) or (hi is not None and x > hi)
            if key.endswith("dropout") and x >= 1:
                bad = True
            if bad:
                raise ConfigError(f"config {key}={shown}: {fix}; set it with --set {key}=<value>")


def check_cross_fields(cfg: TrainConfig) -> None:
    """Consistency between leaves that `check_values` cannot see one at a time."""

    def need(ok, key, msg):
        if not ok:
            raise ConfigError(f"config {key}: {msg}")

    for key, value in _leaves(cfg):  # any (low, high) pair, e.g. bucket ranges
        if key.endswith(".low"):
            high = dict(_leaves(cfg)).get(key[: -len("low")] + "high")
            if isinstance(high, (int, float)) and isinstance(value, (int, float)):
                need(value < high, key, f"{value} must be < {key[:-3]}high={high}")
    s = cfg.scenes
    need(s.min_rooms <= s.max_rooms, "scenes.min_rooms", f"{s.min_rooms} must be <= scenes.max_rooms={s.max_rooms}")
    need(s.max_rooms <= 12, "scenes.max_rooms", f"{s.max_rooms}: use at most 12 rooms")
    need(s.min_area <= s.max_area, "scenes.min_area", f"{s.min_area} must be <= scenes.max_area={s.max_area}")
    need(cfg.env.max_geoms >= 8, "env.max_geoms", "use at least 8 (floors, walls and ceiling need room)")
    t = cfg.mapper.tmf
    need(
        t.min_updates <= t.start_updates,
        "mapper.tmf.min_updates",
        f"{t.min_updates} must be <= mapper.tmf.start_updates={t.start_updates}",
    )
    need(cfg.maps.register_mode in ("max", "avg"), "maps.register_mode", "use 'max' or 'avg'")
    need(cfg.eval.split in ("train", "val", "test"), "eval.split", "use 'train', 'val' or 'test'")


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


def override(cfg, key: str, text: str, where: str = ""):
    """A copy of `cfg` with the dotted leaf `key` set from its string form (`where`: the sections above it)."""
    head, _, rest = key.partition(".")
    full = where + key
    fields = _fields(cfg)
    if head not in fields:
        close = difflib.get_close_matches(head, list(fields), n=3)
        valid = ", ".join(sorted(fields))
        hint = f" — did you mean {', '.join(where + c for c in close)}?" if close else f" (valid: {valid})"
        raise ConfigError(f"unknown config key {full!r}{hint}")
    current = getattr(cfg, head)
    if rest:
        if not dataclasses.is_dataclass(current):
            raise ConfigError(f"config key {full!r}: {where + head} is a value, not a section")
        try:
            return dataclasses.replace(cfg, **{head: override(current, rest, text, f"{where}{head}.")})
        except ConfigError:
            raise
        except (ValueError, TypeError) as e:  # a section's own __post_init__ check
            raise ConfigError(f"--set {full}={text}: {e}") from e
    if dataclasses.is_dataclass(current):
        raise ConfigError(
            f"config key {full!r} is a section; set one of its fields, e.g. {full}.{next(iter(_fields(current)))}"
        )
    try:
        return dataclasses.replace(cfg, **{head: _parse(text, current, full)})
    except ConfigError:
        raise
    except (ValueError, TypeError) as e:
        raise ConfigError(f"--set {full}={text}: {e}") from e


def apply_overrides(cfg, items: list[str]):
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected key=value, e.g. --set ppo_local.lr=1e-4")
        key, text = item.split("=", 1)
        cfg = override(cfg, key.strip(), text.strip())
    return cfg


# ---------------------------------------------------------------------------------------------- JSON


def save_json(cfg, path: str | Path) -> None:
    path = Path(path)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(to_dict(cfg), indent=2, sort_keys=True))
    tmp.replace(path)


def load_json(path: str | Path) -> TrainConfig:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no config.json; is this a tvenet_jax checkpoint directory?")
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ConfigError(
            f"{path}: corrupted config.json ({type(e).__name__}: {str(e)[:120]}); restore it from a copy of the run "
            "(it must match the checkpoints beside it)"
        ) from e
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: corrupted config.json (not a JSON object); restore it from a copy of the run")
    try:
        return from_dict(TrainConfig, data, str(path))
    except ConfigError:
        raise
    except (TypeError, ValueError, AttributeError) as e:
        raise ConfigError(
            f"{path}: config.json does not describe a valid config ({str(e).splitlines()[0][:160]}); restore it "
            "from a copy of the run"
        ) from e
