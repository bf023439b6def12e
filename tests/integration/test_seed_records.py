"""The seed agent's records are pinned: the same episodes, actions, replies and poses as before the step protocol.

The golden files were written by plugnav before the agents became step programs (commit bdaecc2), from
``plugnav eval`` on the first 6 ``embedded:val_unseen`` episodes of that version, with the tiny checkpoint of
seed 2; the unstructured one runs without a reply schema, so every step goes through re-asks and the fallback.
Those episodes are kept in ``tests/data/seed_golden_episodes.json.gz`` (with its ``_gt`` file), so a change to
the embedded episode generator does not move the pin. Timing fields are left out; everything else a record
holds about the agent must match. The CLI runs in this process with torch's thread count set for the test, so a
setting another test left cannot move a float.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from tests.cli_runner import run_cli

from plugnav.eval.run_folder import read_records

pytestmark = [pytest.mark.hf, pytest.mark.miniworld, pytest.mark.slow]

DATA = Path(__file__).resolve().parents[1] / "data"
EPISODES = str(DATA / "seed_golden_episodes.json.gz")
RUNS = {
    "seed_records_golden.json": (EPISODES, 20, []),
    "seed_records_golden_unstructured.json": (EPISODES, 8, ["--limit", "2", "--set", "agent.structured_output=false"]),
}


def _view(record: Any) -> dict[str, Any]:
    return {
        "episode_id": record.episode_id,
        "end_reason": record.end_reason,
        "steps": record.steps,
        "positions": [list(p) for p in record.positions],
        "headings": list(record.headings),
        "distances": list(record.distances),
        "decisions": [
            {
                "action": d.action,
                "reflection": d.reflection,
                "collided": d.collided,
                "reply": d.raw_text,
                "parse_error": d.parse_error,
                "retries": d.retries,
                "prompt_tokens": d.prompt_tokens,
                "completion_tokens": d.completion_tokens,
            }
            for d in record.decisions
        ],
        "metrics": dict(record.metrics),
    }


@pytest.fixture
def torch_threads() -> Iterator[None]:
    """torch's intra-op threads as a fresh process of this worker would have them, and back after."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS") or len(os.sched_getaffinity(0))))
    try:
        yield
    finally:
        torch.set_num_threads(before)


@pytest.mark.parametrize("golden_name", list(RUNS))
def test_seed_records_are_unchanged(golden_name: str, tiny_seed2: Path, tmp_path: Path, torch_threads: None) -> None:
    golden = json.loads((DATA / golden_name).read_text(encoding="utf-8"))
    weights = hashlib.sha256((tiny_seed2 / "model.safetensors").read_bytes()).hexdigest()
    assert weights == golden["weights_sha256"], (
        "the tiny checkpoint of seed 2 is not the one the golden records were made with (did torch's random "
        "initialisation change?); the comparison below would not mean anything"
    )
    episodes, max_steps, extra = RUNS[golden_name]
    run_cli(
        "eval", "--episodes", episodes, "--agent", "vlm", "--vlm", "hf", "--model", str(tiny_seed2),
        "--max-steps", str(max_steps), "--save-frames", "off",
        "--set", "agent.max_new_tokens=64", "--set", "agent.reflection_max_chars=120", *extra, "--out", str(tmp_path),
    )  # fmt: skip
    records = sorted(read_records(tmp_path), key=lambda r: r.index)
    assert [r.error for r in records if r.error] == []
    views = [_view(r) for r in records]
    assert len(views) == len(golden["episodes"])
    for got, want in zip(views, golden["episodes"], strict=True):
        assert got == want, f"episode {want['episode_id']} differs from the golden record"
    first_trace = records[0].decisions[0].calls[0]
    assert first_trace.tag == "decide" and "<video frames 0>" in first_trace.prompt
    if "unstructured" in golden_name:
        assert any(c.tag == "retry" for r in records for d in r.decisions for c in d.calls)
