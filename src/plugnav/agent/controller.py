"""The local controller: a chosen proposal becomes primitive actions, played out one per step without a model call.

Turns come first (to face the waypoint; ``angle / turn_deg`` rounded, left for positive angles), then forward
steps (``distance / forward_step_m`` rounded, at least one for a walk). Every primitive is a step of its own
against the step budget, as VLN-CE counts them. A forward step that collides cuts the rest of the plan, so the
next step decides afresh.
"""

from __future__ import annotations

import math
from collections import deque

from plugnav.agent.proposals import WALK, Proposal
from plugnav.core import Action, AgentSpec


def primitives(proposal: Proposal, spec: AgentSpec) -> tuple[Action, ...]:
    """The turns and forward steps that carry out ``proposal``; turning around turns left."""
    turns = round(math.degrees(abs(proposal.angle_rad)) / spec.turn_deg)
    turn = Action.TURN_LEFT if proposal.angle_rad >= 0 else Action.TURN_RIGHT
    steps = max(1, round(proposal.distance_m / spec.forward_step_m)) if proposal.kind == WALK else 0
    plan = (turn,) * turns + (Action.MOVE_FORWARD,) * steps
    return plan or (turn,)  # a turn smaller than half a turn step still turns once


class Plan:
    """The primitives left of the current choice."""

    def __init__(self) -> None:
        self._actions: deque[Action] = deque()
        self._last: Action | None = None

    def start(self, actions: tuple[Action, ...]) -> Action:
        """Begin a new plan; returns its first primitive."""
        self._actions = deque(actions)
        return self.next()

    def next(self) -> Action:
        self._last = self._actions.popleft()
        return self._last

    def pending(self, collided: bool) -> bool:
        """Whether primitives are left; a collision of the last forward step cuts them."""
        if collided and self._last is Action.MOVE_FORWARD:
            self._actions.clear()
        return bool(self._actions)

    @property
    def left(self) -> int:
        return len(self._actions)

    def clear(self) -> None:
        self._actions.clear()
        self._last = None
