"""How the decisions of one lockstep step are made: one agent at a time, or one batched model call.

A :class:`Decider` takes the agents of the running slots and their observations and returns, per
slot, the agent's :class:`~plugnav.core.Decision` or the exception it raised (the runner records an
exception as the episode's error and goes on).

:class:`SequentialDecider` calls ``agent.act`` per slot: right for baselines. :class:`BatchedDecider`
serves VLM agents, whose step splits into ``prepare`` (the model request) and ``consume`` (the decision,
or a re-ask after a reply that did not parse): the requests of all slots go to the model as one
``generate(batch)`` call, and so do their re-asks.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

from plugnav.agent.vlm_agent import VLMAgent, decide_batch
from plugnav.core import Agent, Decision, Observation, VisionLanguageModel


class Decider(Protocol):
    def decide(self, agents: Sequence[Agent], observations: Sequence[Observation]) -> list[Decision | Exception]:
        """One outcome per slot, in order."""
        ...


class SequentialDecider:
    """Asks each agent in turn."""

    def decide(self, agents: Sequence[Agent], observations: Sequence[Observation]) -> list[Decision | Exception]:
        outcomes: list[Decision | Exception] = []
        for agent, observation in zip(agents, observations, strict=True):
            try:
                outcomes.append(agent.act(observation))
            except Exception as exc:  # recorded as the episode's error by the runner
                outcomes.append(exc)
        return outcomes


class BatchedDecider:
    """Sends the model requests of all slots as one ``generate`` call per round.

    VLM agents go through :func:`plugnav.agent.vlm_agent.decide_batch` (round 1: every prompt; later rounds:
    the re-asks); when a batched call fails its rows are asked one by one, so a failure is only the error of
    the slots whose own request fails. Agents that do not
    use the model (baselines) are asked one at a time.
    """

    def __init__(self, model: VisionLanguageModel) -> None:
        self.model = model
        self._sequential = SequentialDecider()

    def decide(self, agents: Sequence[Agent], observations: Sequence[Observation]) -> list[Decision | Exception]:
        if not all(isinstance(agent, VLMAgent) for agent in agents):
            return self._sequential.decide(agents, observations)
        try:
            return decide_batch(self.model, agents, observations)  # type: ignore[arg-type]
        except Exception as exc:  # not the model (decide_batch keeps those per slot): an agent's own bug
            return [exc] * len(agents)
