"""The one driver of step programs: advances every slot's step round by round, batching model calls.

Each agent's step is a generator (:data:`plugnav.core.StepProgram`). :func:`drive` starts them all,
collects the calls each one yields, sends the calls of a round that share their
:class:`~plugnav.core.GenerationSettings` to the model as one ``generate`` batch, hands every program
its completions, and repeats until every program has returned its :class:`~plugnav.core.Decision`.
A program that yields nothing costs no call. One episode, a lockstep batch of K, worker processes
and Ray actors all decide through this function, so they make the same calls in the same order.

A model that answers whole calls (:class:`~plugnav.core.AnswersCalls`: the export's expert, which needs
each call's tag) gets the round's calls as one list, in the order the programs yielded them, instead of
``generate`` batches; everything else about the round is the same.

A batch that fails is asked again row by row, so a failure costs only the slots whose own call
fails; a failed call, or a transient failure inside an agent (:data:`TRANSIENT_ERRORS`), ends its slot's
step with the exception, which the runner records as the episode's error. A server refusing for a limit it
was started with (:class:`~plugnav.errors.ServerLimitError`) would refuse every episode alike, so it
propagates and stops the run at its first call. Any other exception is a bug in an agent and propagates.
"""

from __future__ import annotations

from collections.abc import Sequence

from plugnav.core import AnswersCalls, Completion, Decision, ModelCall, StepProgram, VisionLanguageModel
from plugnav.errors import PlugnavError, ServerLimitError

Outcome = Decision | Exception
"""What a step ends in: the agent's decision, or the exception that stopped it (the episode's error)."""

TRANSIENT_ERRORS: tuple[type[BaseException], ...] = (PlugnavError, OSError, TimeoutError)
"""Failures that cost one episode, not the run, wherever an agent raises them: a server gone or refusing
(``PlugnavError`` after the backend's retries, ``ConnectionError``), a file that cannot be read. Anything else
raised by an agent's code is a bug and propagates."""

MODEL_ERRORS: tuple[type[BaseException], ...] = (*TRANSIENT_ERRORS, RuntimeError, ValueError)
"""Failures of a ``generate`` call that cost the calling episode: the above, and a request the model cannot
take (transformers raises ``ValueError`` or ``RuntimeError`` for a prompt longer than the model's context)."""


Answerer = VisionLanguageModel | AnswersCalls
"""What answers a run's model calls: a vision-language model, or a model that answers whole calls."""


class NoModelError(PlugnavError):
    """An agent asked for a model call in a run that has no model."""


def drive(model: Answerer | None, programs: Sequence[StepProgram]) -> list[Outcome]:
    """Run each step program to its decision; one outcome per program, in order.

    Args:
        model: what answers the calls (a VLM, or an :class:`~plugnav.core.AnswersCalls`); ``None`` when no
            agent of the run calls one.
        programs: fresh step programs (``agent.plan_step(observation)``), one per running slot.

    Raises:
        Exception: what an agent's own code raised (a bug) propagates, after the other programs are closed.
    """
    outcomes: list[Outcome | None] = [None] * len(programs)
    pending: dict[int, list[ModelCall]] = {}
    try:
        for i, program in enumerate(programs):
            _advance(i, program, None, outcomes, pending)
        while pending:
            replies = _answer(model, pending)
            pending = {}
            for i, answer in replies.items():
                failure = next((a for a in answer if isinstance(a, Exception)), None)
                if failure is not None:
                    programs[i].close()
                    outcomes[i] = failure
                    continue
                _advance(i, programs[i], answer, outcomes, pending)  # type: ignore[arg-type]
    except BaseException:
        for program in programs:
            program.close()
        raise
    return [outcome for outcome in outcomes if outcome is not None]


def drive_one(model: Answerer | None, program: StepProgram) -> Decision:
    """One step program to its decision; a failed model call raises."""
    (outcome,) = drive(model, [program])
    if isinstance(outcome, Exception):
        raise outcome
    return outcome


def _advance(
    i: int,
    program: StepProgram,
    completions: list[Completion] | None,
    outcomes: list[Outcome | None],
    pending: dict[int, list[ModelCall]],
) -> None:
    """Send ``completions`` into program ``i`` (``None`` starts it) until it yields calls or returns."""
    try:
        calls = next(program) if completions is None else program.send(completions)
        while not calls:  # a round of no calls needs no model: answer it at once
            calls = program.send([])
    except TRANSIENT_ERRORS as exc:
        outcomes[i] = exc
        return
    except StopIteration as stop:
        if not isinstance(stop.value, Decision):
            raise TypeError(f"a step program returned {type(stop.value).__name__}, not a Decision") from None
        outcomes[i] = stop.value
        return
    if not isinstance(calls, list) or not all(isinstance(c, ModelCall) for c in calls):
        raise TypeError(f"a step program must yield a list of ModelCall; got {calls!r:.200}")
    pending[i] = calls


def _answer(model: Answerer | None, pending: dict[int, list[ModelCall]]) -> dict[int, list[Completion | Exception]]:
    """Every pending call answered, batched by settings; per slot, in the order the slot yielded them."""
    if model is None:
        raise NoModelError("an agent asked for a model call, but this run has no vision-language model")
    answers_calls = isinstance(model, AnswersCalls)
    groups: dict[tuple, list[tuple[int, int, ModelCall]]] = {}
    for i, calls in pending.items():
        for j, call in enumerate(calls):
            groups.setdefault(() if answers_calls else call.settings.batch_key(), []).append((i, j, call))
    answers: dict[int, list[Completion | Exception]] = {i: [None] * len(calls) for i, calls in pending.items()}  # type: ignore[misc]
    for rows in groups.values():
        for (i, j, _), completion in zip(rows, complete(model, [call for _, _, call in rows]), strict=True):
            answers[i][j] = completion
    return answers


def complete(model: Answerer, calls: Sequence[ModelCall]) -> list[Completion | Exception]:
    """Completions for calls that share their settings (any calls, for an :class:`~plugnav.core.AnswersCalls`):
    one batch, or one call per row if the batch fails; a row that fails is its exception."""
    try:
        if isinstance(model, AnswersCalls):
            completions = model.answer(calls)
        else:
            completions = model.generate([call.messages for call in calls], calls[0].settings)
        if len(completions) != len(calls):
            raise PlugnavError(f"the model returned {len(completions)} completions for {len(calls)} prompts")
    except ServerLimitError:
        raise
    except MODEL_ERRORS as exc:
        if len(calls) == 1:
            return [exc]
        return [answer for call in calls for answer in complete(model, [call])]
    return list(completions)
