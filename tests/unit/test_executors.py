"""Choosing an executor from the table (or a module:Class) and checking the Ray executor's settings (no Ray starts)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import ClassVar

import pytest
from runner_doubles import GoalSeekingAgent, PlaneSimulator, make_episode

from plugnav.config import Config, RunConfig, SimConfig, apply_overrides, build_config
from plugnav.errors import ConfigError
from plugnav.eval.components import Components
from plugnav.eval.evaluation import LocalExecutor, evaluate
from plugnav.eval.executors import RunRequest, RunResult, executor_for
from plugnav.eval.executors import ray as ray_executor
from plugnav.eval.run_folder import read_records
from plugnav.tables import EXECUTORS
from plugnav.testing import PLANE_BACKEND

PLANE_RUN = Config(sim=SimConfig(backend=PLANE_BACKEND), run=RunConfig(max_steps=40, save_frames="off"))
PLANE_PIECES = Components(
    simulator=lambda config: PlaneSimulator(), model=lambda config: None, agent=lambda c, s, m: GoalSeekingAgent()
)


class CountingExecutor:
    """An executor of one's own, plugged in by name: it notes each request and runs it with the local executor."""

    requests: ClassVar[list[RunRequest]] = []

    @classmethod
    def from_config(cls, config: Config) -> CountingExecutor:
        return cls()

    def run(self, request: RunRequest) -> RunResult:
        CountingExecutor.requests.append(request)
        return LocalExecutor().run(request)


def test_an_executor_named_module_class_runs_the_evaluation(tmp_path: Path) -> None:
    CountingExecutor.requests.clear()
    target = f"{__name__}:CountingExecutor"
    config = apply_overrides(PLANE_RUN, {"run.executor": target})
    episodes = [make_episode(i) for i in range(2)]
    result = evaluate(config, tmp_path / "run", episodes=episodes, components=PLANE_PIECES, label="own", command=["t"])
    (request,) = CountingExecutor.requests
    assert (request.config, request.out_dir, request.label, request.components) == (
        config,
        tmp_path / "run",
        "own",
        PLANE_PIECES,
    )
    assert (result.ran, result.skipped) == (2, 0)
    assert [r.episode_id for r in read_records(tmp_path / "run")] == ["ep0", "ep1"]
    assert result.summary["success"] == 1.0


def test_the_local_executor_is_the_default_and_the_table_names_both() -> None:
    assert list(EXECUTORS) == ["local", "ray"]
    assert isinstance(executor_for(Config()), LocalExecutor)
    assert isinstance(executor_for(replace(Config(), run=RunConfig(executor="ray"))), ray_executor.RayExecutor)


def test_an_unknown_executor_is_one_line_listing_the_table(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as caught:
        build_config(overrides={"run.executor": "slurm"})
    message = str(caught.value)
    assert "\n" not in message
    assert message == "--set: 'run.executor' must be one of local, ray, or a module:Class of your own; got 'slurm'"
    with pytest.raises(ConfigError, match=r"run\.executor: cannot import 'no_such_module'"):
        evaluate(apply_overrides(PLANE_RUN, {"run.executor": "no_such_module:Executor"}), tmp_path / "run")
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"run.batch": "4"}, "run.batch = 4"),
        ({"ray.workers": "-1"}, "ray.workers"),
        ({"ray.actor_cpus": "-0.5"}, "ray.actor_cpus"),
        ({"ray.episode_retries": "-1"}, "ray.episode_retries"),
        ({"sim.backend": "habitat"}, "ray.actor_gpus = 0: --sim habitat renders on a GPU"),
        ({"sim.backend": "habitat-lab", "ray.actor_gpus": "0"}, "ray.actor_gpus"),
    ],
)
def test_bad_ray_settings_are_refused_before_anything_runs(overrides: dict[str, str], message: str, tmp_path) -> None:
    with pytest.raises(ConfigError, match=message):  # negative counts already when the configuration is built
        evaluate(build_config(overrides={"run.executor": "ray", **overrides}), tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_each_actor_starts_its_round_robin_at_another_server() -> None:
    config = build_config(
        overrides={"vlm.backend": "openai", "openai.base_url": "http://a/v1, http://b/v1,http://c/v1"}
    )
    urls = [ray_executor._actor_config(config, k).openai.base_url for k in range(4)]
    assert urls == [
        "http://a/v1,http://b/v1,http://c/v1",
        "http://b/v1,http://c/v1,http://a/v1",
        "http://c/v1,http://a/v1,http://b/v1",
        "http://a/v1,http://b/v1,http://c/v1",
    ]
    assert ray_executor._actor_config(config, 1).run == config.run  # nothing else changes


def test_one_server_or_an_in_process_model_is_left_alone() -> None:
    single = build_config(overrides={"vlm.backend": "openai", "openai.base_url": "http://a/v1"})
    in_process = build_config(overrides={"vlm.backend": "hf", "openai.base_url": "http://a/v1,http://b/v1"})
    assert ray_executor._actor_config(single, 3) is single
    assert ray_executor._actor_config(in_process, 3) is in_process
