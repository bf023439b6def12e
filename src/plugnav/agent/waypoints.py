"""The waypoints strategy and its oracle chooser: the agent chooses among a few navigable directions.

At a decision the depth image (and any panorama views) gives a handful of proposals
(:mod:`plugnav.agent.proposals`), drawn as numbered circles on the frame (:mod:`plugnav.agent.overlay`); the
model answers ``{"choice": <number or "stop">, "reflection": ...}``, constrained to the offered numbers. The
choice becomes primitive actions (:mod:`plugnav.agent.controller`) played out over the following steps with
no model call (records mark them ``"decision": false``); a collision cuts the plan. Look-around and stop
verification are the options of :mod:`plugnav.agent.options`.

``WaypointsOracleAgent`` chooses among the same proposals the one whose waypoint is closest to the goal
(geodesic), so its success rate is the ceiling of what any chooser reaches with these proposals.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jinja2
import numpy as np

from plugnav.agent.budget import (
    FRAME_MARKER_TOKENS,
    MESSAGE_TOKENS,
    frame_tokens,
    look_around_views,
    retry_tokens,
    strip_text_bytes,
    text_tokens,
    verify_text_tokens,
)
from plugnav.agent.choice import STOP, Choice, choice_schema, parse_choice, read_choice
from plugnav.agent.controller import Plan, primitives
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
from plugnav.agent.overlay import draw_proposals
from plugnav.agent.prompt import FRAMES_MARKER, PROMPTS_DIR, hash_templates
from plugnav.agent.proposals import WALK, Proposal, View, propose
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
    Point,
    StepProgram,
)
from plugnav.errors import ConfigError

PROMPT_FOLDER = PROMPTS_DIR / "waypoints"
OVERLAY = "overlay"  # the picture name of the annotated frame in the run folder (frames/<episode>/<step>_overlay.jpg)
DEFAULT_LOOK_AROUND = "start"
OPTION_BYTES = 60  # one offered option as listed: "2: walk 1.5 m, 30 deg to your left" and its line


def describe(proposal: Proposal) -> str:
    """The option as the prompt lists it: ``2: walk 1.5 m, 30 deg to your left``."""
    degrees = round(math.degrees(proposal.angle_rad))
    side = "ahead" if degrees == 0 else f"{abs(degrees)} deg to your {'left' if degrees > 0 else 'right'}"
    if proposal.kind == WALK:
        return f"{proposal.number}: walk {proposal.distance_m:.1f} m, {side}"
    if proposal.number == 0:
        return "0: turn around on the spot (180 deg), no walking"
    return f"{proposal.number}: turn {abs(degrees)} deg to your {'left' if degrees > 0 else 'right'}, no walking"


def observation_views(observation: Observation) -> list[View]:
    """The depth views at one pose: the forward camera and the panorama's views with depth."""
    if observation.depth is None:
        raise ConfigError("the waypoints strategy needs depth in every observation (sim.depth)")
    views = [View(observation.depth, 0.0)]
    views.extend(View(v.depth, v.yaw_offset_rad) for v in observation.panorama if v.depth is not None)
    return views


def waypoint_position(position: Point, heading_rad: float, proposal: Proposal) -> Point:
    """Where a walking proposal's waypoint lies in the world (Habitat convention)."""
    yaw = heading_rad + proposal.angle_rad
    return (
        position[0] - math.sin(yaw) * proposal.distance_m,
        position[1],
        position[2] - math.cos(yaw) * proposal.distance_m,
    )


def _alternative(value: object, numbers: Sequence[int]) -> int | None:
    """An offered number that a verify_stop reply names instead of stopping ("stop" is no alternative)."""
    choice = read_choice(value, numbers)
    return choice if isinstance(choice, int) else None


def _planned(action: Action, plan: Plan) -> Decision:
    return Decision(action, extras={"decision": False, "plan_left": plan.left})


def _chosen_extras(choice: Choice, proposals: Sequence[Proposal], plan_steps: int) -> dict[str, Any]:
    return {
        "decision": True,
        "choice": choice,
        "proposals": [p.to_json() for p in proposals],
        "plan_steps": plan_steps,
        "overlay": OVERLAY,
    }


@functools.cache
def _templates(folder: Path) -> dict[str, jinja2.Template]:
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(folder)),
        undefined=jinja2.StrictUndefined,
        autoescape=False,  # plain-text prompts
        trim_blocks=True,
        lstrip_blocks=True,
    )
    try:
        return {name: env.get_template(f"{name}.j2") for name in ("system", "user", "retry")}
    except jinja2.TemplateError as exc:
        raise ConfigError(f"prompt template in {folder}: {exc}") from None


@dataclass(frozen=True)
class WaypointsEntry:
    """One past decision, as the waypoints prompt shows it."""

    step: int
    choice: str  # "2 (walk 1.5 m, 30 deg to your left)" or "stop"
    reflection: str


class WaypointsAgent:
    """``core.Agent``: the VLM chooses among numbered waypoints drawn on its view (``--strategy waypoints``)."""

    requires = frozenset({"rgb", "depth"})
    visual_input = "images"  # the annotated view (and the plain one) go in as single images, never as video

    @classmethod
    def from_config(cls, config: Config, context: AgentContext) -> WaypointsAgent:
        if context.model is None:
            raise ConfigError("--strategy waypoints needs a vision-language model (configure the vlm section)")
        return cls(config.agent, config.waypoints)

    @classmethod
    def template_hash(cls, config: Config) -> str:
        """``core.HashesPrompts``: this strategy's templates, and the option templates ``config`` turns on."""
        files = [(f"waypoints/{name}.j2", PROMPT_FOLDER / f"{name}.j2") for name in ("system", "user", "retry")]
        look_around = resolve_look_around(config.agent.look_around, DEFAULT_LOOK_AROUND)
        return hash_templates(files + option_templates(look_around, config.agent.stop_votes))

    @classmethod
    def call_budget(cls, config: Config) -> CallBudget:
        """``core.StatesCallBudget``: a decision (the look-around strip, the annotated frame, the plain frame with
        ``waypoints.plain_frame``, the re-asks) and, with ``agent.stop_votes`` > 1, a stop check (two frames)."""
        views = look_around_views(config, resolve_look_around(config.agent.look_around, DEFAULT_LOOK_AROUND))
        images = views + 1 + int(config.waypoints.plain_frame)
        options = (config.waypoints.max_proposals + 3) * OPTION_BYTES  # walks, and turning around, left, right
        image = frame_tokens(config) + FRAME_MARKER_TOKENS
        templates = [PROMPT_FOLDER / "system.j2", PROMPT_FOLDER / "user.j2"]
        text = (
            text_tokens(templates, config, extra_bytes=strip_text_bytes(views) + options)
            + 2 * MESSAGE_TOKENS
            + retry_tokens(config, PROMPT_FOLDER / "retry.j2")
        )
        budget = CallBudget(images, 0, text + images * image)
        if config.agent.stop_votes > 1:
            budget = budget.widest(CallBudget(2, 0, verify_text_tokens(config, options) + 2 * image))
        return budget

    def __init__(self, config: AgentConfig, waypoints: WaypointsConfig) -> None:
        self.config = config
        self.waypoints = waypoints
        self.look_mode = resolve_look_around(config.look_around, DEFAULT_LOOK_AROUND)
        self._templates = _templates(PROMPT_FOLDER)
        self._spec = AgentSpec()
        self._look = LookAround(self.look_mode, config.look_around_views, self._spec)
        self._plan = Plan()
        self._history: list[WaypointsEntry] = []
        self._instruction = ""
        self._max_steps = 0
        self._steps_done = 0

    def reset(self, episode: Episode, spec: AgentSpec, max_steps: int) -> None:
        self._spec = spec
        self._look.reset(spec)
        self._plan.clear()
        self._history = []
        self._instruction = episode.instruction_text
        self._max_steps = max_steps
        self._steps_done = 0

    def plan_step(self, observation: Observation) -> StepProgram:
        frame = self._steps_done
        self._steps_done += 1
        if self._plan.pending(observation.collided):
            return _planned(self._plan.next(), self._plan)
        turn = self._look.turn(observation, frame)
        if turn is not None:
            return Decision(turn, extras={"decision": False, "look_around": True})
        views = self._look.take_views()
        proposals = propose(observation_views(observation), self._spec, self.waypoints)
        numbers = [p.number for p in proposals]
        annotated = draw_proposals(observation.rgb, proposals, self._spec)
        settings = self._settings(numbers)
        messages = self._messages(observation, frame, proposals, annotated, views)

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
                self.config.stop_votes,
                lambda: self._verify_call(observation, frame, annotated, proposals),
                functools.partial(_alternative, numbers=numbers),
            )
            traces.extend(checked.traces)
            extras.update(checked.extras())
            if checked.veto is not None:
                choice = checked.veto.alternative
        by_number = {p.number: p for p in proposals}
        if choice is None:
            action = self.config.fallback_action
            self._plan.clear()
            extras.update(_chosen_extras("fallback", proposals, 1), fallback=action.value)
        elif choice == STOP:
            action = Action.STOP
            extras.update(_chosen_extras(STOP, proposals, 0))
        else:
            plan = primitives(by_number[int(choice)], self._spec)
            action = self._plan.start(plan)
            extras.update(_chosen_extras(choice, proposals, len(plan)))
        label = STOP if choice == STOP else describe(by_number[int(choice)]) if choice is not None else "no choice"
        self._history.append(WaypointsEntry(frame + 1, label, reflection))
        if views:
            extras["look_around_views"] = [v.label for v in views]
        return Decision(action, reflection, calls=tuple(traces), extras=extras, pictures={OVERLAY: annotated})

    def _settings(self, numbers: Sequence[int]) -> GenerationSettings:
        schema = choice_schema(numbers, self.config.reflection_max_chars) if self.config.structured_output else None
        return GenerationSettings(self.config.max_new_tokens, self.config.temperature, schema)

    def _context(self, step: int, proposals: Sequence[Proposal]) -> dict[str, Any]:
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
            "options": [describe(p) for p in proposals],
            "choices": [p.number for p in proposals],
            "max_reflection_chars": self.config.reflection_max_chars,
            "plain_frame": self.waypoints.plain_frame,
            "frames": FRAMES_MARKER,
        }

    def _render(self, name: str, **extra: Any) -> str:
        context = {**self._context(self._steps_done, ()), **extra}
        try:
            return self._templates[name].render(context).strip()
        except jinja2.UndefinedError as exc:
            raise ConfigError(f"prompt template {PROMPT_FOLDER / (name + '.j2')}: {exc.message}") from None

    def _messages(
        self,
        observation: Observation,
        frame: int,
        proposals: Sequence[Proposal],
        annotated: np.ndarray,
        views: Sequence[AroundView],
    ) -> tuple[Message, ...]:
        context = self._context(frame + 1, proposals)
        system = Message("system", (self._templates["system"].render(context).strip(),))
        before, _, after = self._templates["user"].render(context).partition(FRAMES_MARKER)
        parts: list[ContentPart] = []
        if views:
            parts.extend(strip_parts(views, self._spec))
        if before.strip():
            parts.append(before.strip())
        parts.append(ImagePart(annotated))
        if self.waypoints.plain_frame:
            parts.append(ImagePart(observation.rgb, frame))
        if after.strip():
            parts.append(after.strip())
        return (system, Message("user", tuple(parts)))

    def _verify_call(
        self, observation: Observation, frame: int, annotated: np.ndarray, proposals: Sequence[Proposal]
    ) -> ModelCall:
        numbers = [p.number for p in proposals]
        text = render_option(
            "verify_stop.j2",
            instruction=self._instruction,
            history=[f"step {e.step}: chose {e.choice}" for e in self._history],
            alternatives=[str(n) for n in numbers],
            max_reflection_chars=self.config.reflection_max_chars,
        )
        options = "Options instead of stopping (drawn on the view):\n" + "\n".join(
            f"- {describe(p)}" for p in proposals
        )
        schema = verify_schema(numbers, self.config.reflection_max_chars) if self.config.structured_output else None
        settings = GenerationSettings(self.config.max_new_tokens, self.config.temperature, schema)
        message = Message("user", (text, ImagePart(observation.rgb, frame), options, ImagePart(annotated)))
        return ModelCall((message,), settings, VERIFY_TAG)
