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

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from plugnav.agent.choice import STOP, Choice
from plugnav.agent.choosing import NumberChooser
from plugnav.agent.controller import Plan, primitives
from plugnav.agent.options import AroundView
from plugnav.agent.overlay import draw_proposals
from plugnav.agent.prompt import FRAMES_MARKER, PROMPTS_DIR
from plugnav.agent.proposals import WALK, Proposal, View, propose
from plugnav.config import AgentConfig, Config, WaypointsConfig
from plugnav.core import Action, CallBudget, Decision, ImagePart, Message, ModelCall, Observation, Point, StepProgram
from plugnav.errors import ConfigError

PROMPT_FOLDER = PROMPTS_DIR / "waypoints"
OVERLAY = "overlay"  # the picture name of the annotated frame in the run folder (frames/<episode>/<step>_overlay.jpg)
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


class WaypointsAgent(NumberChooser):
    """``core.Agent``: the VLM chooses among numbered waypoints drawn on its view (``--strategy waypoints``)."""

    prompt_folder = PROMPT_FOLDER
    strategy = "waypoints"

    @classmethod
    def _from_sections(cls, config: Config) -> WaypointsAgent:
        return cls(config.agent, config.waypoints)

    @classmethod
    def call_budget(cls, config: Config) -> CallBudget:
        """``core.StatesCallBudget``: a decision (the look-around strip, the annotated frame, the plain frame with
        ``waypoints.plain_frame``, the re-asks) and, with ``agent.stop_votes`` > 1, a stop check (two frames)."""
        options = (config.waypoints.max_proposals + 3) * OPTION_BYTES  # walks, and turning around, left, right
        return cls._budget(config, 1 + int(config.waypoints.plain_frame), options)

    def __init__(self, config: AgentConfig, waypoints: WaypointsConfig) -> None:
        super().__init__(config, waypoints)
        self._plan = Plan()

    def _new_episode(self) -> None:
        self._plan.clear()

    def _follow_plan(self, observation: Observation) -> Decision | None:
        if self._plan.pending(observation.collided):
            return _planned(self._plan.next(), self._plan)
        return None

    def _decide(self, observation: Observation, frame: int, views: Sequence[AroundView]) -> StepProgram:
        proposals = propose(observation_views(observation), self._spec, self.waypoints)
        numbers = [p.number for p in proposals]
        annotated = draw_proposals(observation.rgb, proposals, self._spec)
        messages = self._messages(observation, frame, proposals, annotated, views)
        answer = yield from self._ask(
            messages, numbers, lambda: self._verify_call(observation, frame, annotated, proposals)
        )
        choice, extras = answer.choice, answer.extras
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
        return self._decided(frame, action, label, answer, views, {OVERLAY: annotated})

    def _context(self, step: int, offered: Sequence[Proposal] = ()) -> dict[str, Any]:
        return {
            **self._history_context(step),
            "options": [describe(p) for p in offered],
            "choices": [p.number for p in offered],
            "frames": FRAMES_MARKER,
        }

    def _messages(
        self,
        observation: Observation,
        frame: int,
        proposals: Sequence[Proposal],
        annotated: np.ndarray,
        views: Sequence[AroundView],
    ) -> tuple[Message, ...]:
        system, text = self._prompt(self._context(frame + 1, proposals))
        plain = [ImagePart(observation.rgb, frame)] if self.waypoints.plain_frame else []
        return (system, self._user_message(text, views, {FRAMES_MARKER: [ImagePart(annotated), *plain]}))

    def _verify_call(
        self, observation: Observation, frame: int, annotated: np.ndarray, proposals: Sequence[Proposal]
    ) -> ModelCall:
        numbers, listed = [p.number for p in proposals], [describe(p) for p in proposals]
        return self._stop_check(observation, frame, annotated, numbers, listed, "drawn on the view")
