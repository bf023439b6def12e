"""Agent factories that make a Ray actor's process die, for the Ray executor's fault tests.

They are sent to the actors inside ``Components`` (pickled by reference), so this module must be
importable there: the test's Ray is started with the repository root on ``PYTHONPATH``.
"""

from __future__ import annotations

import os

from plugnav.config import Config
from plugnav.core import Agent, AgentSpec, Episode, Observation, Simulator, StepProgram, VisionLanguageModel
from plugnav.eval.components import DEFAULT_COMPONENTS

CRASH_STATUS = 3  # exit status of a process killed on purpose


def _claim(marker: str) -> bool:
    """True for the first process to ask (the marker file is created atomically), False afterwards."""
    try:
        os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except FileExistsError:
        return False
    return True


class CrashingAgent:
    """Wraps an agent; the process exits abruptly (no cleanup, like a segfault) when ``crash_now`` says so."""

    def __init__(self, inner: Agent, *, marker: str, at_act: int, episode_id: str) -> None:
        self.inner = inner
        self.marker = marker
        self.at_act = at_act  # crash at this decision of the process (1-based); 0 = never
        self.episode_id = episode_id  # crash at every reset of this episode; "" = never
        self.acts = 0

    def reset(self, episode: Episode, spec: AgentSpec, max_steps: int) -> None:
        if episode.episode_id == self.episode_id:
            os._exit(CRASH_STATUS)
        self.inner.reset(episode, spec, max_steps)

    @property
    def requires(self) -> frozenset[str]:
        return self.inner.requires

    def plan_step(self, observation: Observation) -> StepProgram:
        self.acts += 1
        if self.acts == self.at_act and _claim(self.marker):
            os._exit(CRASH_STATUS)
        return self.inner.plan_step(observation)


def crash_once_agent(
    config: Config, simulator: Simulator, model: VisionLanguageModel | None, *, marker: str, at_act: int
) -> Agent:
    """The configured agent, but the first actor to reach its ``at_act``-th decision dies (only one, ever)."""
    inner = DEFAULT_COMPONENTS.agent(config, simulator, model)
    return CrashingAgent(inner, marker=marker, at_act=at_act, episode_id="")


def crash_on_episode_agent(
    config: Config, simulator: Simulator, model: VisionLanguageModel | None, *, episode_id: str
) -> Agent:
    """The configured agent, but any actor that starts episode ``episode_id`` dies."""
    inner = DEFAULT_COMPONENTS.agent(config, simulator, model)
    return CrashingAgent(inner, marker="", at_act=0, episode_id=episode_id)
