"""The graph strategy and its oracle chooser: waypoints in view, plus the frontier places the agent saw earlier.

At each decision the waypoints proposals (:mod:`plugnav.agent.proposals`) are made from depth as for the waypoints
strategy and drawn on the frame; the agent's memory (:mod:`plugnav.agent.graph_memory`) adds the decision place and
the proposed waypoints to a topological map. The choice offered is the numbered proposals in view and up to
``graph.max_frontiers`` frontier nodes out of view (nearest along known edges first), numbered after them, each
described by what the agent can know: where it lies from here, how far along known edges, when it was seen. With
``graph.picture`` a picture of the map (:mod:`plugnav.agent.graph_picture`) goes with the view. Choosing a frontier
walks back along known edges with the local controller (:mod:`plugnav.agent.controller`), a leg per edge, with no
model call; a collision ends the walk and the frontier is forgotten.

Images per decision call: 1 (the annotated view) + 1 with ``graph.picture`` + 1 with ``waypoints.plain_frame``,
plus the look-around strip's views at the decision that follows a look-around.

Records: every decision's ``extras`` carry ``kind`` (``in_view``, ``backtrack``, ``stop``, ``fallback``), the
graph's size (``graph_nodes``, ``graph_edges``, ``graph_frontiers``) and what the decision added to it
(``graph_changes``), from which the report draws the agent's map.

``GraphOracleAgent`` chooses as the waypoints oracle does among the proposals in view; where that would turn for want
of a waypoint that gets closer, it walks back to an offered frontier that is closer to the goal (geodesic,
privileged); where it would stop short of the goal, to any offered frontier (shortest walk plus remaining distance
first).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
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
from plugnav.agent.choice import STOP, Choice, choice_schema, parse_choice
from plugnav.agent.controller import primitives
from plugnav.agent.graph_offer import BACKTRACK, IN_VIEW, GraphTracker, Offer, Walker, describe_frontier
from plugnav.agent.graph_picture import draw_graph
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
from plugnav.agent.retry import ask_until_usable
from plugnav.agent.waypoints import (
    DEFAULT_LOOK_AROUND,
    OPTION_BYTES,
    OVERLAY,
    WaypointsEntry,
    _alternative,
    _templates,
    describe,
)
from plugnav.config import AgentConfig, Config, GraphConfig, WaypointsConfig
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

PROMPT_FOLDER = PROMPTS_DIR / "graph"
FRONTIER_BYTES = 120  # a frontier as listed: "6: go back to a place seen 3 decisions ago, 4.2 m along known paths, ..."
PICTURE = "graph"  # the picture name of the map in the run folder (frames/<episode>/<step>_graph.jpg)
MAP_MARKER = "\x1eplugnav-graph\x1e"  # what ``{{ map }}`` renders to: the graph picture goes there


def _planned(action: Action, walker: Walker) -> Decision:
    return Decision(action, extras={"decision": False, "plan_left": walker.left})


def _chosen_extras(choice: Choice | str, kind: str, offer: Offer, plan_steps: int) -> dict[str, Any]:
    extras = {"decision": True, "choice": choice, "kind": kind, **offer.extras()}
    return {**extras, "plan_steps": plan_steps, "overlay": OVERLAY}


class GraphAgent:
    """``core.Agent``: the VLM chooses among waypoints in view and remembered frontiers (``--strategy graph``)."""

    requires = frozenset({"rgb", "depth"})
    visual_input = "images"

    @classmethod
    def from_config(cls, config: Config, context: AgentContext) -> GraphAgent:
        if context.model is None:
            raise ConfigError("--strategy graph needs a vision-language model (configure the vlm section)")
        return cls(config.agent, config.waypoints, config.graph)

    @classmethod
    def call_budget(cls, config: Config) -> CallBudget:
        """``core.StatesCallBudget``: a decision (the look-around strip after a look-around, the annotated view, the
        graph picture with ``graph.picture``, the plain frame with ``waypoints.plain_frame``, the re-asks) and,
        with ``agent.stop_votes`` > 1, a stop check (the plain and the annotated frame)."""
        views = look_around_views(config, resolve_look_around(config.agent.look_around, DEFAULT_LOOK_AROUND))
        images = views + 1 + int(config.graph.picture) + int(config.waypoints.plain_frame)
        options = (config.waypoints.max_proposals + 3) * OPTION_BYTES + config.graph.max_frontiers * FRONTIER_BYTES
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

    @classmethod
    def template_hash(cls, config: Config) -> str:
        """``core.HashesPrompts``: this strategy's templates, and the option templates ``config`` turns on."""
        files = [(f"graph/{name}.j2", PROMPT_FOLDER / f"{name}.j2") for name in ("system", "user", "retry")]
        look_around = resolve_look_around(config.agent.look_around, DEFAULT_LOOK_AROUND)
        return hash_templates(files + option_templates(look_around, config.agent.stop_votes))

    def __init__(self, config: AgentConfig, waypoints: WaypointsConfig, graph: GraphConfig) -> None:
        self.config = config
        self.waypoints = waypoints
        self.graph = graph
        self.look_mode = resolve_look_around(config.look_around, DEFAULT_LOOK_AROUND)
        self._templates = _templates(PROMPT_FOLDER)
        self._spec = AgentSpec()
        self._look = LookAround(self.look_mode, config.look_around_views, self._spec)
        self._tracker = GraphTracker(graph, waypoints)
        self._walker = Walker()
        self._history: list[WaypointsEntry] = []
        self._instruction = ""
        self._max_steps = 0
        self._steps_done = 0

    def reset(self, episode: Episode, spec: AgentSpec, max_steps: int) -> None:
        self._spec = spec
        self._look.reset(spec)
        self._tracker.reset()
        self._walker.reset(spec)
        self._history = []
        self._instruction = episode.instruction_text
        self._max_steps = max_steps
        self._steps_done = 0

    def plan_step(self, observation: Observation) -> StepProgram:
        frame = self._steps_done
        self._steps_done += 1
        planned = self._walker.next(observation)
        if planned is not None:
            return _planned(planned, self._walker)
        turn = self._look.turn(observation, frame)
        if turn is not None:
            return Decision(turn, extras={"decision": False, "look_around": True})
        views = self._look.take_views()
        offer = self._tracker.update(observation, self._spec)
        numbers = offer.numbers
        annotated = draw_proposals(observation.rgb, offer.proposals, self._spec)
        pictures = {OVERLAY: annotated}
        if self.graph.picture:
            offered = {f.node: f.number for f in offer.frontiers}
            pictures[PICTURE] = draw_graph(
                self._tracker.memory,
                observation.position,
                observation.heading_rad,
                offered,
                observation.rgb.shape[1],
                observation.rgb.shape[0],
            )
        settings = self._settings(numbers)
        messages = self._messages(observation, frame, offer, pictures, views)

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
                lambda: self._verify_call(observation, frame, annotated, offer),
                functools.partial(_alternative, numbers=numbers),
            )
            traces.extend(checked.traces)
            extras.update(checked.extras())
            if checked.veto is not None:
                choice = checked.veto.alternative
        action, chosen_extras, label = self._carry_out(choice, offer, observation)
        extras.update(chosen_extras)
        self._history.append(WaypointsEntry(frame + 1, label, reflection))
        if views:
            extras["look_around_views"] = [v.label for v in views]
        return Decision(action, reflection, calls=tuple(traces), extras=extras, pictures=pictures)

    def _carry_out(self, choice: Choice | None, offer: Offer, observation: Observation) -> tuple[Action, dict, str]:
        frontier = offer.frontier(choice)
        self._tracker.walking_to(frontier)
        if choice is None:
            self._walker.clear()
            action = self.config.fallback_action
            extras = _chosen_extras("fallback", "fallback", offer, 1)
            return action, {**extras, "fallback": action.value}, "no choice"
        if choice == STOP:
            self._walker.clear()
            return Action.STOP, _chosen_extras(STOP, STOP, offer, 0), STOP
        if frontier is not None:
            first = self._walker.start_legs(self._tracker.legs(frontier), observation)
            action = first if first is not None else self.config.fallback_action
            extras = _chosen_extras(choice, BACKTRACK, offer, self._walker.left + 1)
            extras["route"] = list(frontier.route)
            return action, extras, describe_frontier(frontier, self._tracker.decisions)
        proposal = next(p for p in offer.proposals if p.number == choice)
        plan = primitives(proposal, self._spec)
        return self._walker.start(plan), _chosen_extras(choice, IN_VIEW, offer, len(plan)), describe(proposal)

    def _settings(self, numbers: Sequence[int]) -> GenerationSettings:
        schema = choice_schema(numbers, self.config.reflection_max_chars) if self.config.structured_output else None
        return GenerationSettings(self.config.max_new_tokens, self.config.temperature, schema)

    def _context(self, step: int, offer: Offer | None) -> dict[str, Any]:
        window = self.config.history_window
        history = self._history[-window:] if window else []
        last = self._history[-1] if self._history else None
        decision = self._tracker.decisions
        return {
            "spec": self._spec,
            "max_steps": self._max_steps,
            "instruction": self._instruction,
            "history": [{"step": e.step, "choice": e.choice, "reflection": e.reflection} for e in history],
            "history_window": window,
            "step": step,
            "steps_left": self._max_steps - step + 1,
            "last_reflection": last.reflection if last is not None else "",
            "options": [describe(p) for p in offer.proposals] if offer else [],
            "frontiers": [describe_frontier(f, decision) for f in offer.frontiers] if offer else [],
            "choices": offer.numbers if offer else [],
            "max_reflection_chars": self.config.reflection_max_chars,
            "plain_frame": self.waypoints.plain_frame,
            "picture": self.graph.picture,
            "graph_nodes": offer.nodes if offer else 0,
            "frames": FRAMES_MARKER,
            "map": MAP_MARKER,
        }

    def _render(self, name: str, **extra: Any) -> str:
        context = {**self._context(self._steps_done, None), **extra}
        try:
            return self._templates[name].render(context).strip()
        except jinja2.UndefinedError as exc:
            raise ConfigError(f"prompt template {PROMPT_FOLDER / (name + '.j2')}: {exc.message}") from None

    def _messages(
        self,
        observation: Observation,
        frame: int,
        offer: Offer,
        pictures: dict[str, np.ndarray],
        views: Sequence[AroundView],
    ) -> tuple[Message, ...]:
        context = self._context(frame + 1, offer)
        system = Message("system", (self._templates["system"].render(context).strip(),))
        text = self._templates["user"].render(context)
        parts: list[ContentPart] = []
        if views:
            parts.extend(strip_parts(views, self._spec))
        images: dict[str, list[ImagePart]] = {FRAMES_MARKER: [ImagePart(pictures[OVERLAY])], MAP_MARKER: []}
        if self.waypoints.plain_frame:
            images[FRAMES_MARKER].append(ImagePart(observation.rgb, frame))
        if PICTURE in pictures:
            images[MAP_MARKER].append(ImagePart(pictures[PICTURE]))
        for piece in _split(text, (FRAMES_MARKER, MAP_MARKER)):
            if piece in images:
                parts.extend(images[piece])
            elif piece.strip():
                parts.append(piece.strip())
        return (system, Message("user", tuple(parts)))

    def _verify_call(self, observation: Observation, frame: int, annotated: np.ndarray, offer: Offer) -> ModelCall:
        numbers = offer.numbers
        text = render_option(
            "verify_stop.j2",
            instruction=self._instruction,
            history=[f"step {e.step}: chose {e.choice}" for e in self._history],
            alternatives=[str(n) for n in numbers],
            max_reflection_chars=self.config.reflection_max_chars,
        )
        listed = [describe(p) for p in offer.proposals] + [
            describe_frontier(f, self._tracker.decisions) for f in offer.frontiers
        ]
        options = "Options instead of stopping (drawn on the view, or places seen earlier):\n" + "\n".join(
            f"- {line}" for line in listed
        )
        schema = verify_schema(numbers, self.config.reflection_max_chars) if self.config.structured_output else None
        settings = GenerationSettings(self.config.max_new_tokens, self.config.temperature, schema)
        message = Message("user", (text, ImagePart(observation.rgb, frame), options, ImagePart(annotated)))
        return ModelCall((message,), settings, VERIFY_TAG)


def _split(text: str, markers: Sequence[str]) -> list[str]:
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
