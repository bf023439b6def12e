"""``make_agent``: the one place that picks an agent class from the configuration."""

from __future__ import annotations

from plugnav.agent.baselines import ForwardAgent, OracleAgent, RandomAgent, ZeroAgent
from plugnav.agent.vlm_agent import VLMAgent
from plugnav.config import AgentConfig
from plugnav.core import Agent, Simulator, VisionLanguageModel
from plugnav.errors import ConfigError


def make_agent(
    config: AgentConfig,
    *,
    model: VisionLanguageModel | None,
    simulator: Simulator | None,
    visual_input: str,
) -> Agent:
    """The agent ``config.kind`` names.

    Args:
        config: the agent section of the configuration.
        model: the VLM; needed by ``vlm``.
        simulator: the episode's simulator; needed by ``oracle`` (it reads the shortest path).
        visual_input: ``"video"`` or ``"images"``, resolved from ``"auto"`` by the caller
            (``plugnav.agent.prompt.resolve_visual_input``); used by ``vlm`` only.

    Raises:
        ConfigError: unknown kind, or a dependency the kind needs is ``None``.
    """
    kind = config.kind
    if kind == "vlm":
        if model is None:
            raise ConfigError("agent.kind = vlm needs a vision-language model (configure the vlm section)")
        return VLMAgent(model, config, visual_input=visual_input)
    if kind == "zero":
        return ZeroAgent()
    if kind == "forward":
        return ForwardAgent()
    if kind == "random":
        return RandomAgent(seed=config.random_seed, stop_prob=config.random_stop_prob)
    if kind == "oracle":
        if simulator is None:
            raise ConfigError("agent.kind = oracle needs the simulator (it follows the simulator's shortest path)")
        return OracleAgent(simulator, stop_m=config.oracle_stop_m)
    raise ConfigError(f"agent.kind: unknown agent {kind!r}. Known: vlm, zero, random, forward, oracle")
