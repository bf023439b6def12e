"""What the waypoints and the graph strategies share: the VLM chooses one of the numbers offered at a decision.

:class:`NumberChooser` is the base of ``WaypointsAgent`` (:mod:`plugnav.agent.waypoints`) and ``GraphAgent``
(:mod:`plugnav.agent.graph`): the strategy's templates (``system``, ``user``, ``retry`` in its prompt folder), the
look-around before a decision, the decision call with its re-asks (:func:`plugnav.agent.retry.ask_until_usable`),
the stop check (:func:`plugnav.agent.options.confirm_stop`), the history the prompt shows, and the call budget.
A strategy says what it offers (``_decide``), what its prompt context adds (``_context``), how the user message is
laid out (``_messages``) and what it carries on with between decisions (``_follow_plan``).
"""

from __future__ import annotations

import abc
import functools
from collections.abc import Callable, Generator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Self

import jinja2
import numpy as np

from plugnav.agent.budget import decision_text_tokens, image_tokens, look_around_views, verify_text_tokens
from plugnav.agent.choice import STOP, Choice, choice_schema, parse_choice, read_choice
from plugnav.agent.options import (
    VERIFY_TAG,
    AroundView,
    LookAround,
    confirm_stop,
    option_templates,
    render_option,
    resolve_look_around,
    strip_parts,
    verify_schema,
)
from plugnav.agent.prompt import hash_templates
from plugnav.agent.retry import ask_until_usable
from plugnav.config import AgentConfig, Config, WaypointsConfig
from plugnav.core import (
    Action,
    AgentContext,
    AgentSpec,
    CallBudget,
    ContentPart,
    Decision,
    Episode,
    GenerationSettings,
    ImagePart,
    Message,
    ModelCall,
    Observation,
    StepProgram,
)
from plugnav.errors import ConfigError

DEFAULT_LOOK_AROUND = "start"
TEMPLATE_NAMES = ("system", "user", "retry")


def alternative(value: object, numbers: Sequence[int]) -> int | None:
    """An offered number that a verify_stop reply names instead of stopping ("stop" is no alternative)."""
    choice = read_choice(value, numbers)
    return choice if isinstance(choice, int) else None


@functools.cache
def strategy_templates(folder: Path) -> dict[str, jinja2.Template]:
    """A strategy's ``system``, ``user`` and ``retry`` templates in ``folder``, loaded once."""
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(folder)),
        undefined=jinja2.StrictUndefined,
        autoescape=False,  # plain-text prompts
        trim_blocks=True,
        lstrip_blocks=True,
    )
    try:
        return {name: env.get_template(f"{name}.j2") for name in TEMPLATE_NAMES}
    except jinja2.TemplateError as exc:
        raise ConfigError(f"prompt template in {folder}: {exc}") from None


@dataclass(frozen=True)
class WaypointsEntry:
    """One past decision, as the waypoints (and graph) prompt shows it."""

    step: int
    choice: str  # "2 (walk 1.5 m, 30 deg to your left)" or "stop"
    reflection: str


@dataclass(frozen=True)
class Answer:
    """What the model chose at a decision, after the re-asks and the stop check."""

    choice: Choice | None  # None: no reply parsed
    reflection: str
    traces: list  # every call's trace, in order
    extras: dict[str, Any]  # the stop check's, to which the strategy adds its own


class NumberChooser(abc.ABC):
    """The machinery of a strategy whose model chooses a number offered on its view (or ``stop``)."""

    requires = frozenset({"rgb", "depth"})
    visual_input = "images"  # the annotated view (and the plain one) go in as single images, never as video
    prompt_folder: ClassVar[Path]
    strategy: ClassVar[str]  # its ``--strategy`` name, for messages

    @classmethod
    def from_config(cls, config: Config, context: AgentContext) -> Self:
        if context.model is None:
            raise ConfigError(f"--strategy {cls.strategy} needs a vision-language model (configure the vlm section)")
        return cls._from_sections(config)

    @classmethod
    @abc.abstractmethod
    def _from_sections(cls, config: Config) -> Self:
        """The agent built from the configuration sections it reads."""
        ...

    @classmethod
    def template_hash(cls, config: Config) -> str:
        """``core.HashesPrompts``: this strategy's templates, and the option templates ``config`` turns on."""
        folder = cls.prompt_folder
        files = [(f"{folder.name}/{name}.j2", folder / f"{name}.j2") for name in TEMPLATE_NAMES]
        look_around = resolve_look_around(config.agent.look_around, DEFAULT_LOOK_AROUND)
        return hash_templates(files + option_templates(look_around, config.agent.stop_votes))

    @classmethod
    def _budget(cls, config: Config, images: int, options: int) -> CallBudget:
        """A decision with the look-around strip's views, ``images`` more images and ``options`` bytes of listed
        options (and its re-asks), and with ``agent.stop_votes`` > 1 a stop check (two frames)."""
        views = look_around_views(config, resolve_look_around(config.agent.look_around, DEFAULT_LOOK_AROUND))
        images += views
        image = image_tokens(config)
        folder = cls.prompt_folder
        templates = [folder / "system.j2", folder / "user.j2"]
        text = decision_text_tokens(config, templates, folder / "retry.j2", views, options)
        budget = CallBudget(images, 0, text + images * image)
        if config.agent.stop_votes > 1:
            budget = budget.widest(CallBudget(2, 0, verify_text_tokens(config, options) + 2 * image))
        return budget

    def __init__(self, config: AgentConfig, waypoints: WaypointsConfig) -> None:
        self.config = config
        self.waypoints = waypoints
        self.look_mode = resolve_look_around(config.look_around, DEFAULT_LOOK_AROUND)
        self._templates = strategy_templates(self.prompt_folder)
        self._spec = AgentSpec()
        self._look = LookAround(self.look_mode, config.look_around_views, self._spec)
        self._history: list[WaypointsEntry] = []
        self._instruction = ""
        self._max_steps = 0
        self._steps_done = 0

    def reset(self, episode: Episode, spec: AgentSpec, max_steps: int) -> None:
        self._spec = spec
        self._look.reset(spec)
        self._history = []
        self._instruction = episode.instruction_text
        self._max_steps = max_steps
        self._steps_done = 0
        self._new_episode()

    @abc.abstractmethod
    def _new_episode(self) -> None:
        """What the strategy forgets at an episode's start (its plan, its map); ``self._spec`` is the new one."""
        ...

    def plan_step(self, observation: Observation) -> StepProgram:
        frame = self._steps_done
        self._steps_done += 1
        planned = self._follow_plan(observation)
        if planned is not None:
            return planned
        turn = self._look.turn(observation, frame)
        if turn is not None:
            return Decision(turn, extras={"decision": False, "look_around": True})
        return (yield from self._decide(observation, frame, self._look.take_views()))

    @abc.abstractmethod
    def _follow_plan(self, observation: Observation) -> Decision | None:
        """The next step of the plan a past decision made, if one is under way."""
        ...

    @abc.abstractmethod
    def _decide(self, observation: Observation, frame: int, views: Sequence[AroundView]) -> StepProgram:
        """The decision at ``observation``: offer, ask (:meth:`_ask`), carry out, remember (:meth:`_decided`)."""
        ...

    @abc.abstractmethod
    def _context(self, step: int, offered: Any = None) -> dict[str, Any]:
        """The templates' context at ``step``, with what is ``offered`` (nothing offered: a retry)."""
        ...

    def _ask(
        self, messages: tuple[Message, ...], numbers: Sequence[int], verify: Callable[[], ModelCall]
    ) -> Generator[Any, Any, Answer]:
        """The decision call and its re-asks; a ``stop`` is checked with ``verify`` calls under ``stop_votes`` > 1."""
        settings = self._settings(numbers)

        def retry(call: ModelCall, reply: str, error: str) -> ModelCall:
            again = self._render("retry", error=error, choices=numbers)
            return ModelCall(
                (*call.messages, Message("assistant", (reply,)), Message("user", (again,))), settings, "retry"
            )

        parsed, traces = yield from ask_until_usable(
            ModelCall(messages, settings, "decide"),
            lambda text: parse_choice(text, numbers),
            retry,
            self.config.parse_retries,
        )
        reflection = parsed.reflection[: self.config.reflection_max_chars]
        choice: Choice | None = parsed.choice
        extras: dict[str, Any] = {}
        if choice == STOP and self.config.stop_votes > 1:
            checked = yield from confirm_stop(
                self.config.stop_votes, verify, functools.partial(alternative, numbers=numbers)
            )
            traces.extend(checked.traces)
            extras.update(checked.extras())
            if checked.veto is not None:
                choice = checked.veto.alternative
        return Answer(choice, reflection, traces, extras)

    def _decided(
        self,
        frame: int,
        action: Action,
        label: str,
        answer: Answer,
        views: Sequence[AroundView],
        pictures: dict[str, np.ndarray],
    ) -> Decision:
        """The decision's record, the choice (as ``label``) remembered for the next prompts."""
        self._history.append(WaypointsEntry(frame + 1, label, answer.reflection))
        extras = answer.extras
        if views:
            extras["look_around_views"] = [v.label for v in views]
        return Decision(action, answer.reflection, calls=tuple(answer.traces), extras=extras, pictures=pictures)

    def _settings(self, numbers: Sequence[int]) -> GenerationSettings:
        schema = choice_schema(numbers, self.config.reflection_max_chars) if self.config.structured_output else None
        return GenerationSettings(self.config.max_new_tokens, self.config.temperature, schema)

    def _history_context(self, step: int) -> dict[str, Any]:
        """The part of the templates' context every such strategy has: the task, the step and the history."""
        window = self.config.history_window
        history = self._history[-window:] if window else []
        last = self._history[-1] if self._history else None
        return {
            "spec": self._spec,
            "max_steps": self._max_steps,
            "instruction": self._instruction,
            "history": [{"step": e.step, "choice": e.choice, "reflection": e.reflection} for e in history],
            "history_window": window,
            "step": step,
            "steps_left": self._max_steps - step + 1,
            "last_reflection": last.reflection if last is not None else "",
            "max_reflection_chars": self.config.reflection_max_chars,
            "plain_frame": self.waypoints.plain_frame,
        }

    def _render(self, name: str, **extra: Any) -> str:
        context = {**self._context(self._steps_done), **extra}
        try:
            return self._templates[name].render(context).strip()
        except jinja2.UndefinedError as exc:
            raise ConfigError(f"prompt template {self.prompt_folder / (name + '.j2')}: {exc.message}") from None

    def _prompt(self, context: dict[str, Any]) -> tuple[Message, str]:
        """The system message and the user template's text (its markers still in it) for ``context``."""
        system = Message("system", (self._templates["system"].render(context).strip(),))
        return system, self._templates["user"].render(context)

    def _user_message(
        self, text: str, views: Sequence[AroundView], images: Mapping[str, Sequence[ImagePart]]
    ) -> Message:
        """The user turn: the look-around strip, then ``text`` with each marker of ``images`` replaced by its images."""
        parts: list[ContentPart] = list(strip_parts(views, self._spec)) if views else []
        for piece in split_at_markers(text, tuple(images)):
            if piece in images:
                parts.extend(images[piece])
            elif piece.strip():
                parts.append(piece.strip())
        return Message("user", tuple(parts))

    def _stop_check(
        self,
        observation: Observation,
        frame: int,
        annotated: np.ndarray,
        numbers: Sequence[int],
        listed: Sequence[str],
        where: str,
    ) -> ModelCall:
        """A verify_stop call: the plain and the annotated frame, and the alternatives ``listed`` (``where`` says
        where they are: on the view, or also places seen earlier)."""
        options = f"Options instead of stopping ({where}):\n" + "\n".join(f"- {line}" for line in listed)
        text = render_option(
            "verify_stop.j2",
            instruction=self._instruction,
            history=[f"step {e.step}: chose {e.choice}" for e in self._history],
            alternatives=[str(n) for n in numbers],
            max_reflection_chars=self.config.reflection_max_chars,
        )
        schema = verify_schema(numbers, self.config.reflection_max_chars) if self.config.structured_output else None
        settings = GenerationSettings(self.config.max_new_tokens, self.config.temperature, schema)
        message = Message("user", (text, ImagePart(observation.rgb, frame), options, ImagePart(annotated)))
        return ModelCall((message,), settings, VERIFY_TAG)


def split_at_markers(text: str, markers: Sequence[str]) -> list[str]:
    """``text`` cut at every marker, the markers kept as pieces of their own."""
    pieces = [text]
    for marker in markers:
        cut: list[str] = []
        for piece in pieces:
            if piece in markers:
                cut.append(piece)
                continue
            parts = piece.split(marker)
            for k, part in enumerate(parts):
                if k:
                    cut.append(marker)
                cut.append(part)
        pieces = cut
    return pieces
