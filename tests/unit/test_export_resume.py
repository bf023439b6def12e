"""An export resumes like a run: a failed start blocks nothing, a larger limit extends, a refusal names the setting."""

from __future__ import annotations

from pathlib import Path

import pytest

from plugnav.config import build_config
from plugnav.errors import ConfigError, PlugnavError
from plugnav.testing import PlaneSimulator
from plugnav.train.export import ExportSettings, check_shards, export_dataset, read_manifest, shard_paths

pytest.importorskip("datasets")

SOURCE = "embedded:val_unseen:3"
OVERRIDES = {"run.max_steps": 8, "agent.visual_input": "images", "spec.width": 16, "spec.height": 16}


def _plane(config) -> PlaneSimulator:
    return PlaneSimulator(config.spec, depth=config.sim.depth)


def _export(out: Path, *, limit: int = 0, seed: int = 0, make_simulator=_plane):
    settings = ExportSettings(SOURCE, limit=limit, dagger_rate=0.2, seed=seed)
    return export_dataset(settings, build_config(overrides=OVERRIDES), out, make_simulator=make_simulator)


def test_a_failed_export_leaves_nothing_that_blocks_the_corrected_command(tmp_path: Path) -> None:
    def broken(config) -> PlaneSimulator:
        raise PlugnavError("the simulator cannot start")

    with pytest.raises(PlugnavError, match="cannot start"):
        _export(tmp_path / "d", seed=1, make_simulator=broken)
    result = _export(tmp_path / "d", seed=2)  # other settings: the failed start pinned none
    assert (result.exported, result.episodes) == (3, 3)
    assert read_manifest(tmp_path / "d")["settings"]["seed"] == 2


def test_a_larger_limit_extends_the_export(tmp_path: Path) -> None:
    assert _export(tmp_path / "d", limit=1).episodes == 1
    first = shard_paths(tmp_path / "d")[0].read_bytes()
    result = _export(tmp_path / "d", limit=2)
    assert (result.exported, result.episodes) == (1, 2)
    assert shard_paths(tmp_path / "d")[0].read_bytes() == first
    assert _export(tmp_path / "d", limit=0).exported == 1  # 0 = all three
    with pytest.raises(ConfigError, match=r"settings.limit: 0 in the folder, 2 now"):
        _export(tmp_path / "d", limit=2)  # a smaller limit would drop episodes: refused


def test_a_refusal_names_each_differing_setting(tmp_path: Path) -> None:
    _export(tmp_path / "d", limit=1, seed=4)
    with pytest.raises(ConfigError, match=r"1 differ: settings.seed: 4 in the folder, 5 now"):
        _export(tmp_path / "d", limit=1, seed=5)


def test_the_manifest_lists_each_shard_and_a_changed_one_is_refused(tmp_path: Path) -> None:
    _export(tmp_path / "d", limit=2)
    manifest = read_manifest(tmp_path / "d")
    assert sorted(manifest["shards"]) == [p.name for p in shard_paths(tmp_path / "d")]
    assert all(entry["rows"] > 0 and len(entry["sha256"]) == 64 for entry in manifest["shards"].values())
    assert check_shards(tmp_path / "d", manifest) == shard_paths(tmp_path / "d")
    shard = shard_paths(tmp_path / "d")[1]
    shard.write_bytes(shard.read_bytes()[:-10])
    with pytest.raises(PlugnavError, match=r"episode-000001\.parquet was changed or truncated"):
        check_shards(tmp_path / "d", manifest)
    shard.unlink()
    with pytest.raises(PlugnavError, match=r"1 shard\(s\) the manifest lists are missing \(episode-000001"):
        check_shards(tmp_path / "d", manifest)
    assert _export(tmp_path / "d", limit=2).exported == 1  # the same command writes it again
