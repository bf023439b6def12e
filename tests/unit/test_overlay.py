"""Proposals drawn on the frame: where the circles land, and that they are drawn legibly at both sizes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plugnav.agent.overlay import ARROW_RGB, CIRCLE_FILL_RGB, anchor, circle_radius, draw_proposals
from plugnav.agent.proposals import TURN, WALK, Proposal, focal_px
from plugnav.core import AgentSpec

PROPOSALS = (
    Proposal(1, math.radians(30.0), 2.0, WALK),
    Proposal(2, 0.0, 2.0, WALK),
    Proposal(3, math.radians(-30.0), 1.5, WALK),
    Proposal(4, math.pi / 2, 0.0, TURN),
    Proposal(5, -math.pi / 2, 0.0, TURN),
    Proposal(0, math.pi, 0.0, TURN),
)


@pytest.mark.parametrize(("width", "height"), [(256, 256), (640, 480)])
def test_a_waypoint_ahead_lands_where_its_floor_point_projects(width: int, height: int) -> None:
    spec = AgentSpec(width=width, height=height)
    u, v = anchor(Proposal(1, 0.0, 2.0, WALK), spec, width, height)
    assert u == pytest.approx(width / 2)
    assert v == pytest.approx(height / 2 + focal_px(width, spec.hfov_deg) * spec.camera_height_m / 2.0)


def test_left_waypoints_are_drawn_left_and_turns_at_the_edges() -> None:
    spec = AgentSpec()
    left = anchor(PROPOSALS[0], spec, 256, 256)
    right = anchor(PROPOSALS[2], spec, 256, 256)
    assert left[0] < 128 < right[0]
    assert anchor(PROPOSALS[3], spec, 256, 256)[0] < 40 and anchor(PROPOSALS[4], spec, 256, 256)[0] > 216
    assert anchor(PROPOSALS[5], spec, 256, 256)[1] < 40  # turning around: top centre


@pytest.mark.parametrize(("width", "height"), [(256, 256), (640, 480)])
def test_every_circle_is_drawn_inside_the_frame_with_arrows(width: int, height: int) -> None:
    spec = AgentSpec(width=width, height=height)
    frame = np.full((height, width, 3), 90, np.uint8)
    drawn = draw_proposals(frame, PROPOSALS, spec)
    assert drawn.shape == frame.shape and (frame == 90).all()  # the input is not drawn on
    r = circle_radius(width, height)
    assert r >= 10
    for proposal in PROPOSALS:
        u, v = anchor(proposal, spec, width, height)
        assert r <= u <= width - r and r <= v <= height - r
        ring = drawn[round(v), round(u - 0.6 * r)]  # inside the circle, beside the number
        assert tuple(ring) == CIRCLE_FILL_RGB
    assert (drawn == ARROW_RGB).all(axis=2).sum() > 0


def test_directions_out_of_view_sit_at_their_edge_apart_from_the_quarter_turns() -> None:
    spec = AgentSpec()
    quarter = anchor(Proposal(4, math.pi / 2, 0.0, TURN), spec, 256, 256)
    beside = anchor(Proposal(1, math.radians(70.0), 2.0, WALK), spec, 256, 256)
    behind = anchor(Proposal(2, math.radians(170.0), 2.0, WALK), spec, 256, 256)
    right_behind = anchor(Proposal(3, math.radians(-170.0), 2.0, WALK), spec, 256, 256)
    r = circle_radius(256, 256)
    assert beside[0] == behind[0] == quarter[0] < 128 < right_behind[0]
    assert beside[1] > quarter[1] + 2 * r and behind[1] < quarter[1] - 2 * r
