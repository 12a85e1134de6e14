"""The agent settings the on-robot runtime needs, as written to (and read from) `manifest.json["agent"]`.

Plain Python on purpose: the runtime reads them without importing jax or the training config.
"""

from __future__ import annotations

import dataclasses
import math

from tvenet_jax.constants import ACTION_NAMES, FORWARD_STEP_M, TURN_STEP_RAD


@dataclasses.dataclass(frozen=True)
class AgentSettings:
    """Static settings of one exported agent (metres, radians unless named otherwise).

    mapper: network name of the mapper (`tfpm` or `resnet18`); image_size / lp_image_size: square RGB input
    side S of the mapper and of the local policy; map_size M, ego_size V, res: map layout
    (docs/CONVENTIONS.md); register_mode: 'max' (ANS) or 'avg' (OccAnt); global_map_size G and goal_grid: the
    global policy's input side and goal grid; local_steps: steps between global goals; planner_downsample,
    step_m, robot_radius: planner; register_pose: 'estimated' (pose-estimator correction) or 'odometry';
    allow_stop: whether STOP may be sampled; lp_hidden: GRU width; cam_height, cam_forward, hfov_deg: the
    camera the networks were trained with; forward_m, turn_rad: the motion of one FORWARD / TURN action;
    actions: action name -> id.
    """

    mapper: str
    image_size: int
    lp_image_size: int
    map_size: int
    ego_size: int
    res: float
    register_mode: str
    global_map_size: int
    goal_grid: int
    local_steps: int
    planner_downsample: int
    step_m: float
    robot_radius: float
    register_pose: str
    allow_stop: bool
    lp_hidden: int
    cam_height: float
    cam_forward: float
    hfov_deg: float
    forward_m: float = FORWARD_STEP_M
    turn_rad: float = TURN_STEP_RAD
    actions: dict = dataclasses.field(default_factory=lambda: {n: i for i, n in enumerate(ACTION_NAMES)})

    def __post_init__(self):
        def need(ok, field, fix):
            if not ok:
                raise ValueError(f"AgentSettings.{field}={getattr(self, field)!r}: {fix}")

        need(self.register_mode in ("max", "avg"), "register_mode", "use 'max' or 'avg'")
        need(
            self.register_pose in ("estimated", "odometry"), "register_pose", "use 'estimated' or 'odometry'"
        )
        need(
            self.map_size % self.global_map_size == 0,
            "global_map_size",
            f"must divide map_size={self.map_size}",
        )
        need(self.planner_downsample >= 1, "planner_downsample", "must be a positive int")
        need(self.local_steps >= 1, "local_steps", "must be >= 1")
        need(
            sorted(self.actions.values()) == list(range(len(self.actions))),
            "actions",
            "ids must be 0..n-1 (FORWARD, TURN_LEFT, TURN_RIGHT, STOP)",
        )

    @classmethod
    def from_train_config(cls, cfg) -> AgentSettings:
        """Settings of a `TrainConfig` (read by attribute, so this module needs no training import)."""
        nets = cfg.nets
        return cls(
            mapper=nets.mapper.kind,
            image_size=int(nets.mapper.image_size),
            lp_image_size=int(nets.local_policy.image_size),
            map_size=int(cfg.maps.map_size),
            ego_size=int(cfg.maps.ego_size),
            res=float(cfg.maps.res),
            register_mode=cfg.maps.register_mode,
            global_map_size=int(nets.global_policy.map_size),
            goal_grid=int(nets.global_policy.goal_grid or math.ceil(nets.global_policy.map_size / 8)),
            local_steps=int(cfg.local_steps),
            planner_downsample=int(cfg.planner.downsample),
            step_m=float(cfg.planner.step_m),
            robot_radius=float(cfg.planner.robot_radius),
            register_pose=cfg.register_pose,
            allow_stop=bool(cfg.allow_stop),
            lp_hidden=int(nets.local_policy.hidden),
            cam_height=float(cfg.env.robot.cam_height),
            cam_forward=float(cfg.env.robot.cam_forward),
            hfov_deg=float(cfg.env.robot.hfov_deg),
        )

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict, where: str = "manifest.json[agent]") -> AgentSettings:
        names = {f.name for f in dataclasses.fields(cls)}
        required = {
            f.name
            for f in dataclasses.fields(cls)
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        }
        missing = sorted(required - set(data))
        if missing:
            raise ValueError(
                f"{where}: missing agent settings {missing}; re-export with `python -m "
                "tvenet_jax.export --checkpoint DIR --out DIR`"
            )
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"{where}: unknown agent settings {unknown} (written by a newer version?)")
        return cls(**data)

    @property
    def nominal_deltas(self) -> dict[int, tuple[float, float, float]]:
        """Body-frame motion (dx, dy, dyaw) of each action id, as commanded."""
        a = self.actions
        return {
            a["FORWARD"]: (self.forward_m, 0.0, 0.0),
            a["TURN_LEFT"]: (0.0, 0.0, self.turn_rad),
            a["TURN_RIGHT"]: (0.0, 0.0, -self.turn_rad),
            a["STOP"]: (0.0, 0.0, 0.0),
        }
