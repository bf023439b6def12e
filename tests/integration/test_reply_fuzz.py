"""Adversarial model replies through the whole step: parse, history, prompt, record, HTML report.

Hypothesis draws 2,000 replies in all by default (20 examples of 100 replies), 10,000 under
``make test-thorough`` (100 examples): binary noise, huge texts, deeply nested JSON, control characters,
markup. Every step must be recorded, nothing may raise, and the report must show the replies escaped.
"""

from __future__ import annotations

import json

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from plugnav.agent.vlm_agent import VLMAgent
from plugnav.config import AgentConfig, Config, RunConfig
from plugnav.core import Episode
from plugnav.eval.run_folder import RecordWriter, prepare_run_folder, read_records
from plugnav.eval.runner import run_episode
from plugnav.geometry import yaw_to_quaternion
from plugnav.report.html import write_report
from plugnav.scoring.records import EpisodeRecord
from plugnav.testing import PlaneSimulator, ScriptedModel

pytestmark = pytest.mark.slow

REPLIES_PER_EXAMPLE = 100
EXAMPLES = 20
THOROUGH_EXAMPLES = 100  # not scaled by the profile: each example is a whole episode and report
MARKUP = ["<script>alert(1)</script>", "<img src=x onerror=alert(1)>", "]]></x>", "{{ 7*7 }}", "{% raw %}"]


def _nested(depth: int) -> str:
    return '{"a": ' * depth + '"x"' + "}" * depth


replies = st.one_of(
    st.text(max_size=300),
    st.binary(max_size=200).map(lambda b: b.decode("latin-1")),
    st.text(alphabet='\x00\x01\x07\x1b\x7f\u2028\ufffd{}[]":,\\ ', max_size=200),
    st.integers(min_value=1, max_value=400).map(_nested),
    st.integers(min_value=20_000, max_value=60_000).map(lambda n: "x" * n),
    st.sampled_from(MARKUP),
    st.builds(
        lambda action, reflection: json.dumps({"action": action, "reflection": reflection}),
        st.one_of(st.sampled_from(["move_forward", "turn_left", "stop", "fly"]), st.integers(), st.none()),
        st.one_of(st.text(max_size=100), st.sampled_from(MARKUP)),
    ),
)


EPISODE = Episode("fuzz", "plane/0", "walk to the door", (0.0, 0.0, 0.0), yaw_to_quaternion(0.0), (0.0, 0.0, -9.0))
SLOW_DATA = [HealthCheck.too_slow, HealthCheck.data_too_large]


REPLY_LISTS = st.lists(replies, min_size=REPLIES_PER_EXAMPLE, max_size=REPLIES_PER_EXAMPLE)


@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=SLOW_DATA)
@given(REPLY_LISTS)
def test_any_reply_is_recorded_and_reported_escaped(tmp_path_factory: pytest.TempPathFactory, texts: list[str]) -> None:
    _check_recorded_and_reported_escaped(tmp_path_factory, texts)


@pytest.mark.thorough
@settings(max_examples=THOROUGH_EXAMPLES, deadline=None, suppress_health_check=SLOW_DATA)
@given(REPLY_LISTS)
def test_any_reply_is_recorded_and_reported_escaped_thorough(
    tmp_path_factory: pytest.TempPathFactory, texts: list[str]
) -> None:
    _check_recorded_and_reported_escaped(tmp_path_factory, texts)


def _check_recorded_and_reported_escaped(tmp_path_factory: pytest.TempPathFactory, texts: list[str]) -> None:
    model = ScriptedModel(texts)
    agent = VLMAgent(AgentConfig(parse_retries=1, reflection_max_chars=200), visual_input="images")
    config = Config(run=RunConfig(max_steps=len(texts)))
    record = run_episode(PlaneSimulator(), agent, EPISODE, config.run, model=model)
    assert record.error is None, record.error
    assert record.steps >= 1 and len(record.decisions) == record.steps
    calls = [c for d in record.decisions for c in d.calls]
    assert [c.reply for c in calls] == [texts[min(i, len(texts) - 1)] for i in range(len(calls))]
    assert EpisodeRecord.from_json(record.to_json()) == record
    run_dir = tmp_path_factory.mktemp("fuzz")
    prepare_run_folder(run_dir, config, ["fuzz"])
    with RecordWriter(run_dir) as writer:
        writer.append(record)
    assert read_records(run_dir) == [record]
    page = write_report(run_dir).read_text(encoding="utf-8")
    assert "<script" not in page and "<img src=x" not in page
