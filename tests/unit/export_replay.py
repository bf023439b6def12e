"""The check that an export is the agent's own conversation: its rows, replayed as a scripted model's replies in
an evaluation, give the same prompts, tags, steps and replies, call by call."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from plugnav.config import Config
from plugnav.core import render_messages
from plugnav.eval.evaluation import DEFAULT_COMPONENTS, Components, evaluate
from plugnav.eval.run_folder import read_records
from plugnav.scoring.records import EpisodeRecord
from plugnav.testing import PlaneSimulator, ScriptedModel
from plugnav.train.export import shard_paths
from plugnav.train.rows import row_conversation


def plane(config: Config) -> PlaneSimulator:
    return PlaneSimulator(config.spec, depth=config.sim.depth)


def export_rows(out: Path) -> list[dict[str, Any]]:
    import datasets

    table = datasets.Dataset.from_parquet([str(p) for p in shard_paths(out)], keep_in_memory=True)
    return [table[i] for i in range(len(table))]


def assert_replays(rows: list[dict[str, Any]], config: Config, run_dir: Path) -> list[EpisodeRecord]:
    """Evaluate ``config`` with the rows' replies as the model's; every call must match its row. The records."""
    replies = [row["messages"][-1]["content"][0]["text"] for row in rows]
    components = Components(simulator=plane, model=lambda c: ScriptedModel(replies), agent=DEFAULT_COMPONENTS.agent)
    evaluate(config, run_dir, components=components, progress=False)
    records = sorted(read_records(run_dir), key=lambda r: r.index)
    traces = [(k, call) for r in records for k, d in enumerate(r.decisions, 1) for call in d.calls]
    assert len(traces) == len(rows) > 4
    for row, (step, trace) in zip(rows, traces, strict=True):
        messages, reply = row_conversation(row)
        assert render_messages(messages) == trace.prompt == row["prompt"]
        assert (row["step"], row["tag"], reply) == (step, trace.tag, trace.reply)
    return records
