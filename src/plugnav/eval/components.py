"""The one builder of a run's pieces: simulator, model, agent class and agent, requirements, checkpoint warnings.

Every caller that runs an agent (an evaluation on any executor, a sweep's cells, ``plugnav data export``, the
benchmark) builds its pieces here, so a strategy, a backend or an agent's ``requires`` behaves the same
wherever it runs. :class:`Components` bundles the three factories; tests pass doubles in their place.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from plugnav.config import Config
from plugnav.core import Agent, AgentContext, PrefersVisualInput, Simulator, VisionLanguageModel
from plugnav.errors import ConfigError
from plugnav.eval.selection import load_episode_source
from plugnav.tables import AGENTS, STRATEGIES, resolve
from plugnav.vlm.checkpoint_note import evaluated_visual_input, prompt_template_hash, read_note


@dataclass(frozen=True)
class Components:
    """Factories for the pieces of a run; one simulator and one agent per lockstep slot, one model."""

    simulator: Callable[[Config], Simulator]
    model: Callable[[Config], VisionLanguageModel | None]
    agent: Callable[[Config, Simulator, VisionLanguageModel | None], Agent]


def make_simulator(config: Config) -> Simulator:
    """The simulator ``sim.backend`` names, in this process, for the agent spec ``config.spec``."""
    from plugnav.sim.factory import make_simulator as make_backend

    return make_backend(config.sim, config.spec)


def make_model(config: Config) -> VisionLanguageModel:
    """The vision-language model ``vlm.backend`` names, loaded from ``vlm.model``.

    Raises:
        ConfigError: unknown backend, or a model that cannot be loaded.
        MissingDependency: the backend's extra is not installed.
    """
    from plugnav.vlm import make_vlm

    return make_vlm(config)


def run_model(config: Config) -> VisionLanguageModel | None:
    """The run's model: :func:`make_model` when the agent is a VLM strategy, ``None`` for a baseline."""
    return make_model(config) if config.agent.kind == "vlm" else None


def agent_class(config: Config) -> Any:
    """The class that acts: a strategy's for ``agent.kind = vlm``, else the baseline's (imported, not built)."""
    if config.agent.kind == "vlm":
        return resolve(STRATEGIES, config.agent.strategy, key="agent.strategy")
    return resolve(AGENTS, config.agent.kind, key="agent.kind")


def make_agent(config: Config, simulator: Simulator | None, model: VisionLanguageModel | None) -> Agent:
    """The agent of one slot, on ``simulator``, asking ``model``, with ``agent.visual_input`` resolved.

    ``simulator`` may be ``None`` for an agent that never reads one (a VLM strategy checked on frames alone).
    """
    from plugnav.agent.prompt import resolve_visual_input

    # "auto" follows the backend: video for transformers (two frames cost one image), images for servers.
    fallback = "video" if config.vlm.backend == "hf" else "images"
    preferred = model.prefers_visual_input if isinstance(model, PrefersVisualInput) else fallback
    visual_input = resolve_visual_input(config.agent.visual_input, preferred)
    agent = agent_class(config).from_config(config, AgentContext(model, simulator, visual_input))
    return ablated(config, agent, simulator)


def ablated(config: Config, agent: Agent, simulator: Simulator | None) -> Agent:
    """``agent`` behind ``config.ablate`` where it applies (an agent that calls a model), else ``agent`` itself.

    Raises:
        ConfigError: ``ablate.vision = shuffle`` where no simulator renders the other episodes' views.
    """
    from plugnav.agent.ablation import AblatedAgent

    if not ablation_applies(config):
        return agent
    if simulator is None and config.ablate.vision == "shuffle":
        raise ConfigError("ablate.vision = shuffle shows other episodes' views and needs a simulator to render them")
    bank = _frame_bank(config, simulator) if config.ablate.vision == "shuffle" else None
    return AblatedAgent(agent, config.ablate, bank)


def ablation_applies(config: Config) -> bool:
    """Whether ``config.ablate`` changes what is shown: it ablates something and the agent calls a model."""
    from plugnav.agent.ablation import ablation_active

    return ablation_active(config.ablate) and config.agent.kind == "vlm"


_BANKS: dict[tuple[object, ...], Any] = {}  # one bank per process and protocol: the lockstep slots share it


def _frame_bank(config: Config, simulator: Simulator) -> Any:
    from plugnav.agent.ablation import choose_donors, render_bank

    key = (config.run.episodes, config.run.gt_path, config.ablate.seed, config.ablate.pool, config.spec, config.sim)
    if key not in _BANKS:
        # Donors come from the whole file (not the run's limit or shard), so every shard shows the same views.
        donors = choose_donors(load_episode_source(config.run.episodes), config.ablate.pool, config.ablate.seed)
        _BANKS[key] = render_bank(simulator, donors, config.spec)
    return _BANKS[key]


DRAWN = frozenset({"rgb", "depth", "panorama"})
"""What a simulator draws: an agent whose ``requires`` names none of these never looks at its frames."""


def with_agent_requirements(config: Config) -> Config:
    """``config`` with the simulator settings the agent's ``requires`` implies (depth rendering).

    Raises:
        ConfigError: the simulator backend cannot provide what the agent requires, or ``sim.render = off``
            for an agent that looks.
    """
    from plugnav.sim.factory import check_provides

    requires = frozenset(agent_class(config).requires)
    check_provides(config.sim, requires)
    looks_at = sorted(requires & DRAWN)
    if config.sim.render == "off" and looks_at:
        raise ConfigError(
            f"sim.render = off draws no frames, but the agent needs {', '.join(looks_at)}: use sim.render = auto"
        )
    if "panorama" in requires and config.spec.panorama_views == 0:
        raise ConfigError("the agent needs panoramic views: set spec.panorama_views (12 = every 30 degrees)")
    if "depth" in requires and not config.sim.depth:
        return replace(config, sim=replace(config.sim, depth=True))
    return config


def with_rendering(config: Config, *, frames_kept: bool) -> Config:
    """``config`` with ``sim.render = auto`` resolved to ``on`` or ``off`` for the simulators of a run.

    Frames are drawn when the agent's ``requires`` names something drawn (:data:`DRAWN`) or the run keeps
    frames or videos; a baseline that never looks (zero, random, forward, oracle) then steps without drawing.

    Raises:
        ConfigError: ``sim.render = off`` where frames or videos are kept (they would be black).
    """
    if config.sim.render == "off" and frames_kept:
        raise ConfigError(
            "sim.render = off draws no frames, but this run keeps frames or videos: set run.save_frames = off and "
            "run.video = off, or sim.render = auto"
        )
    if config.sim.render != "auto":
        return config
    looks = bool(frozenset(agent_class(config).requires) & DRAWN)
    return replace(config, sim=replace(config.sim, render="on" if looks or frames_kept else "off"))


def checkpoint_warnings(config: Config) -> list[str]:
    """Why ``config.vlm.model`` may be asked unlike it was trained; empty when it matches or has no note."""
    if config.agent.kind != "vlm":
        return []
    note = read_note(config.vlm.model)
    if note is None:
        return []
    if "unreadable" in note:
        return [f"{note['unreadable']}: unreadable checkpoint note; cannot check the strategy and prompt"]
    problems = []
    if note.get("strategy") != config.agent.strategy:
        problems.append(
            f"the checkpoint was trained for strategy {note.get('strategy')!r}, "
            f"evaluated with {config.agent.strategy!r}"
        )
    try:
        current = prompt_template_hash(config)
    except Exception as exc:  # a broken prompt fails the run elsewhere, with its own message
        current = f"unavailable ({exc})"
    if note.get("prompt_template_hash") != current:
        problems.append(
            f"the checkpoint was trained on prompt templates {note.get('prompt_template_hash')!r}, "
            f"evaluated with {current!r}"
        )
    trained_on, evaluated_with = note.get("visual_input"), evaluated_visual_input(config)
    if trained_on and evaluated_with and trained_on != evaluated_with:
        problems.append(
            f"the checkpoint was trained on frames sent as {trained_on}, evaluated with {evaluated_with} "
            "(agent.visual_input)"
        )
    return [f"{config.vlm.model}: {p}" for p in problems]


DEFAULT_COMPONENTS = Components(simulator=make_simulator, model=run_model, agent=make_agent)
"""The real factories: what every run uses unless a test hands it doubles."""
