"""Expert trajectories on the embedded houses: the shortest-path oracle's actions, for VLN-CE's ground-truth files."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from plugnav.agent.baselines import OracleAgent
from plugnav.config import RunConfig
from plugnav.core import Action, AgentSpec, Episode
from plugnav.data.r2r import save_episodes
from plugnav.data.vocab import with_tokens
from plugnav.errors import PlugnavError
from plugnav.eval.runner import run_episode
from plugnav.sim.house.simulator import HouseSimulator

EXPERT_MAX_STEPS = 500  # VLN-CE's step limit: the oracle needs ~55 steps on the embedded houses


def expert_actions(
    episodes: Sequence[Episode],
    spec: AgentSpec | None = None,
    *,
    max_steps: int = EXPERT_MAX_STEPS,
) -> dict[str, list[int]]:
    """Per episode id, the oracle's actions as Habitat's integer ids (STOP=0 last), walked without rendering.

    Raises:
        PlugnavError: the oracle did not reach an episode's goal and stop (the episode would have no expert).
    """
    simulator = HouseSimulator(spec if spec is not None else AgentSpec(), render=False)
    agent = OracleAgent(simulator)
    out: dict[str, list[int]] = {}
    try:
        for episode in episodes:
            record = run_episode(simulator, agent, episode, RunConfig(max_steps=max_steps, save_frames="off"))
            if record.end_reason != "stopped":
                raise PlugnavError(f"episode {episode.episode_id}: the expert ended with {record.end_reason}")
            out[episode.episode_id] = [Action(a).habitat_id for a in record.actions]
    finally:
        simulator.close()
    return out


def write_embedded_split(episodes: Sequence[Episode], out: str | Path, *, gt_path: str | Path | None) -> None:
    """Write embedded episodes as a complete VLN-CE file: instruction tokens in the file's vocabulary, and a
    ground-truth file with the dense paths and the expert's actions."""
    actions = expert_actions(episodes) if gt_path is not None else None
    save_episodes(with_tokens(episodes), out, gt_path=gt_path, actions=actions)
