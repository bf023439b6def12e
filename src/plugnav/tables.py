"""The lazy tables: one per kind of component, each mapping a name to ``"module:Class"``.

Nothing here imports a backend: a class is imported when it is first looked up, so ``import plugnav``
and ``plugnav --help`` cost nothing and need no extra. CLI choices, ``--help`` text and config
validation read the names from these tables; adding a simulator, a model backend or an agent is one
module and one line here.

A configured name may also be a ``"module:Class"`` target of one's own (as Gymnasium's ``make`` takes an
entry point): a strategy or backend outside plugnav plugs in without editing this file.

Every class named in a table builds itself with a ``from_config`` classmethod:

* simulators: ``from_config(sim_cfg, spec)``; the class attribute ``provides`` lists what its
  observations can carry (``"rgb"``, ``"depth"``, ``"panorama"``);
* VLM backends: ``from_config(config)`` with the whole :class:`~plugnav.config.Config`;
* agents and VLM strategies: ``from_config(config, context)`` with a :class:`~plugnav.core.AgentContext`; the
  class attribute ``requires`` lists what the agent needs in each observation;
* executors: ``from_config(config)``; the instance's ``run(request)`` is the
  :class:`~plugnav.eval.executors.Executor` protocol.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from plugnav.errors import ConfigError


@dataclass(frozen=True)
class Entry:
    """One table line: where the class lives and a line for ``--help``."""

    target: str  # "package.module:Class"
    summary: str  # shown by --help and in error messages


SIMULATORS: Mapping[str, Entry] = {
    "house": Entry("plugnav.sim.house.simulator:HouseSimulator", "embedded MiniWorld houses, CPU only"),
    "habitat": Entry("plugnav.sim.habitat:HabitatSimulator", "habitat-sim with Matterport3D scenes"),
    "habitat-lab": Entry("plugnav.sim.habitat:HabitatLabSimulator", "habitat-lab's R2R task, as a cross-check"),
}

VLM_BACKENDS: Mapping[str, Entry] = {
    "hf": Entry("plugnav.vlm.hf:HFVisionLanguageModel", "in-process transformers"),
    "openai": Entry("plugnav.vlm.openai_compat:OpenAIVisionLanguageModel", "an OpenAI-compatible server"),
    "random": Entry("plugnav.vlm.blind:RandomChooser", "a blind baseline: a random answer the reply schema allows"),
}

AGENTS: Mapping[str, Entry] = {
    "vlm": Entry("plugnav.agent.vlm_agent:VLMAgent", "a vision-language model decides (see --strategy)"),
    "zero": Entry("plugnav.agent.baselines:ZeroAgent", "stops at once (zero movement)"),
    "random": Entry("plugnav.agent.baselines:RandomAgent", "random moves, seeded per episode"),
    "forward": Entry("plugnav.agent.baselines:ForwardAgent", "always walks forward"),
    "oracle": Entry("plugnav.agent.baselines:OracleAgent", "follows the shortest path (upper bound)"),
    "waypoints-oracle": Entry(
        "plugnav.agent.waypoints_oracle:WaypointsOracleAgent",
        "the waypoint proposals, nearest the goal chosen (upper bound)",
    ),
    "graph-oracle": Entry(
        "plugnav.agent.graph_oracle:GraphOracleAgent",
        "the graph's choices: waypoints oracle, plus walking back (upper bound)",
    ),
}

STRATEGIES: Mapping[str, Entry] = {
    "seed": Entry("plugnav.agent.vlm_agent:VLMAgent", "one primitive action per model call, history of reflections"),
    "waypoints": Entry(
        "plugnav.agent.waypoints:WaypointsAgent", "chooses among numbered waypoints from depth, drawn on the view"
    ),
    "graph": Entry(
        "plugnav.agent.graph:GraphAgent", "waypoints in view plus remembered frontier places, with a map picture"
    ),
}
"""How ``agent.kind = vlm`` decides; ``agent.strategy`` names one."""

EXPERTS: Mapping[str, Entry] = {
    "seed": Entry("plugnav.train.experts:ActionExpert", "the shortest-path follower, one action per step"),
    "waypoints": Entry(
        "plugnav.train.experts:WaypointsExpert", "the waypoints oracle: the offered waypoint nearest the goal"
    ),
    "graph": Entry("plugnav.train.experts:GraphExpert", "the graph oracle: waypoints oracle, plus walking back"),
}
"""The expert that labels ``plugnav data export`` for each strategy; built by ``from_config(config, simulator)``."""

EXECUTORS: Mapping[str, Entry] = {
    "local": Entry("plugnav.eval.evaluation:LocalExecutor", "this process: lockstep slots, optional simulator workers"),
    "ray": Entry("plugnav.eval.executors.ray:RayExecutor", "Ray actors, on this machine or a cluster (section ray)"),
}
"""Where a run's episodes run (``run.executor``); built by ``from_config(config)``, then ``run(request)``."""

TABLES: Mapping[str, Mapping[str, Entry]] = {
    "simulator": SIMULATORS,
    "VLM backend": VLM_BACKENDS,
    "agent": AGENTS,
    "strategy": STRATEGIES,
    "expert": EXPERTS,
    "executor": EXECUTORS,
}


def names(table: Mapping[str, Entry]) -> tuple[str, ...]:
    """The names a table knows, in table order (for CLI choices)."""
    return tuple(table)


def resolve(table: Mapping[str, Entry], name: str, *, key: str) -> Any:
    """The class ``name`` stands for in ``table``, imported now.

    Args:
        table: one of the tables above.
        name: the configured name.
        key: the configuration key that named it, for the error message (e.g. ``"sim.backend"``).

    Raises:
        ConfigError: ``name`` is not in the table.
    """
    entry = table.get(name)
    if entry is not None:
        target = entry.target
    elif is_target(name):
        target = name
    else:
        raise ConfigError(f"{key}: unknown name {name!r}. Known: {', '.join(table)}, or a module:Class of your own")
    module_name, _, attribute = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        if entry is not None:
            raise  # plugnav's own module: a missing extra is reported by the module itself
        raise ConfigError(f"{key}: cannot import {module_name!r} for {name!r} ({exc})") from None
    try:
        return getattr(module, attribute)
    except AttributeError:
        raise ConfigError(f"{key}: {module_name!r} has no {attribute!r}") from None


def is_target(name: str) -> bool:
    """``name`` has the ``"package.module:Class"`` form of a class given directly instead of a table name."""
    module_name, sep, attribute = name.partition(":")
    return bool(sep and module_name and attribute.isidentifier())


def describe(table: Mapping[str, Entry]) -> str:
    """``name (summary), ...`` for ``--help``."""
    return "; ".join(f"{name}: {entry.summary}" for name, entry in table.items())
