"""The export's model: the strategy's expert answers the agent's calls (:class:`~plugnav.core.AnswersCalls`).

``plugnav data export`` runs the real strategy agent through the evaluation driver with an
:class:`ExpertAnswers` as its model. The driver hands it whole calls, so it sees each call's tag: a stop check
(``verify_stop``) is answered with the verdict the expert's label implies, every other call with the expert's
reply in the strategy's format. Each answer keeps the row's target (the expert's) beside what the agent was
told (another answer on a DAgger decision), so the rows teach the expert's answer from the states reached.
"""

from __future__ import annotations

import random
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from plugnav.agent.options import VERIFY_TAG, parse_verdict
from plugnav.core import (
    Action,
    AgentSpec,
    Completion,
    Decision,
    Episode,
    GenerationSettings,
    ModelCall,
    Observation,
    VisionLanguageModel,
)
from plugnav.errors import PlugnavError
from plugnav.eval.driver import complete
from plugnav.train.experts import Expert, Label, verdict_value

UNREADABLE = "unreadable"  # the executed_label of a call whose DAgger-model reply names no usable answer


@dataclass(frozen=True)
class Answer:
    """How one call of an export was answered: the row's target, and what the agent was told."""

    label: Label  # the expert's answer at this decision
    target: str  # the row's reply: what the model should have answered this call
    given: str  # what the agent was answered (differs on a DAgger decision)
    value: str  # ``target``'s answer in the reply's terms
    executed: str  # ``given``'s
    keep: bool = True  # written as a row (not a stop check of a stop that is not at the goal)


class ExpertAnswers:
    """The export's model (:class:`~plugnav.core.AnswersCalls`): the expert answers the agent's calls.

    The expert labels a decision at its first call (a step without calls is not asked). With ``dagger_rate`` P
    a decision follows another answer with probability P: with a DAgger model, the model answers every call of
    the decision (its retries and stop checks too), as at test time; without one, a random offer. The rows
    (:attr:`answered`) still hold the expert's answers.
    """

    def __init__(self, expert: Expert, dagger_rate: float, model: VisionLanguageModel | None) -> None:
        self.expert = expert
        self.dagger_rate = dagger_rate
        self.model = model
        self.rng = random.Random()
        self.observation: Observation | None = None
        self.label: Label | None = None
        self.executed = ""
        self.answered: list[tuple[ModelCall, Answer]] = []  # this step's calls and answers, in the order asked
        self._dagger = False

    def generate(self, batch: Any, settings: GenerationSettings) -> list[Completion]:
        raise PlugnavError("the export's expert answers whole calls (AnswersCalls.answer), not bare conversations")

    def reset(self, episode: Episode, spec: AgentSpec, max_steps: int, seed: int) -> None:
        """A new rollout: the expert reset, the DAgger draws seeded per episode."""
        self.expert.reset(episode, spec, max_steps)
        self.rng = random.Random(f"{seed}:{episode.episode_id}")  # str seeds hash stably across processes

    def start_step(self, observation: Observation) -> None:
        self.observation, self.label, self.executed, self.answered, self._dagger = observation, None, "", [], False

    def carried_out(self, observation: Observation, decision: Decision) -> None:
        if self.label is not None:  # the expert was asked at this step
            self.expert.carried_out(observation, decision)

    def answer(self, calls: Sequence[ModelCall]) -> list[Completion]:
        """:class:`~plugnav.core.AnswersCalls`: the text each call is answered with, in order."""
        round_ = [(call, self._answer(call)) for call in calls]
        self.answered.extend(round_)
        return [Completion(answer.given, 0.0) for _, answer in round_]

    def _answer(self, call: ModelCall) -> Answer:
        label = self._label()
        asked = self._dagger and self.model is not None
        given = self._ask(call) if asked else ""
        if call.tag == VERIFY_TAG:
            verdict = self.expert.verdict(label)
            value = verdict_value(label.action is Action.STOP)
            keep = label.reached or label.action is not Action.STOP
            if not asked:
                return Answer(label, verdict, verdict, value, value, keep)
            reached = parse_verdict(given, lambda alternative: alternative).reached
            return Answer(label, verdict, given, value, verdict_value(reached), keep)
        target = self.expert.reply(label.value, label)
        if asked:
            read = self.expert.read(given, label)
            self.executed = read if read is not None else UNREADABLE
            return Answer(label, target, given, label.value, self.executed)
        return Answer(label, target, self.expert.reply(self.executed, label), label.value, self.executed)

    def _ask(self, call: ModelCall) -> str:
        assert self.model is not None
        (completion,) = complete(self.model, [call])
        if isinstance(completion, Exception):
            raise completion
        return completion.text

    def _label(self) -> Label:
        if self.label is None:
            assert self.observation is not None  # start_step comes first
            self.label = self.expert.label(self.observation)
            self.executed = self.label.value
            self._dagger = self.label.action is not Action.STOP and self.rng.random() < self.dagger_rate
            if self._dagger and self.model is None:
                self.executed = self.rng.choice(self.label.alternatives)
        return self.label
