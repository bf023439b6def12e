"""The waypoints strategy, its oracle and the options, driven by scripted models on the plane simulator."""

from __future__ import annotations

import json
import math

import pytest

from plugnav.agent.choice import STOP, choice_schema, parse_choice
from plugnav.agent.controller import Plan, primitives
from plugnav.agent.options import LookAround, look_around_turns, parse_verdict
from plugnav.agent.proposals import TURN, WALK, Proposal
from plugnav.agent.vlm_agent import VLMAgent
from plugnav.agent.waypoints import OVERLAY, WaypointsAgent
from plugnav.agent.waypoints_oracle import WaypointsOracleAgent
from plugnav.config import AgentConfig, Config, RunConfig, WaypointsConfig
from plugnav.core import Action, AgentContext, AgentSpec, Completion, Episode, Observation, render_messages
from plugnav.eval.components import agent_class
from plugnav.eval.runner import run_episode
from plugnav.scoring.calls import call_efficiency, is_decision
from plugnav.testing import PlaneSimulator, ScriptedModel

SPEC = AgentSpec(width=32, height=32)
# Start at the origin facing -Z (yaw 0); the goal 6 m ahead.
EPISODE = Episode("w1", "plane", "Walk straight ahead and stop.", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), (0, 0, -6.0))


def _reply(choice: object, reflection: str = "walking on") -> str:
    return json.dumps({"choice": choice, "reflection": reflection})


def _run(agent, replies, *, max_steps: int = 60, wall_x: float | None = None):
    model = ScriptedModel(replies)
    simulator = PlaneSimulator(SPEC, depth=True, wall_x=wall_x)
    record = run_episode(simulator, agent, EPISODE, RunConfig(max_steps=max_steps), model=model)
    return record, model


def _agent(**agent_fields) -> WaypointsAgent:
    return WaypointsAgent(
        AgentConfig(look_around=agent_fields.pop("look_around", "never"), **agent_fields), WaypointsConfig()
    )


# --- the local controller --------------------------------------------------------------------------


def test_a_walk_becomes_turns_then_forward_steps() -> None:
    plan = primitives(Proposal(1, math.radians(31.0), 1.9, WALK), SPEC)
    assert plan == (Action.TURN_LEFT,) * 2 + (Action.MOVE_FORWARD,) * 8
    right = primitives(Proposal(2, math.radians(-15.0), 0.5, WALK), SPEC)
    assert right == (Action.TURN_RIGHT, Action.MOVE_FORWARD, Action.MOVE_FORWARD)
    assert primitives(Proposal(0, math.pi, 0.0, TURN), SPEC) == (Action.TURN_LEFT,) * 12


def test_a_collision_cuts_the_plan_and_a_turn_does_not() -> None:
    plan = Plan()
    assert plan.start((Action.TURN_LEFT, Action.MOVE_FORWARD, Action.MOVE_FORWARD)) is Action.TURN_LEFT
    assert plan.pending(collided=True)  # the last primitive was a turn: a collision flag is not its doing
    assert plan.next() is Action.MOVE_FORWARD
    assert not plan.pending(collided=True)


# --- replies ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ('{"choice": 2, "reflection": "door"}', 2),
        ('{"choice": "2", "reflection": "door"}', 2),
        ("{'choice': 'stop', 'reflection': 'done'}", STOP),
        ('Sure! {"choice": "#3", "reflection": "the hall', 3),
        ('{"choice": 1, "reflection": "cut off', 1),
        ("2", 2),
        ("**stop**", STOP),
    ],
)
def test_choices_are_read_in_many_forms(text: str, expected: object) -> None:
    parsed = parse_choice(text, [1, 2, 3, 0])
    assert parsed.choice == expected and parsed.parse_error is None


@pytest.mark.parametrize("text", ['{"choice": 7}', "", "I will walk to the door", '{"action": "stop"}'])
def test_unoffered_or_missing_choices_are_errors(text: str) -> None:
    parsed = parse_choice(text, [1, 2, 0])
    assert parsed.choice is None and parsed.parse_error


def test_the_schema_enumerates_exactly_the_offered_numbers() -> None:
    schema = choice_schema([1, 2, 0], 100)
    assert schema["properties"]["choice"]["enum"] == [1, 2, 0, STOP]
    assert list(schema["properties"]) == ["choice", "reflection"]


@pytest.mark.parametrize(
    ("text", "reached", "alternative"),
    [
        ('{"reached": true, "alternative": "1", "reflection": "here"}', True, None),
        ('{"reached": false, "alternative": 1, "reflection": "not yet"}', False, 1),
        ('{"reached": "no", "alternative": "2", "reflection": ""}', False, 2),
        ("not json at all", True, None),
        ('{"reached": false, "alternative": 9}', True, None),  # no usable alternative: the stop stands
    ],
)
def test_verdicts(text: str, reached: bool, alternative: object) -> None:
    verdict = parse_verdict(text, lambda v: int(v) if str(v).isdigit() and int(v) in (0, 1, 2) else None)
    assert verdict.reached is reached
    if not reached:
        assert verdict.alternative == alternative


# --- the strategy ----------------------------------------------------------------------------------


def test_a_choice_plays_out_without_model_calls_and_history_is_per_decision() -> None:
    record, _model = _run(_agent(), [_reply(1, "first"), _reply(STOP, "done")])
    first = record.decisions[0]
    assert first.calls and first.extras["decision"] is True
    played = first.extras["plan_steps"]
    assert played >= 2
    for step in record.decisions[1:played]:
        assert not step.calls and step.extras["decision"] is False
    second = record.decisions[played]
    assert second.calls and second.action == "stop" and record.end_reason == "stopped"
    assert record.steps == played + 1
    prompt = second.calls[0].prompt
    assert prompt.count('"first"') == 2  # once in the history, once as the last conclusion
    assert sum(is_decision(d) for d in record.decisions) == 2
    assert call_efficiency([record])["model_calls"] == 2


def test_every_decision_sends_the_annotated_frame_and_schema_of_its_options() -> None:
    agent = _agent()
    _, model = _run(agent, [_reply(STOP)])
    (conversation,) = model.conversations
    text = render_messages(conversation)
    assert "0: turn around" in text and "1: walk" in text
    enum = model.settings[0].json_schema["properties"]["choice"]["enum"]
    assert enum[-1] == STOP and 0 in enum and 1 in enum


def test_the_overlay_picture_is_kept_for_the_run_folder() -> None:
    simulator = PlaneSimulator(SPEC, depth=True)
    agent = _agent()
    agent.reset(EPISODE, SPEC, 10)
    program = agent.plan_step(simulator.reset(EPISODE))
    program.send(None)
    with pytest.raises(StopIteration) as done:
        program.send([Completion(_reply(STOP), 0.0)])
    decision = done.value.value
    assert decision.pictures[OVERLAY].shape == (SPEC.height, SPEC.width, 3)
    assert decision.extras["overlay"] == OVERLAY


def test_a_collision_asks_the_model_again() -> None:
    # Facing -X: a wall at x < -0.3 stops the second forward step.
    episode = Episode(
        "w2",
        "plane",
        "Go.",
        (0.0, 0.0, 0.0),
        (0.0, math.sin(math.pi / 4), 0.0, math.cos(math.pi / 4)),
        (-6.0, 0.0, 0.0),
    )
    model = ScriptedModel([_reply(1), _reply(STOP)])
    agent = _agent()

    class Blocked(PlaneSimulator):
        def step(self, action):
            obs = super().step(action)
            if action is Action.MOVE_FORWARD and self.position[0] < -0.3:
                self.position = (-0.25, 0.0, self.position[2])
                return Observation(obs.rgb, self.position, obs.heading_rad, obs.depth, collided=True)
            return obs

    record = run_episode(Blocked(SPEC, depth=True), agent, episode, RunConfig(max_steps=60), model=model)
    collided = next(i for i, d in enumerate(record.decisions) if d.collided)
    assert record.decisions[collided + 1].calls  # the plan was cut: the next step decided afresh
    assert len(model.conversations) == 2


def test_a_vetoed_stop_is_replaced_by_the_alternative_and_recorded() -> None:
    verify_no = json.dumps({"reached": False, "alternative": 1, "reflection": "the end is further"})
    verify_yes = json.dumps({"reached": True, "alternative": 1, "reflection": "here"})
    record, _model = _run(_agent(stop_votes=2), [_reply(STOP), verify_no, _reply(STOP), verify_yes])
    first = record.decisions[0]
    assert [c.tag for c in first.calls] == ["decide", "verify_stop"]
    assert first.extras["vetoed_stop"] is True and first.action != "stop"
    last = record.decisions[-1]
    assert last.action == "stop" and [c.tag for c in last.calls] == ["decide", "verify_stop"]
    assert "vetoed_stop" not in last.extras


def test_stop_is_no_alternative_to_a_stop() -> None:
    veto_to_stop = json.dumps({"reached": False, "alternative": "stop", "reflection": "?"})
    record, _ = _run(_agent(stop_votes=2), [_reply(STOP), veto_to_stop])
    first = record.decisions[0]
    assert first.action == "stop" and "vetoed_stop" not in first.extras
    assert first.extras["verify_stop_unreadable"] and first.parse_error is None  # not a fallback decision


def test_look_around_turns_a_full_circle_before_the_first_decision() -> None:
    record, _model = _run(_agent(look_around="start"), [_reply(STOP)])
    turns = look_around_turns(SPEC)
    assert turns == 24
    assert [d.action for d in record.decisions[:turns]] == ["turn_left"] * turns
    assert all(not d.calls and d.extras["look_around"] for d in record.decisions[:turns])
    decision = record.decisions[turns]
    assert decision.extras["look_around_views"] == [
        "ahead",
        "60 deg left",
        "120 deg left",
        "behind",
        "120 deg right",
        "60 deg right",
    ]
    prompt = decision.calls[0].prompt
    assert "View 60 deg left:\n<image frame 4>" in prompt
    assert record.headings[0] == pytest.approx(record.headings[turns])


def test_look_around_every_decision_turns_before_each_decision() -> None:
    record, _ = _run(_agent(look_around="every_decision"), [_reply(0)], max_steps=80)
    looks = sum(bool(d.extras.get("look_around")) for d in record.decisions)
    assert looks >= 2 * 24


def test_a_panorama_makes_look_around_free() -> None:
    class Panoramic(PlaneSimulator):
        def _observe(self, collided: bool = False) -> Observation:
            from dataclasses import replace

            from plugnav.core import PanoramaView, panorama_yaw_offsets

            obs = super()._observe(collided)
            views = tuple(PanoramaView(o, obs.rgb, obs.depth) for o in panorama_yaw_offsets(4))
            return replace(obs, panorama=views)

    model = ScriptedModel([_reply(STOP)])
    record = run_episode(
        Panoramic(SPEC, depth=True),
        _agent(look_around="start", look_around_views=4),
        EPISODE,
        RunConfig(max_steps=30),
        model=model,
    )
    assert record.steps == 1
    assert record.decisions[0].extras["look_around_views"] == ["ahead", "90 deg left", "behind", "90 deg right"]


def test_the_seed_options_default_off_and_work_when_on() -> None:
    seed = VLMAgent(AgentConfig(), visual_input="images")
    assert seed._look.mode == "never"
    agent = VLMAgent(AgentConfig(stop_votes=2), visual_input="images")
    stop = json.dumps({"action": "stop", "reflection": "here"})
    veto = json.dumps({"reached": False, "alternative": "move_forward", "reflection": "not yet"})
    record, _model = _run(agent, [stop, veto, stop, json.dumps({"reached": True, "alternative": "turn_left"})])
    assert record.decisions[0].action == "move_forward" and record.decisions[0].extras["vetoed_stop"] is True
    assert record.decisions[1].action == "stop"
    looked, _ = _run(VLMAgent(AgentConfig(look_around="start"), visual_input="images"), [stop])
    assert looked.steps == 25 and "View behind:" in looked.decisions[-1].calls[0].prompt


def test_strategy_defaults_differ_for_look_around() -> None:
    assert WaypointsAgent(AgentConfig(), WaypointsConfig()).look_mode == "start"
    assert LookAround("never", 6, SPEC).turn(PlaneSimulator(SPEC).reset(EPISODE), 0) is None


def test_the_tables_name_the_strategy_and_the_oracle() -> None:
    config = Config(agent=AgentConfig(strategy="waypoints"))
    assert agent_class(config) is WaypointsAgent
    assert agent_class(Config(agent=AgentConfig(kind="waypoints-oracle"))) is WaypointsOracleAgent
    assert WaypointsAgent.from_config(config, AgentContext(model=ScriptedModel(["x"]))).look_mode == "start"


# --- the oracle chooser ----------------------------------------------------------------------------


def test_the_oracle_walks_waypoints_to_the_goal_and_stops_near_it() -> None:
    simulator = PlaneSimulator(SPEC, depth=True)
    agent = WaypointsOracleAgent(simulator, WaypointsConfig())
    record = run_episode(simulator, agent, EPISODE, RunConfig(max_steps=100))
    assert record.end_reason == "stopped"
    assert record.metrics["distance_to_goal"] <= WaypointsConfig().goal_stop_m
    decisions = sum(is_decision(d) for d in record.decisions)
    assert decisions <= record.steps / 4
    assert all(not d.calls for d in record.decisions)


def test_the_oracle_turns_around_for_a_goal_behind_it() -> None:
    simulator = PlaneSimulator(SPEC, depth=True)
    agent = WaypointsOracleAgent(simulator, WaypointsConfig())
    behind = Episode("w3", "plane", "Turn around.", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 5.0))
    record = run_episode(simulator, agent, behind, RunConfig(max_steps=100))
    assert record.decisions[0].extras["choice"] == 0
    assert record.metrics["distance_to_goal"] <= WaypointsConfig().goal_stop_m


def test_only_a_turn_carried_out_counts_as_a_side_seen() -> None:
    from plugnav.agent.proposals import SIDE_TURN_RAD, TURN_AROUND_RAD, propose
    from plugnav.agent.waypoints import observation_views

    simulator = PlaneSimulator(SPEC, depth=True)
    oracle = WaypointsOracleAgent(simulator, WaypointsConfig())
    behind = Episode("w4", "plane", "Turn around.", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 5.0))
    observation = simulator.reset(behind)
    oracle.reset(behind, SPEC, 100)
    proposals = propose(observation_views(observation), SPEC, WaypointsConfig())
    asked = [oracle.choose(observation, proposals).proposal for _ in range(4)]  # asked, never carried out
    assert [p.angle_rad for p in asked if p is not None] == [TURN_AROUND_RAD] * 4
    for wanted in (TURN_AROUND_RAD, SIDE_TURN_RAD, TURN_AROUND_RAD):
        chosen = oracle.choose(observation, proposals)
        assert chosen.proposal is not None and chosen.proposal.angle_rad == pytest.approx(wanted)
        oracle.carried_out(observation, chosen.proposal)
    assert oracle.choose(observation, proposals).proposal is None  # all four sides seen: it gives up
