"""Choosing an executor and checking the Ray executor's settings (no Ray is started here)."""

from __future__ import annotations

import pytest

from plugnav.config import build_config
from plugnav.errors import ConfigError
from plugnav.eval.executors import evaluate_with_executor
from plugnav.eval.executors import ray as ray_executor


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
        evaluate_with_executor(build_config(overrides={"run.executor": "ray", **overrides}), tmp_path / "run")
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
