"""Agents by name: the classical baselines, the learned agents restored from a training checkpoint, and the
diagnostic variants of a learned agent that isolate one of its parts.

It restores checkpoints (`training.checkpoint`), so in the layer order of docs/CONVENTIONS.md it belongs with
`training`, above the agents themselves.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax

from tvenet_jax.agents.base import Agent, MapConfig
from tvenet_jax.agents.frontier import FrontierAgent, FrontierConfig, make_frontier_agent, mapper_variables
from tvenet_jax.agents.random_agent import make_random_agent
from tvenet_jax.agents.tvenet import Nets, TVENetAgent, with_diagnostics
from tvenet_jax.core.config import ImitationConfig, agent_config
from tvenet_jax.core.localize import with_localize
from tvenet_jax.sim.env import JetbotEnv
from tvenet_jax.training.checkpoint import load_variables
from tvenet_jax.training.config import ConfigError

BASELINES = ("frontier", "random")
LEARNED = {"tvenet": "tfpm", "occant": "resnet18"}  # agent name -> mapper kind
# Diagnostics of a checkpoint (any mapper kind), each isolating one part of the learned agent.
DIAGNOSTICS = {
    "gtmap": "the learned policies on ground-truth ego maps (isolates the policies)",
    "randomgoal": "the learned agent with a uniformly random global policy over the allowed (frontier) goal cells",
    "randomgoal-any": "the learned agent with a uniformly random global policy over every goal cell (no frontier "
                      "mask)",
    "greedygoal": "the learned agent taking the Global Policy's most likely allowed goal (its mode) instead of a "
                  "sample",
    "greedyaction": "the learned agent taking the Local Policy's most likely action (its mode) instead of a sample",
    "teachergoal": "the learned agent with the Global Policy's frontier teacher choosing its goals (the goal cell of "
                   "the nearest frontier by path, 1 m or farther preferred as imitation.global_min_goal_m's default, "
                   "every decision; what imitating the teacher at best buys)",
    "teacheraction": "the learned agent with the Local Policy's teacher choosing its actions (the planner's direction "
                     f"to the short-term goal: turn while it is more than the checkpoint's imitation.cone_deg "
                     f"({ImitationConfig.cone_deg:g} degrees by default) off, else forward; what imitating it at best "
                     "buys)",
    "teacher": "the learned agent's mapper, goal period and planner driven by both teachers (teachergoal and "
               "teacheraction together: its pipeline with classical policies, to set beside frontier-learned)",
    "untrained": "the same agent with freshly initialised networks (the checkpoint's config, seed 0)",
    "frontier-learned": "frontier exploration on the learned mapper's map (isolates the mapper)",
}
AGENTS = BASELINES + tuple(LEARNED) + tuple(DIAGNOSTICS)
NEEDS_CHECKPOINT = tuple(LEARNED) + tuple(DIAGNOSTICS)
_TRAIN_HINT = "train one first (`python -m train.run ...`) and pass its directory with --checkpoint DIR"


def learned_agent_name(mapper_kind: str) -> str:
    """The learned agent ('tvenet' or 'occant') of a checkpoint whose mapper is `mapper_kind`."""
    return {kind: name for name, kind in LEARNED.items()}[mapper_kind]


class AgentUnavailableError(RuntimeError):
    """A learned agent cannot be built (no checkpoint)."""


def describe() -> str:
    """One line per agent name, for `--help`."""
    lines = ["frontier: frontier exploration on ground-truth depth (classical upper baseline)",
             "random: random actions", "tvenet: TVENet (TFPM mapper) from --checkpoint",
             "occant: the OccAnt-RGB ResNet-18 mapper pipeline from --checkpoint"]
    return "; ".join(lines + [f"{k}: {v} (from --checkpoint)" for k, v in DIAGNOSTICS.items()])


def learned_family(agent, untrained_variables, map_cfg: MapConfig, cam_forward: float, far: float) -> dict:
    """The learned agent and its diagnostics, by name: `agent` a TVENetAgent with trained variables. Every TVENet
    member carries the same variables layout (switches included), so all of them share one compiled rollout."""
    v = {k: x for k, x in agent.variables.items() if k != "diagnostics"}
    return {
        agent.name: dataclasses.replace(agent, variables=with_diagnostics(v)),
        "gtmap": dataclasses.replace(agent, variables=with_diagnostics(v, gt_map=True), name="gtmap"),
        "randomgoal": dataclasses.replace(agent, variables=with_diagnostics(v, random_goal=True), name="randomgoal"),
        "randomgoal-any": dataclasses.replace(agent, variables=with_diagnostics(v, random_goal=True, any_goal=True),
                                              name="randomgoal-any"),
        "greedygoal": dataclasses.replace(agent, variables=with_diagnostics(v, greedy_goal=True), name="greedygoal"),
        "greedyaction": dataclasses.replace(agent, variables=with_diagnostics(v, greedy_action=True),
                                            name="greedyaction"),
        "teachergoal": dataclasses.replace(agent, variables=with_diagnostics(v, teacher_goal=True),
                                           name="teachergoal"),
        "teacheraction": dataclasses.replace(agent, variables=with_diagnostics(v, teacher_action=True),
                                             name="teacheraction"),
        "teacher": dataclasses.replace(agent, variables=with_diagnostics(v, teacher_goal=True, teacher_action=True),
                                       name="teacher"),
        "untrained": dataclasses.replace(agent, variables=with_diagnostics(untrained_variables), name="untrained"),
        "frontier-learned": FrontierAgent(map_cfg=map_cfg, cam_forward=cam_forward, far=far, name="frontier-learned",
                                          cfg=FrontierConfig(localize=agent.cfg.localize), mapper=agent.nets.mapper,
                                          variables=mapper_variables(v["mapper"])),
    }


def frontier_on_gt_depth(family: dict) -> FrontierAgent:
    """The frontier baseline on ground-truth depth as a variant of the family's frontier-learned agent (the same
    compiled rollout; it equals `FrontierAgent` without a mapper)."""
    peer = family["frontier-learned"]
    return dataclasses.replace(peer, variables=mapper_variables(peer.variables["mapper"], gt_depth=True),
                               name="frontier (GT depth)")


def load_agent(checkpoint, env: JetbotEnv, map_cfg: MapConfig, mapper_kind: str | None) -> TVENetAgent:
    """The trained agent of a `train.run` workdir (or its checkpoints folder) for evaluation (`mapper_kind`
    None: any mapper)."""
    cfg, variables = load_variables(checkpoint)
    if mapper_kind is not None and cfg.nets.mapper.kind != mapper_kind:
        raise ConfigError(
            f"{checkpoint}: checkpoint's mapper is {cfg.nets.mapper.kind!r}, not {mapper_kind!r}; use "
            f"--agent {'occant' if cfg.nets.mapper.kind == 'resnet18' else 'tvenet'} for it"
        )
    if cfg.maps != map_cfg or cfg.env.image_size != env.cfg.image_size:
        raise ConfigError(
            f"{checkpoint}: trained with maps={cfg.maps} and image_size={cfg.env.image_size}; evaluate with the same "
            "sizes (--map-size/--ego-size/--image-size)"
        )
    return TVENetAgent(agent_config(cfg), Nets(cfg.nets), variables, name=f"tvenet[{cfg.nets.mapper.kind}]")


def make_agent(name: str, env: JetbotEnv, map_cfg: MapConfig, checkpoint: str | Path | None = None,
               frontier: FrontierConfig | None = None, localize: bool | None = None,
               decision_every: int | None = None, horizon: int | None = None,
               goal_point: str | None = None, goal_until: str | None = None,
               planner: dict | None = None) -> Agent:
    """The agent called `name` (one of AGENTS) for `env` and the map layout `map_cfg`.

    `checkpoint` is required for the learned agents ('tvenet': TFPM mapper, 'occant': ResNet-18 mapper) and
    their diagnostics (DIAGNOSTICS), and ignored by the baselines; `frontier` overrides the frontier settings;
    `localize` switches map matching of the pose (`core.localize`) on or off (None: the checkpoint's setting);
    `decision_every` sets how many steps the Global Policy's goal is held (None: the checkpoint's `local_steps`,
    the period it was trained with; TVENet agents only); `horizon` the step past which the Local Policy's step input
    is held (`AgentConfig.horizon`; None: the checkpoint's training episode length, 0: never; TVENet agents only);
    `goal_point` where a chosen goal cell sends the planner (`AgentConfig.goal_point`; None: the checkpoint's);
    `goal_until` how long a goal is held (`AgentConfig.goal_until`; None: the checkpoint's, 'period');
    `planner` AgentConfig planner fields to change (`core.config.planner_overrides`; None: the checkpoint's).
    """
    if decision_every is not None and decision_every < 1:
        raise ValueError(f"decision period {decision_every}: must be >= 1 steps")
    if horizon is not None and horizon < 0:
        raise ValueError(f"step horizon {horizon}: must be >= 0 steps (0 = never held)")
    agent = _make_agent(name, env, map_cfg, checkpoint, frontier, localize)
    changes = {"local_steps": decision_every, "horizon": horizon, "goal_point": goal_point, "goal_until": goal_until,
               **(planner or {})}
    changes = {k: v for k, v in changes.items() if v is not None}
    if not changes:
        return agent
    if not isinstance(agent, TVENetAgent):
        raise ValueError(f"agent {name!r} has no learned policies: a decision period, step horizon, goal rule or "
                         "planner setting applies to the learned agents and their diagnostics")
    return dataclasses.replace(agent, cfg=dataclasses.replace(agent.cfg, **changes))


def _make_agent(name, env, map_cfg, checkpoint, frontier, localize) -> Agent:
    if name == "frontier":
        return make_frontier_agent(env, map_cfg, with_localize(frontier or FrontierConfig(), localize))
    if name == "random":
        return make_random_agent(env, map_cfg)
    if name not in NEEDS_CHECKPOINT:
        raise ValueError(f"unknown agent {name!r}; choose one of {', '.join(AGENTS)}")
    if checkpoint is None:
        raise AgentUnavailableError(f"agent {name!r} is learned and needs a checkpoint: {_TRAIN_HINT}")
    path = Path(checkpoint)
    if not path.exists():
        raise AgentUnavailableError(f"checkpoint {str(path)!r} of agent {name!r} is missing: {_TRAIN_HINT}")
    agent = load_agent(path, env, map_cfg, LEARNED.get(name))
    agent = dataclasses.replace(agent, cfg=with_localize(agent.cfg, localize))
    if name in LEARNED:
        return agent
    untrained = jax.device_get(agent.nets.init(jax.random.PRNGKey(0)))
    family = learned_family(agent, untrained, map_cfg, float(env.cfg.robot.cam_forward), float(env.cfg.far))
    return family[name]
