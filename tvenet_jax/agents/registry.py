"""Agents by name: the classical baselines and the learned agents restored from a training checkpoint."""

from __future__ import annotations

import importlib
import importlib.util
from pathlib import Path

from tvenet_jax.agents.base import Agent, MapConfig
from tvenet_jax.agents.frontier import FrontierConfig, make_frontier_agent
from tvenet_jax.agents.random_agent import make_random_agent
from tvenet_jax.sim.env import JetbotEnv

BASELINES = ("frontier", "random")
LEARNED = {"tvenet": "tfpm", "occant": "resnet18"}  # agent name -> mapper kind
AGENTS = BASELINES + tuple(LEARNED)
_LEARNED_MODULE = "tvenet_jax.agents.tvenet"
_TRAIN_HINT = "train one first (`python -m train.run ...`) and pass its directory with --checkpoint DIR"


class AgentUnavailableError(RuntimeError):
    """A learned agent cannot be built (no checkpoint, or no loader in this checkout)."""


def make_agent(name: str, env: JetbotEnv, map_cfg: MapConfig, checkpoint: str | Path | None = None,
               frontier: FrontierConfig | None = None) -> Agent:
    """The agent called `name` (one of AGENTS) for `env` and the map layout `map_cfg`.

    `checkpoint` is required for the learned agents ('tvenet': TFPM mapper, 'occant': ResNet-18 mapper) and
    ignored by the baselines; `frontier` overrides the frontier agent's settings.
    """
    if name == "frontier":
        return make_frontier_agent(env, map_cfg, frontier or FrontierConfig())
    if name == "random":
        return make_random_agent(env, map_cfg)
    if name not in LEARNED:
        raise ValueError(f"unknown agent {name!r}; choose one of {', '.join(AGENTS)}")
    if checkpoint is None:
        raise AgentUnavailableError(f"agent {name!r} is learned and needs a checkpoint: {_TRAIN_HINT}")
    path = Path(checkpoint)
    if not path.exists():
        raise AgentUnavailableError(f"checkpoint {str(path)!r} of agent {name!r} is missing: {_TRAIN_HINT}")
    if importlib.util.find_spec(_LEARNED_MODULE) is None:
        raise AgentUnavailableError(f"agent {name!r} needs {_LEARNED_MODULE} (not found): {_TRAIN_HINT}")
    module = importlib.import_module(_LEARNED_MODULE)
    load = getattr(module, "load_agent", None)
    if load is None:
        raise AgentUnavailableError(
            f"agent {name!r} needs {_LEARNED_MODULE}.load_agent(checkpoint, env, map_cfg, mapper_kind), "
            f"which this checkout does not have yet: {_TRAIN_HINT}"
        )
    return load(path, env, map_cfg, LEARNED[name])
