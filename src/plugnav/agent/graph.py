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
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import jinja2
import numpy as np

from plugnav.agent.choice import STOP, Choice, choice_schema, parse_choice
from plugnav.agent.controller import Plan, primitives
from plugnav.agent.graph_memory import GraphMemory
from plugnav.agent.graph_picture import draw_graph, egocentric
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
from plugnav.agent.proposals import WALK, Proposal, propose
from plugnav.agent.retry import ask_until_usable
from plugnav.agent.waypoints import (
    DEFAULT_LOOK_AROUND,
    OVERLAY,
    PROGRESS_M,
    OracleChoice,
    WaypointsEntry,
    WaypointsOracleAgent,
    _alternative,
    _templates,
    describe,
    observation_views,
    waypoint_position,
)
from plugnav.config import AgentConfig, Config, GraphConfig, WaypointsConfig
from plugnav.core import (
    Action,
    AgentContext,
    AgentSpec,
    ContentPart,
    Decision,
    Episode,
    GenerationSettings,
    ImagePart,
    Message,
    ModelCall,
    Observation,
    Point,
    Simulator,
    StepProgram,
)
from plugnav.errors import ConfigError

PROMPT_FOLDER = PROMPTS_DIR / "graph"
PICTURE = "graph"  # the picture name of the map in the run folder (frames/<episode>/<step>_graph.jpg)
MAP_MARKER = "\x1eplugnav-graph\x1e"  # what ``{{ map }}`` renders to: the graph picture goes there
IN_VIEW = "in_view"
BACKTRACK = "backtrack"


@dataclass(frozen=True)
class Frontier:
    """A frontier node offered at a decision: a place seen earlier, not reached, out of the current view."""

    number: int  # the choice that names it
    node: int  # its id in the memory
    point: Point  # world position (odometry), y the agent's
    route: tuple[int, ...]  # nodes to walk through, the frontier last
    path_m: float  # length of that walk along known edges
    straight_m: float  # straight-line distance from here
    angle_rad: float  # bearing from the heading, left adds
    seen: int  # the decision at which it was first seen

    def to_json(self) -> dict[str, Any]:
        return {
            "number": self.number,
            "node": self.node,
            "path_m": round(self.path_m, 3),
            "angle_deg": round(math.degrees(self.angle_rad), 1),
            "seen": self.seen,
        }


def describe_frontier(frontier: Frontier, decision: int) -> str:
    """The option as the prompt lists it: ``6: go back to a place seen 3 decisions ago, 4.2 m along ...``."""
    degrees = round(math.degrees(frontier.angle_rad))
    if abs(degrees) <= 10:
        side = "ahead"
    elif abs(degrees) >= 170:
        side = "behind you"
    else:
        side = f"{abs(degrees)} deg to your {'left' if degrees > 0 else 'right'}"
    ago = decision - frontier.seen
    when = "at this decision" if ago == 0 else f"{ago} decision{'s' if ago != 1 else ''} ago"
    return (
        f"{frontier.number}: go back to a place seen {when}, {frontier.path_m:.1f} m along the way you know "
        f"({frontier.straight_m:.1f} m straight, {side})"
    )


@dataclass(frozen=True)
class Offer:
    """What one decision offers: the proposals in view, the frontiers out of view, and the map's size."""

    proposals: tuple[Proposal, ...]
    frontiers: tuple[Frontier, ...]
    in_view: dict[int, int]  # proposal number -> the node its waypoint is
    nodes: int
    edges: int
    open_frontiers: int  # frontier nodes in the memory, offered or not
    changes: dict[str, Any]  # what this decision added to the memory (graph_memory.Changes as JSON)

    @property
    def numbers(self) -> list[int]:
        return [p.number for p in self.proposals] + [f.number for f in self.frontiers]

    def frontier(self, number: Choice | None) -> Frontier | None:
        return next((f for f in self.frontiers if f.number == number), None)

    def extras(self) -> dict[str, Any]:
        return {
            "proposals": [p.to_json() for p in self.proposals],
            "frontiers": [f.to_json() for f in self.frontiers],
            "graph_nodes": self.nodes,
            "graph_edges": self.edges,
            "graph_frontiers": self.open_frontiers,
            "graph_changes": self.changes,
        }


class GraphTracker:
    """The memory and the offers made from it: one per agent, oracle or expert, updated at every decision.

    Its state depends only on the observations at decisions and on which node each decision walked to, so an
    expert that sees the same decisions builds the same map as the agent.
    """

    def __init__(self, graph: GraphConfig, waypoints: WaypointsConfig) -> None:
        self.graph = graph
        self.waypoints = waypoints
        self.memory = GraphMemory(graph.merge_radius_m)
        self.decisions = 0
        self._target: int | None = None  # the frontier the last decision walked to

    def reset(self) -> None:
        self.memory.reset()
        self.decisions = 0
        self._target = None

    def update(self, observation: Observation, spec: AgentSpec) -> Offer:
        """Add this decision's place and proposals to the memory; the offer made here."""
        proposals = propose(observation_views(observation), spec, self.waypoints)
        self.decisions += 1
        memory = self.memory
        if observation.collided and self._target is not None:
            memory.drop(self._target)  # the way to it was not free after all
        self._target = None
        position, heading = observation.position, observation.heading_rad
        here = memory.visit(position, self.decisions)
        in_view: dict[int, int] = {}
        for proposal in proposals:
            if proposal.kind == WALK:
                node = memory.see(waypoint_position(position, heading, proposal), self.decisions)
                if node is not None:
                    in_view[proposal.number] = node
        first = max(p.number for p in proposals) + 1
        candidates = []
        for node in memory.frontiers():
            if node.id in in_view.values():
                continue
            found = memory.route(here, node.id)
            if found is not None:
                candidates.append((found[1], node.id, found[0]))
        candidates.sort()
        frontiers = []
        for k, (path_m, node_id, route) in enumerate(candidates[: self.graph.max_frontiers]):
            node = memory.nodes[node_id]
            forward, left = egocentric(position, heading, node.x, node.z)
            frontiers.append(
                Frontier(
                    number=first + k,
                    node=node_id,
                    point=(node.x, position[1], node.z),
                    route=tuple(route),
                    path_m=path_m,
                    straight_m=math.hypot(forward, left),
                    angle_rad=math.atan2(left, forward),
                    seen=node.seen,
                )
            )
        return Offer(
            proposals,
            tuple(frontiers),
            in_view,
            len(memory.nodes),
            memory.edge_count,
            len(memory.frontiers()),
            memory.take_changes().to_json(),
        )

    def walking_to(self, frontier: Frontier | None) -> None:
        """The decision just made walks to ``frontier`` (None: a move in view, a turn or a stop)."""
        self._target = None if frontier is None else frontier.node

    def legs(self, frontier: Frontier) -> list[Point]:
        """The places to walk through to ``frontier``, in order."""
        y = frontier.point[1]
        return [(self.memory.nodes[n].x, y, self.memory.nodes[n].z) for n in frontier.route]


class Walker:
    """Carries out a choice over the following steps: one proposal's primitives, or legs along known edges.

    Each leg's primitives are computed from the pose reached when it begins (turn to face the place, then walk),
    so errors of earlier legs do not add up. A forward step that collides ends the walk.
    """

    def __init__(self) -> None:
        self._plan = Plan()
        self._legs: deque[Point] = deque()
        self._spec = AgentSpec()

    def reset(self, spec: AgentSpec) -> None:
        self._spec = spec
        self.clear()

    def clear(self) -> None:
        self._plan.clear()
        self._legs.clear()

    def start(self, actions: tuple[Action, ...]) -> Action:
        self._legs.clear()
        return self._plan.start(actions)

    def start_legs(self, legs: Sequence[Point], observation: Observation) -> Action | None:
        """Walk through ``legs``; the first primitive, or None when every place is already here."""
        self._plan.clear()
        self._legs = deque(legs)
        return self.next(observation)

    def next(self, observation: Observation) -> Action | None:
        """The next primitive, or None when the walk is over (done, or cut by a collision)."""
        if self._plan.pending(observation.collided):
            return self._plan.next()
        if observation.collided:
            self._legs.clear()
            return None
        while self._legs:
            x, _, z = self._legs.popleft()
            forward, left = egocentric(observation.position, observation.heading_rad, x, z)
            distance = math.hypot(forward, left)
            if distance < self._spec.forward_step_m / 2:
                continue
            leg = Proposal(-1, math.atan2(left, forward), distance, WALK)
            return self._plan.start(primitives(leg, self._spec))
        return None

    @property
    def left(self) -> int:
        return self._plan.left + len(self._legs)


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


@dataclass(frozen=True)
class GraphChoice:
    """The graph oracle's answer at one decision: a proposal in view, a frontier, or stop."""

    inner: OracleChoice  # the waypoints oracle's answer among the proposals in view
    frontier: Frontier | None  # the frontier walked back to instead, if any
    reason: str

    @property
    def choice(self) -> Choice:
        return self.frontier.number if self.frontier is not None else self.inner.choice

    @property
    def proposal(self) -> Proposal | None:
        return None if self.frontier is not None else self.inner.proposal

    def reached(self, goal_stop_m: float) -> bool:
        return self.frontier is None and self.inner.reached(goal_stop_m)


class GraphOracleAgent:
    """The graph's choices with a privileged chooser (upper bound): the waypoints oracle, plus backtracking.

    In view it answers as the waypoints oracle. Where that finds no waypoint at least ``PROGRESS_M`` closer to the
    goal and would turn, it walks back to the offered frontier that is at least that much closer than here; where
    it would stop short of the goal (turning did not help), to any offered frontier. Among those, the one with the
    least walk plus remaining geodesic distance.
    """

    requires = frozenset({"depth"})

    @classmethod
    def from_config(cls, config: Config, context: AgentContext) -> GraphOracleAgent:
        if context.simulator is None:
            raise ConfigError("agent.kind = graph-oracle needs the simulator (it reads geodesic distances)")
        return cls(context.simulator, config.waypoints, config.graph)

    def __init__(self, simulator: Simulator, waypoints: WaypointsConfig, graph: GraphConfig) -> None:
        self.simulator = simulator
        self.waypoints = waypoints
        self.inner = WaypointsOracleAgent(simulator, waypoints)
        self.tracker = GraphTracker(graph, waypoints)
        self._walker = Walker()
        self._spec = AgentSpec()
        self._goal: Point = (0.0, 0.0, 0.0)

    def reset(self, episode: Episode, spec: AgentSpec, max_steps: int) -> None:
        self._spec = spec
        self._goal = episode.goal_position
        self.inner.reset(episode, spec, max_steps)
        self.tracker.reset()
        self._walker.reset(spec)

    def plan_step(self, observation: Observation) -> StepProgram:
        planned = self._walker.next(observation)
        if planned is not None:
            return _planned(planned, self._walker)
        return self._decide(observation)
        yield []  # unreachable; makes this method a generator

    def _decide(self, observation: Observation) -> Decision:
        offer = self.tracker.update(observation, self._spec)
        pictures = {OVERLAY: draw_proposals(observation.rgb, offer.proposals, self._spec)}
        chosen = self.choose(observation, offer)
        self.carried_out(observation, offer, chosen.choice)
        if chosen.frontier is not None:
            first = self._walker.start_legs(self.tracker.legs(chosen.frontier), observation)
            extras = _chosen_extras(chosen.choice, BACKTRACK, offer, self._walker.left + 1)
            extras["route"] = list(chosen.frontier.route)
            # No leg only when the frontier is within half a step of here (a merge radius that small): turn instead.
            return Decision(first or Action.TURN_LEFT, chosen.reason, extras=extras, pictures=pictures)
        if chosen.proposal is None:
            return Decision(Action.STOP, chosen.reason, extras=_chosen_extras(STOP, STOP, offer, 0), pictures=pictures)
        plan = primitives(chosen.proposal, self._spec)
        action = self._walker.start(plan)
        extras = _chosen_extras(chosen.choice, IN_VIEW, offer, len(plan))
        return Decision(action, chosen.reason, extras=extras, pictures=pictures)

    def choose(self, observation: Observation, offer: Offer) -> GraphChoice:
        """The oracle's answer to ``offer`` at ``observation``; tell it what was taken (``carried_out``)."""
        inner = self.inner.choose(observation, offer.proposals)
        here = inner.distance_m
        moves_closer = inner.proposal is not None and inner.proposal.kind == WALK
        if moves_closer or not math.isfinite(here) or inner.reached(self.waypoints.goal_stop_m):
            return GraphChoice(inner, None, inner.reason)
        # Stuck (the waypoints oracle would stop short): any frontier is a way on; else only one that gets closer.
        stuck = inner.proposal is None
        best: tuple[float, Frontier, float] | None = None
        for frontier in offer.frontiers:
            remaining = self.simulator.geodesic_distance(frontier.point, self._goal)
            if not math.isfinite(remaining) or (remaining > here - PROGRESS_M and not stuck):
                continue
            total = frontier.path_m + remaining
            if best is None or total < best[0]:
                best = (total, frontier, remaining)
        if best is None:
            return GraphChoice(inner, None, inner.reason)
        _, frontier, remaining = best
        why = f"frontier {frontier.number} is {remaining:.2f} m from the goal ({here:.2f} m here)"
        why += f", {frontier.path_m:.1f} m back" + ("; no way in view gets closer" if stuck else "")
        return GraphChoice(inner, frontier, why)

    def carried_out(self, observation: Observation, offer: Offer, choice: Choice | None) -> None:
        """``choice`` was taken at ``observation`` (the oracle's, or under DAgger another)."""
        frontier = offer.frontier(choice)
        self.tracker.walking_to(frontier)
        proposal = next((p for p in offer.proposals if p.number == choice), None)
        if proposal is not None:
            self.inner.carried_out(observation, proposal)
