"""The graph strategy: its memory, the backtrack out of a dead end (oracle and scripted model), options, prompts."""

from __future__ import annotations

import json
import re

import pytest
from tests.unit.test_prompt import _check_golden
from tests.unit.wall_world import DEAD_END_BOUNDS, DEAD_END_WALLS, WallWorld, yaw_rotation

from plugnav.agent.controller import primitives
from plugnav.agent.graph import PICTURE, GraphAgent
from plugnav.agent.graph_memory import GraphMemory
from plugnav.agent.graph_offer import BACKTRACK, IN_VIEW
from plugnav.agent.graph_oracle import GraphOracleAgent
from plugnav.agent.proposals import WALK, propose
from plugnav.agent.waypoints import OVERLAY, observation_views
from plugnav.config import AgentConfig, GraphConfig, RunConfig, WaypointsConfig
from plugnav.core import AgentSpec, Completion, Decision, Episode, ImagePart, Observation, render_messages
from plugnav.eval.runner import run_episode
from plugnav.vlm.blind import RandomChooser

SPEC = AgentSpec(width=48, height=48)
# Start at the corridor's south end facing its dead end (-Z); the goal is in the room behind the west opening.
EPISODE = Episode(
    "dead-end",
    "walls",
    "Walk down the corridor, then go through the opening on your left into the room and stop there.",
    (0.0, 0.0, 0.5),
    yaw_rotation(0.0),
    (-3.0, 0.0, -1.5),
    success_distance=1.0,
)
DEEP_Z = -3.5  # past the opening, towards the dead end


def _world() -> WallWorld:
    return WallWorld(DEAD_END_WALLS, DEAD_END_BOUNDS, SPEC)


def _decisions(record) -> list[tuple[int, object]]:
    return [(k, d) for k, d in enumerate(record.decisions) if d.extras.get("decision")]


# --- the memory --------------------------------------------------------------------------------------


def test_places_within_the_merge_radius_are_one_node_and_a_reached_frontier_becomes_visited() -> None:
    memory = GraphMemory(merge_radius_m=0.5)
    start = memory.visit((0.0, 0.0, 0.0), 1)
    ahead = memory.see((0.0, 0.0, -1.5), 1)
    assert memory.see((0.2, 0.0, -1.4), 1) == ahead  # merged
    assert memory.see((0.1, 0.0, -0.1), 1) is None  # the current place itself
    side = memory.see((-1.5, 0.0, 0.0), 1)
    assert [n.id for n in memory.frontiers()] == [ahead, side]
    assert memory.visit((0.1, 0.0, -1.3), 2) == ahead
    assert [n.id for n in memory.frontiers()] == [side] and memory.here == ahead
    changes = memory.take_changes().to_json()
    assert changes["visited"] == [ahead] and [start, ahead] in changes["edges"]
    assert memory.take_changes().to_json() == {"nodes": [], "edges": [], "visited": [], "dropped": []}


def test_routes_pass_only_through_visited_places_and_a_dropped_frontier_is_gone() -> None:
    memory = GraphMemory(merge_radius_m=0.3)
    a = memory.visit((0.0, 0.0, 0.0), 1)
    far = memory.see((3.0, 0.0, 0.0), 1)
    b_seen = memory.see((0.0, 0.0, -1.0), 1)
    b = memory.visit((0.0, 0.0, -1.0), 2)
    assert b == b_seen
    c = memory.see((0.0, 0.0, -2.0), 2)
    route, length = memory.route(b, far)
    assert route == [a, far] and length == pytest.approx(1.0 + 3.0)
    assert memory.route(b, c) == ([c], pytest.approx(1.0))
    memory.edges[far].add(c), memory.edges[c].add(far)  # a way from one frontier to another is never walked
    memory.edges[a].discard(far), memory.edges[far].discard(a)
    assert memory.route(b, far) is None
    memory.drop(c)
    assert c not in memory.nodes and all(c not in e for e in memory.edges.values())
    memory.drop(a)  # a visited place is never dropped
    assert a in memory.nodes


# --- the oracle and the backtrack out of a dead end -----------------------------------------------


class IntoTheDeadEnd(GraphOracleAgent):
    """The graph oracle, but its first decisions are overruled (as a DAgger rollout would): walk straight on
    down the corridor until past the opening; from there on the oracle chooses."""

    def reset(self, episode: Episode, spec: AgentSpec, max_steps: int) -> None:
        super().reset(episode, spec, max_steps)
        self.overruled = True

    def _decide(self, observation: Observation) -> Decision:
        straight = [
            p
            for p in propose(observation_views(observation), self._spec, self.waypoints)
            if p.kind == WALK and abs(p.angle_rad) < 0.5
        ]
        if self.overruled and (observation.position[2] <= DEEP_Z or not straight):
            self.overruled = False
        if not self.overruled:
            return super()._decide(observation)
        offer = self.tracker.update(observation, self._spec)
        proposal = min((p for p in offer.proposals if p.kind == WALK), key=lambda p: abs(p.angle_rad))
        self.carried_out(observation, offer, proposal.number)
        action = self._walker.start(primitives(proposal, self._spec))
        return Decision(action, "overruled", extras={"decision": True, "kind": IN_VIEW, **offer.extras()})


def test_the_oracle_walks_back_to_the_opening_it_passed_in_a_dead_end() -> None:
    world = _world()
    record = run_episode(world, IntoTheDeadEnd(world, WaypointsConfig(), GraphConfig()), EPISODE, RunConfig(200))
    decisions = _decisions(record)
    backtracks = [(k, d) for k, d in decisions if d.extras["kind"] == BACKTRACK]
    assert backtracks, "the oracle never walked back"
    k, first = backtracks[0]
    assert record.positions[k][2] < -3.0  # decided deep in the dead end
    frontier = next(f for f in first.extras["frontiers"] if f["number"] == first.extras["choice"])
    assert frontier["seen"] < sum(1 for j, _ in decisions if j <= k)  # seen at an earlier decision
    assert first.extras["route"][-1] == frontier["node"] and first.extras["plan_steps"] > 10
    following = record.decisions[k + 1 : k + first.extras["plan_steps"]]
    assert following and all(not d.extras.get("decision") and not d.calls for d in following)
    assert record.end_reason == "stopped" and record.metrics["success"] == 1.0


def test_without_its_memory_the_waypoints_oracle_only_turns_in_that_dead_end() -> None:
    world = _world()
    no_frontiers = GraphConfig(max_frontiers=0)
    record = run_episode(world, IntoTheDeadEnd(world, WaypointsConfig(), no_frontiers), EPISODE, RunConfig(200))
    assert all(d.extras["kind"] != BACKTRACK for _, d in _decisions(record))
    assert all(d.extras["frontiers"] == [] for _, d in _decisions(record))


# --- the strategy with a model ------------------------------------------------------------------------


class DeadEndScript:
    """A scripted model: straight on while a walk ahead is offered, then the first place seen earlier, then stop."""

    def __init__(self) -> None:
        self.backtracked = False
        self.conversations: list = []

    def __call__(self, conversation) -> str:
        self.conversations.append(conversation)
        text = render_messages(conversation)
        if self.backtracked:
            return json.dumps({"choice": "stop", "reflection": "in the room"})
        ahead = re.search(r"^- (\d+): walk [\d.]+ m, (?:ahead|(?:[12]?\d) deg)", text, re.M)
        earlier = re.search(r"^- (\d+): go back to a place seen", text, re.M)
        if ahead is not None:
            return json.dumps({"choice": int(ahead.group(1)), "reflection": "down the corridor"})
        if earlier is not None:
            self.backtracked = True
            return json.dumps({"choice": int(earlier.group(1)), "reflection": "back to the opening"})
        return json.dumps({"choice": 0, "reflection": "turning"})


def _scripted_run(graph: GraphConfig | None = None, agent: AgentConfig | None = None):
    from plugnav.testing import ScriptedModel

    script = DeadEndScript()
    model = ScriptedModel(script)
    strategy = GraphAgent(agent or AgentConfig(look_around="never"), WaypointsConfig(), graph or GraphConfig())
    record = run_episode(_world(), strategy, EPISODE, RunConfig(max_steps=200), model=model)
    return record, model


def test_a_model_that_chooses_a_place_seen_earlier_is_walked_back_without_calls() -> None:
    record, model = _scripted_run()
    decisions = _decisions(record)
    kinds = [d.extras["kind"] for _, d in decisions]
    assert BACKTRACK in kinds and kinds[-1] == "stop"
    k, back = next((k, d) for k, d in decisions if d.extras["kind"] == BACKTRACK)
    nxt = next(j for j, _ in decisions if j > k)
    assert all(not d.calls for d in record.decisions[k + 1 : nxt])  # the walk back asks nothing
    assert nxt - k > 5
    node = back.extras["route"][-1]
    nodes = {}
    for _, d in decisions:
        for n in d.extras["graph_changes"]["nodes"]:
            nodes[n[0]] = (n[1], n[2])
    x, z = nodes[node]
    position = record.positions[nxt]
    assert ((position[0] - x) ** 2 + (position[2] - z) ** 2) ** 0.5 < GraphConfig().merge_radius_m
    assert node in decisions[-1][1].extras["graph_changes"]["visited"]
    sizes = [d.extras["graph_nodes"] for _, d in decisions]
    assert sizes == sorted(sizes) and sizes[-1] >= 4
    assert len(model.conversations) == len(decisions)


def test_each_call_sends_the_view_and_the_map_and_the_map_is_kept() -> None:
    _, model = _scripted_run()
    for conversation in model.conversations:
        images = [p for p in conversation[-1].content if isinstance(p, ImagePart)]
        assert len(images) == 2  # the annotated view, the map
    _, model = _scripted_run(GraphConfig(picture=False))
    assert all(sum(isinstance(p, ImagePart) for p in c[-1].content) == 1 for c in model.conversations)
    for picture in (True, False):
        agent = GraphAgent(AgentConfig(look_around="never"), WaypointsConfig(), GraphConfig(picture=picture))
        world = _world()
        agent.reset(EPISODE, SPEC, 10)
        program = agent.plan_step(world.reset(EPISODE))
        program.send(None)
        with pytest.raises(StopIteration) as done:
            program.send([Completion(json.dumps({"choice": "stop", "reflection": ""}), 0.0)])
        pictures = done.value.value.pictures
        assert OVERLAY in pictures and (PICTURE in pictures) is picture
        if picture:
            assert pictures[PICTURE].shape == (SPEC.height, SPEC.width, 3)


def test_no_frontier_is_offered_with_max_frontiers_zero() -> None:
    record, model = _scripted_run(GraphConfig(max_frontiers=0))
    assert not any(re.search(r"^- \d+: go back to a place seen", render_messages(c), re.M) for c in model.conversations)
    assert all(d.extras["kind"] != BACKTRACK for _, d in _decisions(record))


def test_the_blind_chooser_draws_among_every_offer_frontiers_included() -> None:
    strategy = GraphAgent(AgentConfig(look_around="never"), WaypointsConfig(), GraphConfig())
    seen_frontier_choice = False
    for seed in range(2):
        record = run_episode(_world(), strategy, EPISODE, RunConfig(max_steps=80), model=RandomChooser(seed, 0.0))
        for _, d in _decisions(record):
            offered = [p["number"] for p in d.extras["proposals"]] + [f["number"] for f in d.extras["frontiers"]]
            assert d.parse_error is None and d.extras["choice"] in offered
            seen_frontier_choice |= d.extras["kind"] == BACKTRACK
    assert seen_frontier_choice


def test_graph_prompts_match_golden() -> None:
    _, model = _scripted_run()
    texts = [render_messages(c) for c in model.conversations]
    _check_golden("prompt_graph_step1.txt", texts[0])
    with_places = next(t for t in texts if "go back to a place seen" in t)
    _check_golden("prompt_graph_frontiers.txt", with_places)
