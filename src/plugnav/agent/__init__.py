"""Agents: the VLM agent (history, prompt, parsing) and the baselines, built by ``make_agent``."""

from __future__ import annotations

from plugnav.agent.baselines import ForwardAgent, OracleAgent, RandomAgent, ZeroAgent
from plugnav.agent.factory import make_agent
from plugnav.agent.history import HistoryBuffer, HistoryEntry
from plugnav.agent.parsing import REPLY_SCHEMA, parse_reply, reply_schema
from plugnav.agent.prompt import PromptBuilder, PromptState, describe_messages, resolve_visual_input
from plugnav.agent.vlm_agent import ModelRequest, VLMAgent, decide_batch

__all__ = [
    "REPLY_SCHEMA",
    "ForwardAgent",
    "HistoryBuffer",
    "HistoryEntry",
    "ModelRequest",
    "OracleAgent",
    "PromptBuilder",
    "PromptState",
    "RandomAgent",
    "VLMAgent",
    "ZeroAgent",
    "decide_batch",
    "describe_messages",
    "make_agent",
    "parse_reply",
    "reply_schema",
    "resolve_visual_input",
]
