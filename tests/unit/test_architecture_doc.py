"""The strategy in docs/architecture.md runs as written, in under 40 lines, through the real runner."""

from __future__ import annotations

import json
import re
from pathlib import Path

from tests.unit.runner_doubles import make_episode

from plugnav.config import RunConfig
from plugnav.core import AgentContext
from plugnav.eval.runner import run_episode
from plugnav.testing import PlaneSimulator, ScriptedModel

DOC = Path(__file__).resolve().parents[2] / "docs" / "architecture.md"


def _strategy_source() -> str:
    text = DOC.read_text(encoding="utf-8")
    section = text[text.index("## A strategy in 40 lines") :]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)  # type: ignore[union-attr]


def test_the_documented_strategy_is_short_and_runs() -> None:
    source = _strategy_source()
    assert len(source.strip().splitlines()) <= 40
    namespace: dict = {}
    exec(compile(source, str(DOC), "exec"), namespace)
    agent = namespace["DescribeThenAct"].from_config(None, AgentContext())

    def reply(conversation) -> str:
        text = str(conversation[0].content[0])
        if text.startswith("Describe"):
            return "a long corridor"
        return json.dumps({"action": "move_forward", "reflection": "down the corridor"})

    model = ScriptedModel(reply)
    record = run_episode(PlaneSimulator(), agent, make_episode(0), RunConfig(max_steps=6), model=model)
    assert record.end_reason == "max_steps" and record.steps == 6
    tags = [[c.tag for c in d.calls] for d in record.decisions]
    assert tags == [["describe", "decide"], []] * 3  # every other step plays out the committed move
    assert model.batch_sizes == [1] * 6
