"""What the on-robot runtime needs to know about an exported agent, as written to (and read from)
`manifest.json["agent"]`: the trainer's own `AgentConfig` (`tvenet_jax.core.config`, the one definition of the
agent's settings), plus what the checkpoint and the robot add (the trained pose gate, the actions' motion).

Reads without jax: the config is plain dataclasses of `core.config`.
"""

from __future__ import annotations

import dataclasses

from tvenet_jax.constants import ACTION_NAMES, FORWARD_STEP_M, TURN_STEP_RAD
from tvenet_jax.core.config import AgentConfig, agent_config, from_dict
from tvenet_jax.core.pose_rule import correction_weight

MANIFEST_KEY = "agent"


@dataclasses.dataclass(frozen=True)
class AgentSettings:
    """agent: the agent's config, exactly as the trainer and the JAX agent use it; pose_gate: the checkpoint's
    trained gate (`variables["pose_gate"]`, 0 or 1), which register_pose 'gated' applies; forward_m, turn_rad: the
    motion of one FORWARD / TURN action; actions: action name -> id."""

    agent: AgentConfig
    pose_gate: float = 0.0
    forward_m: float = FORWARD_STEP_M
    turn_rad: float = TURN_STEP_RAD
    actions: dict = dataclasses.field(default_factory=lambda: {n: i for i, n in enumerate(ACTION_NAMES)})

    def __post_init__(self):
        if self.pose_gate not in (0.0, 1.0):
            raise ValueError(f"AgentSettings.pose_gate={self.pose_gate!r}: must be 0.0 or 1.0 (the checkpoint's gate)")
        if sorted(self.actions.values()) != list(range(len(self.actions))) or set(self.actions) != set(ACTION_NAMES):
            raise ValueError(f"AgentSettings.actions={self.actions!r}: ids must be 0..n-1 for {ACTION_NAMES}")

    @classmethod
    def from_train_config(cls, cfg, pose_gate=None) -> AgentSettings:
        """Settings of a `TrainConfig` (`core.config.agent_config`) and its checkpoint's pose gate (None, for a
        checkpoint without one, is 0 as in the JAX agent)."""
        return cls(agent=agent_config(cfg), pose_gate=0.0 if pose_gate is None else float(pose_gate))

    @property
    def correction_weight(self) -> float:
        """How much of the pose estimator's correction the runtime applies (`core.pose_rule.correction_weight`)."""
        return float(correction_weight(self.agent.register_pose, self.pose_gate))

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

    def replace(self, **agent_fields) -> AgentSettings:
        """A copy with fields of the agent config replaced (e.g. `register_pose`, `stg_timeout`)."""
        return dataclasses.replace(self, agent=dataclasses.replace(self.agent, **agent_fields))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict, where: str = f"manifest.json[{MANIFEST_KEY}]") -> AgentSettings:
        try:
            return from_dict(cls, data, where)
        except (ValueError, TypeError) as e:
            raise ValueError(
                f"{e}; re-export the checkpoint with `python -m tvenet_jax.export --checkpoint DIR --out DIR`"
            ) from None
