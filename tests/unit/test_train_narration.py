"""Reflections from the expert's state, and the embedded splits the learning check trains and tests on."""

from __future__ import annotations

import dataclasses

from plugnav.core import Action
from plugnav.sim.house.episodes import HOUSES, make_episodes
from plugnav.sim.house.instructions import door_crossings
from plugnav.sim.house.layout import plan_from_scene_id
from plugnav.train.narration import narrate


def _multi_room_episode():
    for episode in make_episodes("val_unseen", 6):
        plan = plan_from_scene_id(episode.scene_id)
        crossings = door_crossings(plan, episode.reference_path)
        if len(crossings) >= 2:
            return episode, plan, crossings
    raise AssertionError("no episode crosses two doorways")


def test_at_the_start_the_reflection_names_the_start_room_and_the_next_doorway() -> None:
    episode, plan, crossings = _multi_room_episode()
    text = narrate(episode, episode.start_position, 9.0, Action.TURN_LEFT, max_chars=300)
    start_room = plan.rooms[crossings[0].src].description
    next_room = plan.rooms[crossings[0].dst].description
    assert f"start room, {start_room}" in text
    assert f"next is the doorway into {next_room}" in text
    assert "9.0 m to go" in text and "turn left" in text


def test_after_a_doorway_the_reflection_says_how_much_is_done_and_what_comes_next() -> None:
    episode, plan, crossings = _multi_room_episode()
    x, z = crossings[0].point
    nx, nz = crossings[0].normal
    inside = (x + 0.3 * nx, 0.0, z + 0.3 * nz)
    text = narrate(episode, inside, 5.0, Action.MOVE_FORWARD, max_chars=300)
    assert "passed 1 doorway" in text
    assert plan.rooms[crossings[0].dst].description in text
    assert f"next is the doorway into {plan.rooms[crossings[1].dst].description}" in text


def test_at_the_goal_the_reflection_names_the_landmark_and_stops() -> None:
    episode, plan, _ = _multi_room_episode()
    text = narrate(episode, episode.goal_position, 0.3, Action.STOP, max_chars=300)
    assert "route is done" in text and "stop" in text
    goal_room = plan.room_at(episode.goal_position[0], episode.goal_position[2])
    assert any(m.description in text for m in plan.landmarks if m.room == goal_room)


def test_outside_the_embedded_houses_the_reflection_counts_progress_and_respects_the_cap() -> None:
    episode = dataclasses.replace(make_episodes("val_unseen", 1)[0], scene_id="mp3d/x/x.glb", geodesic_distance=10.0)
    text = narrate(episode, episode.start_position, 2.5, Action.MOVE_FORWARD, max_chars=300)
    assert text.startswith("About 75% of the route is done, 2.5 m to go")
    assert len(narrate(episode, episode.start_position, 2.5, Action.MOVE_FORWARD, max_chars=12)) == 12


def test_training_houses_never_appear_in_the_unseen_split_and_no_val_seen_episode_is_a_training_one() -> None:
    assert not set(HOUSES["train"]) & set(HOUSES["val_unseen"])
    train = {(e.scene_id, e.start_position, e.goal_position) for e in make_episodes("train", 60)}
    val_seen = {(e.scene_id, e.start_position, e.goal_position) for e in make_episodes("val_seen", 30)}
    unseen_scenes = {e.scene_id for e in make_episodes("val_unseen", 22)}
    assert not train & val_seen
    assert not {scene for scene, _, _ in train} & unseen_scenes


def test_a_strategy_says_what_it_does_in_its_own_words_except_when_it_stops() -> None:
    episode, _, _ = _multi_room_episode()
    doing = "I take waypoint 2, 1.5 m away, 30 deg to my left"
    text = narrate(episode, episode.start_position, 9.0, Action.TURN_LEFT, max_chars=300, doing=doing)
    assert text.endswith(f"9.0 m to go, {doing}.") and "I turn left" not in text
    stop = narrate(episode, episode.goal_position, 0.2, Action.STOP, max_chars=300, doing=doing)
    assert "so I stop" in stop and "waypoint" not in stop


def test_the_waypoint_experts_words_name_the_number_the_distance_and_the_side() -> None:
    import math

    from plugnav.agent.proposals import TURN, WALK, Proposal
    from plugnav.train.experts import first_person

    assert first_person(Proposal(2, math.radians(30), 1.5, WALK)) == "I take waypoint 2, 1.5 m away, 30 deg to my left"
    assert first_person(Proposal(1, 0.0, 0.75, WALK)) == "I take waypoint 1, 0.8 m away, ahead"
    assert first_person(Proposal(5, -math.pi / 2, 0.0, TURN)) == "I choose 5 and turn 90 deg right to look that way"
    assert first_person(Proposal(0, math.pi, 0.0, TURN)) == "I choose 0 and turn around to look behind me"
