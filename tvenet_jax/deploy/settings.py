"""The agent settings the on-robot runtime needs, as written to (and read from) `manifest.json["agent"]`.

Plain Python on purpose: the runtime reads them without importing jax or the training config.
"""

from __future__ import annotations

import dataclasses
import math

from tvenet_jax.constants import ACTION_NAMES, FORWARD_STEP_M, TURN_STEP_RAD
from tvenet_jax.core.pose_rule import REGISTER_POSE_MODES, correction_weight
from tvenet_jax.deploy.mapping import GOAL_MASKS


@dataclasses.dataclass(frozen=True)
class AgentSettings:
    """Static settings of one exported agent (metres, radians unless named otherwise).

    mapper: network name of the mapper (`tfpm` or `resnet18`); image_size / lp_image_size: square RGB input
    side S of the mapper and of the local policy; map_size M, ego_size V, res: map layout
    (docs/CONVENTIONS.md); register_mode: 'max' (ANS) or 'avg' (OccAnt, with register_beta the weight of the
    old value where the new view's explored probability exceeds register_explored); global_map_size G and
    goal_grid: the global policy's input side and goal grid; local_steps: steps between global goals;
    planner_downsample, step_m, robot_radius: planner; register_pose: one of `core.pose_rule.REGISTER_POSE_MODES`
    ('gated' applies the estimator's correction with weight pose_gate, the checkpoint's trained gate 0 / 1);
    allow_stop: whether STOP may be sampled; lp_hidden: GRU width; cam_height, cam_forward, hfov_deg: the
    camera the networks were trained with; stg_timeout: steps a short-term goal is held at most; success_radius:
    a short-term goal counts as reached within it; goal_mask: 'frontier' (long-term goals only on goal cells
    holding frontier, `frontier_min_unknown` unexplored cells in a 5 x 5 window) or 'none'; marker_radius: the
    robot's disk in the global view (G cells); forward_m, turn_rad: the motion of one FORWARD / TURN action;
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
    register_beta: float
    register_explored: float
    stg_timeout: int
    success_radius: float
    goal_mask: str
    frontier_min_unknown: int
    marker_radius: float
    pose_gate: float = 0.0
    forward_m: float = FORWARD_STEP_M
    turn_rad: float = TURN_STEP_RAD
    actions: dict = dataclasses.field(default_factory=lambda: {n: i for i, n in enumerate(ACTION_NAMES)})

    def __post_init__(self):
        def need(ok, field, fix):
            if not ok:
                raise ValueError(f"AgentSettings.{field}={getattr(self, field)!r}: {fix}")

        need(self.register_mode in ("max", "avg"), "register_mode", "use 'max' or 'avg'")
        need(self.register_pose in REGISTER_POSE_MODES, "register_pose", f"use one of {REGISTER_POSE_MODES}")
        need(self.pose_gate in (0.0, 1.0), "pose_gate", "must be 0.0 or 1.0 (the checkpoint's trained gate)")
        need(0.0 <= self.register_beta <= 1.0, "register_beta", "must be in [0, 1]")
        need(0.0 <= self.register_explored < 1.0, "register_explored", "must be in [0, 1)")
        need(self.goal_mask in GOAL_MASKS, "goal_mask", f"use one of {GOAL_MASKS}")
        need(self.stg_timeout >= 1, "stg_timeout", "must be >= 1")
        need(self.success_radius > 0, "success_radius", "must be > 0 metres")
        need(self.marker_radius >= 0, "marker_radius", "must be >= 0 G cells")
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
    def from_train_config(cls, cfg, pose_gate=None, agent=None) -> AgentSettings:
        """Settings of a `TrainConfig`, read by attribute from it and from the agent's view of it (`agent`, default
        `training.loop.agent_config(cfg)`: imported here only, so the runtime never imports jax). pose_gate: the
        checkpoint's `variables["pose_gate"]`; None (a checkpoint without one) is 0, as in the JAX agent."""
        if agent is None:
            from tvenet_jax.training.loop import agent_config

            agent = agent_config(cfg)
        nets, maps = agent.nets, agent.maps
        return cls(
            mapper=nets.mapper.kind,
            image_size=int(nets.mapper.image_size),
            lp_image_size=int(nets.local_policy.image_size),
            map_size=int(maps.map_size),
            ego_size=int(maps.ego_size),
            res=float(maps.res),
            register_mode=maps.register_mode,
            register_beta=float(maps.register_beta),
            register_explored=float(maps.register_explored),
            global_map_size=int(nets.global_policy.map_size),
            goal_grid=int(nets.global_policy.goal_grid or math.ceil(nets.global_policy.map_size / 8)),
            local_steps=int(agent.local_steps),
            planner_downsample=int(agent.planner_downsample),
            step_m=float(agent.step_m),
            robot_radius=float(agent.robot_radius),
            register_pose=agent.register_pose,
            pose_gate=0.0 if pose_gate is None else float(pose_gate),
            allow_stop=bool(agent.allow_stop),
            lp_hidden=int(nets.local_policy.hidden),
            cam_height=float(cfg.env.robot.cam_height),
            cam_forward=float(agent.cam_forward),
            hfov_deg=float(cfg.env.robot.hfov_deg),
            stg_timeout=int(agent.stg_timeout),
            success_radius=float(agent.success_radius),
            goal_mask=agent.goal_mask,
            frontier_min_unknown=int(agent.frontier_min_unknown),
            marker_radius=float(agent.marker_radius),
        )

    @property
    def correction_weight(self) -> float:
        """How much of the pose estimator's correction the runtime applies (`core.pose_rule.correction_weight`)."""
        return float(correction_weight(self.register_pose, self.pose_gate))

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
