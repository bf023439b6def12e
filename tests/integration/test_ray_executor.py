"""The Ray executor on a local two-CPU Ray: same records as the local runner, and lost actors survived.

Six embedded episodes with the oracle and with the tiny random Qwen2.5-VL checkpoint (in-process
transformers inside each actor), compared episode by episode with sequential local runs; then an
actor that dies in the middle of an episode, and an episode that kills every actor that tries it; the videos
of episodes run on an actor.
"""

from __future__ import annotations

import functools
import importlib
import json
import logging
import os
import shutil
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from tests.integration import ray_executor_doubles as doubles

from plugnav.config import Config, build_config
from plugnav.eval.components import DEFAULT_COMPONENTS, Components
from plugnav.eval.evaluation import evaluate
from plugnav.eval.executors import RunResult
from plugnav.eval.run_folder import SUMMARY_FILE, read_records
from plugnav.eval.writers import video_path
from plugnav.runs.merge_shards import without_timing

ray = importlib.import_module("ray")

# One xdist worker runs every Ray test: each starts its own two-CPU Ray, and two at once would fight.
pytestmark = [pytest.mark.slow, pytest.mark.miniworld, pytest.mark.xdist_group("ray")]

ROOT = Path(__file__).resolve().parents[2]
EPISODES = "embedded:val_unseen:6"
RAY_SETTINGS = {"run.executor": "ray", "ray.workers": "2", "ray.actor_cpus": "0.5"}
INTERRUPT_WAIT_S = 120.0  # the first record must arrive by then
ACTOR_RELEASE_WAIT_S = 10.0  # killed actors give their CPUs back by then
ORACLE = {"run.episodes": EPISODES, "agent.kind": "oracle", "run.max_steps": "60", "run.save_frames": "off"}


@pytest.fixture(scope="module")
def local_ray() -> Iterator[None]:
    """A private Ray with 2 CPUs; actors can import this test package (the fault doubles)."""
    if ray.is_initialized():
        pytest.fail("Ray is already initialised in this process; the test needs its own")
    os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
    os.environ["HF_HUB_OFFLINE"] = "1"  # workers inherit the environment: nothing from the hub
    python_path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        log_to_driver=False,
        logging_level="WARNING",
        runtime_env={"env_vars": {"PYTHONPATH": python_path, "HF_HUB_OFFLINE": "1"}},
    )
    try:
        yield
    finally:
        ray.shutdown()


def _config(settings: dict[str, str], *, on_ray: bool) -> Config:
    return build_config(overrides={**settings, **(RAY_SETTINGS if on_ray else {})})


def _assert_same_records(local: Path, remote: Path) -> None:
    a, b = read_records(local), read_records(remote)
    assert sorted(r.episode_id for r in b) == sorted(r.episode_id for r in a)  # each episode exactly once
    by_id = {r.episode_id: r for r in b}
    for expected in a:
        got = by_id[expected.episode_id]
        assert got.index == expected.index
        assert (got.end_reason, got.actions, got.positions) == (
            expected.end_reason,
            expected.actions,
            expected.positions,
        )
        assert got.metrics == expected.metrics
    summaries = [json.loads((run / SUMMARY_FILE).read_text()) for run in (local, remote)]
    assert without_timing(summaries[1]) == without_timing(summaries[0])


def _oracle_on_ray(out: Path, components: Components = DEFAULT_COMPONENTS) -> RunResult:
    return evaluate(_config(ORACLE, on_ray=True), out, command=["test"], progress=False, components=components)


@pytest.fixture(scope="module")
def oracle_local(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("oracle-local")
    evaluate(_config(ORACLE, on_ray=False), out, command=["test"], progress=False)
    return out


def test_oracle_on_ray_equals_the_sequential_run(local_ray: None, oracle_local: Path, tmp_path: Path) -> None:
    result = _oracle_on_ray(tmp_path)
    assert (result.ran, result.skipped) == (6, 0)
    _assert_same_records(oracle_local, tmp_path)
    # Rerunning into the folder resumes: nothing is left to run and nothing is duplicated.
    again = _oracle_on_ray(tmp_path)
    assert (again.ran, again.skipped) == (0, 6)
    assert len(read_records(tmp_path)) == 6


@pytest.mark.hf
def test_tiny_vlm_on_ray_equals_the_sequential_run(local_ray: None, tiny_checkpoint: Path, tmp_path: Path) -> None:
    importlib.import_module("transformers")
    from plugnav.vlm.checkpoint_note import write_note

    checkpoint = Path(shutil.copytree(tiny_checkpoint, tmp_path / "tiny"))  # the session's, which tests only read
    write_note(checkpoint, {"strategy": "waypoints", "prompt_template_hash": "0" * 16})  # trained otherwise
    settings = {
        "run.episodes": EPISODES,
        "agent.kind": "vlm",
        "vlm.backend": "hf",
        "vlm.model": str(checkpoint),
        "hf.device": "cpu",
        # A short budget and reply keep it quick: each step of this model is a full transformers generate.
        "run.max_steps": "2",
        "agent.max_new_tokens": "24",
        "agent.parse_retries": "0",
        "run.save_frames": "on",  # actors write frames into the driver's run folder
    }
    local = tmp_path / "local"
    evaluate(_config(settings, on_ray=False), local, command=["test"], progress=False)
    remote = tmp_path / "ray"
    # One actor (each loads torch and the model); spreading episodes over two is the oracle tests' part.
    on_ray = build_config(overrides={**settings, **RAY_SETTINGS, "ray.workers": "1"})
    evaluate(on_ray, remote, command=["test"], progress=False)
    _assert_same_records(local, remote)
    assert all(d.raw_text for r in read_records(remote) for d in r.decisions)  # the model really answered
    warnings = json.loads((remote / SUMMARY_FILE).read_text())["warnings"]  # on Ray as well as locally
    assert [w.split(": ", 1)[1].split(",")[0] for w in warnings] == [
        "the checkpoint was trained for strategy 'waypoints'",
        "the checkpoint was trained on prompt templates '0000000000000000'",
    ]
    for record in read_records(remote):
        frames = sorted((remote / "frames" / record.episode_id).glob("*.jpg"))
        assert len(frames) == len(record.positions)


def test_an_actor_that_dies_mid_episode_is_replaced_and_its_episode_rerun(
    local_ray: None, oracle_local: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    marker = tmp_path / "crashed"
    # The first actor to make its 30th decision (counted across its episodes) dies, in the middle of an episode.
    agent = functools.partial(doubles.crash_once_agent, marker=str(marker), at_act=30)
    components = Components(simulator=DEFAULT_COMPONENTS.simulator, model=DEFAULT_COMPONENTS.model, agent=agent)
    out = tmp_path / "run"
    with caplog.at_level(logging.WARNING, logger="plugnav.eval.executors.ray"):
        result = _oracle_on_ray(out, components)
    assert marker.exists(), "no actor crashed: the test did not test anything"
    assert any("lost plugnav-worker" in message for message in caplog.messages)
    assert result.ran == 6
    assert not [r.episode_id for r in read_records(out) if r.end_reason == "error"]
    _assert_same_records(oracle_local, out)


def test_an_episode_that_kills_every_actor_is_retried_once_then_recorded_as_error(
    local_ray: None, oracle_local: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    deadly = read_records(oracle_local)[3].episode_id
    agent = functools.partial(doubles.crash_on_episode_agent, episode_id=deadly)
    components = Components(simulator=DEFAULT_COMPONENTS.simulator, model=DEFAULT_COMPONENTS.model, agent=agent)
    out = tmp_path / "run"
    with caplog.at_level(logging.WARNING, logger="plugnav.eval.executors.ray"):
        result = _oracle_on_ray(out, components)
    assert sum("lost plugnav-worker" in message for message in caplog.messages) == 2  # first try and one retry
    records = {r.episode_id: r for r in read_records(out)}
    assert len(records) == 6 and result.ran == 6
    failed = records.pop(deadly)
    assert failed.end_reason == "error" and failed.steps == 0
    assert "2 actor(s) died running this episode" in (failed.error or "")
    expected = {r.episode_id: r for r in read_records(oracle_local)}
    for episode_id, record in records.items():
        assert record.metrics == expected[episode_id].metrics
    assert result.summary["end_reasons"]["error"] == 1


def test_ctrl_c_kills_every_actor_and_the_run_resumes(local_ray: None, oracle_local: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"

    def interrupt_after_first_record() -> None:
        deadline = time.monotonic() + INTERRUPT_WAIT_S
        while time.monotonic() < deadline:
            if (out / "episodes.jsonl").exists() and (out / "episodes.jsonl").read_bytes().count(b"\n") >= 1:
                os.kill(os.getpid(), signal.SIGINT)
                return
            time.sleep(0.05)

    thread = threading.Thread(target=interrupt_after_first_record, daemon=True)
    thread.start()
    with pytest.raises(KeyboardInterrupt):
        _oracle_on_ray(out)
    thread.join()
    assert 1 <= len(read_records(out)) < 6
    assert (out / SUMMARY_FILE).exists()  # kept in step with the records on disk
    deadline = time.monotonic() + ACTOR_RELEASE_WAIT_S  # ray.kill is asynchronous
    while time.monotonic() < deadline and ray.available_resources().get("CPU", 0.0) < 2.0:
        time.sleep(0.1)
    assert not [name for name in ray.util.list_named_actors() if name.startswith("plugnav-worker")]
    assert ray.available_resources().get("CPU", 0.0) == 2.0  # the actors' CPUs are free again

    resumed = _oracle_on_ray(out)
    assert resumed.skipped >= 1 and resumed.ran + resumed.skipped == 6
    _assert_same_records(oracle_local, out)


TWO_CALLS = {
    "run.episodes": "embedded:val_unseen:4",
    "agent.kind": "vlm",
    "agent.strategy": "tests.integration.two_call_strategy:TwoCallStrategy",
    "vlm.backend": "tests.integration.two_call_strategy:PromptEcho",
    "run.max_steps": "12",
    "run.save_frames": "off",
}


def _agent_view(run: Path) -> list[tuple]:
    return [
        (
            r.episode_id,
            r.end_reason,
            r.positions,
            [(d.action, d.reflection, d.calls, dict(d.extras)) for d in r.decisions],
        )
        for r in sorted(read_records(run), key=lambda r: r.index)
    ]


GRAPH_BLIND = {  # the graph strategy (its map, frontiers and walks back) with the blind chooser
    "run.episodes": "embedded:val_unseen:4",
    "agent.kind": "vlm",
    "agent.strategy": "graph",
    "agent.look_around": "never",
    "vlm.backend": "random",
    "run.max_steps": "40",
    "run.save_frames": "off",
    # The blind chooser never reads the pixels; drawn at 64 x 64 the four runs take a third of the time.
    "spec.width": "64",
    "spec.height": "64",
}


@pytest.mark.parametrize("strategy", [TWO_CALLS, GRAPH_BLIND], ids=["two-calls", "graph"])
def test_a_strategy_with_two_calls_or_none_per_step_runs_alike_everywhere(
    local_ray: None, tmp_path: Path, strategy: dict[str, str]
) -> None:
    """Single, lockstep K = 4, simulators in 2 worker processes, and Ray: identical records, every call kept."""
    runs = {
        "single": {},
        "lockstep": {"run.batch": "4"},
        "workers": {"run.batch": "4", "sim.workers": "2"},
        "ray": RAY_SETTINGS,
    }
    views = {}
    for name, settings in runs.items():
        config = build_config(overrides={**strategy, **settings})
        run_dir = tmp_path / name
        if name == "ray":
            evaluate(config, run_dir, command=["test"], progress=False)
        else:
            evaluate(config, run_dir, command=["test"], progress=False)
        views[name] = _agent_view(run_dir)
    assert all(view == views["single"] for view in views.values()), "records differ between executors"
    records = read_records(tmp_path / "single")
    assert [r.error for r in records if r.error] == []
    decisions = [d for r in records for d in r.decisions]
    if strategy is GRAPH_BLIND:
        kinds = {d.extras["kind"] for d in decisions if d.extras.get("decision")}
        assert {"in_view", "backtrack"} <= kinds
        assert all(d.calls == () for d in decisions if d.extras.get("decision") is False)
        return
    tags = [[c.tag for c in d.calls] for d in decisions]
    assert ["describe", "decide"] in tags and ["decide", "check"] in tags
    planned = [d for d in decisions if d.extras.get("planned")]
    assert planned and all(d.calls == () for d in planned)  # a committed move costs no call
    assert all(c.reply and c.prompt for d in decisions for c in d.calls)


def test_an_ablated_run_shows_the_same_views_everywhere(local_ray: None, tmp_path: Path) -> None:
    """vision = shuffle and language = shuffle: single, lockstep, worker processes and Ray send the same prompts.

    ``PromptEcho`` digests every frame's pixels, so equal replies mean equal views were shown.
    """
    ablate = {"ablate.vision": "shuffle", "ablate.language": "shuffle", "ablate.pool": "3", "run.max_steps": "6"}
    runs = {"single": {}, "workers": {"run.batch": "2", "sim.workers": "2"}, "ray": RAY_SETTINGS}
    views = {}
    for name, settings in runs.items():
        config = build_config(overrides={**TWO_CALLS, **ablate, **settings})
        evaluate(config, tmp_path / name, command=["test"], progress=False)
        views[name] = _agent_view(tmp_path / name)
    assert all(view == views["single"] for view in views.values()), "ablated views differ between executors"
    plain = tmp_path / "plain"
    evaluate(build_config(overrides={**TWO_CALLS, "run.max_steps": "6"}), plain, command=["test"], progress=False)
    shown = [d for r in read_records(tmp_path / "single") for d in r.decisions]
    assert all(d.extras["ablation"]["vision"] == "shuffle" for d in shown)
    assert [c.reply for d in shown for c in d.calls] != [
        c.reply for r in read_records(plain) for d in r.decisions for c in d.calls
    ]


def test_a_run_on_ray_writes_its_videos_too(local_ray: None, tmp_path: Path) -> None:
    imageio = pytest.importorskip("imageio.v2", reason="the video extra is not installed")
    overrides = {
        "run.episodes": "embedded:val_unseen:2",
        "agent.kind": "oracle",
        "run.max_steps": 6,
        "run.video": "on",
        "run.executor": "ray",
        "ray.workers": 1,
    }
    evaluate(build_config(overrides=overrides), tmp_path, progress=False)
    for record in read_records(tmp_path):
        reader = imageio.get_reader(video_path(tmp_path, record.episode_id))
        try:
            assert reader.count_frames() == len(record.positions)
        finally:
            reader.close()
