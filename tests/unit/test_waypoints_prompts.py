"""Golden prompts of the waypoints strategy and the options (decision, history, look-around, stop check)."""

from __future__ import annotations

import json

from tests.unit.test_prompt import _check_golden

from plugnav.agent.vlm_agent import VLMAgent
from plugnav.agent.waypoints import WaypointsAgent
from plugnav.config import AgentConfig, RunConfig, WaypointsConfig
from plugnav.core import AgentSpec, Episode, render_messages
from plugnav.eval.runner import run_episode
from plugnav.testing import PlaneSimulator, ScriptedModel

SPEC = AgentSpec(width=32, height=32, hfov_deg=90.0)
EPISODE = Episode(
    "g1",
    "plane",
    "Walk down the hallway past the red chair and stop in front of the kitchen table.",
    (0.0, 0.0, 0.0),
    (0.0, 0.0, 0.0, 1.0),
    (0.0, 0.0, -8.0),
)


def _conversations(agent, replies, max_steps=50):
    model = ScriptedModel(replies)
    run_episode(PlaneSimulator(SPEC, depth=True), agent, EPISODE, RunConfig(max_steps=max_steps), model=model)
    return model.conversations


def test_waypoints_prompts_match_golden() -> None:
    replies = [
        json.dumps({"choice": 1, "reflection": "A hallway ahead; nothing done yet; I walk down it."}),
        json.dumps({"choice": "stop", "reflection": "The table is in front of me."}),
        json.dumps({"reached": False, "alternative": 1, "reflection": "No table in view yet."}),
        "not json",
        json.dumps({"choice": "stop", "reflection": "done"}),
    ]
    agent = WaypointsAgent(AgentConfig(look_around="never", stop_votes=2), WaypointsConfig())
    conversations = _conversations(agent, replies)
    _check_golden("prompt_waypoints_step1.txt", render_messages(conversations[0]))
    _check_golden("prompt_waypoints_history.txt", render_messages(conversations[1]))
    _check_golden("prompt_waypoints_verify_stop.txt", render_messages(conversations[2]))
    _check_golden("prompt_waypoints_retry.txt", render_messages(conversations[4]))


def test_look_around_prompts_match_golden() -> None:
    stop = json.dumps({"choice": "stop", "reflection": "done"})
    waypoints = WaypointsAgent(AgentConfig(look_around="start"), WaypointsConfig())
    _check_golden("prompt_waypoints_look_around.txt", render_messages(_conversations(waypoints, [stop])[0]))
    seed = VLMAgent(AgentConfig(look_around="start", stop_votes=2), visual_input="images")
    seed_stop = json.dumps({"action": "stop", "reflection": "done"})
    conversations = _conversations(seed, [seed_stop, json.dumps({"reached": True, "alternative": "turn_left"})])
    _check_golden("prompt_seed_look_around.txt", render_messages(conversations[0]))
    _check_golden("prompt_seed_verify_stop.txt", render_messages(conversations[1]))
