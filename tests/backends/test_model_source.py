"""Where a vlm.model comes from is decided at once, in one line: no minutes of hub retries, no traceback."""

from __future__ import annotations

from pathlib import Path

import pytest

from plugnav.errors import ConfigError
from plugnav.vlm.model_source import looks_like_path, resolve_model_source

pytestmark = pytest.mark.hf


def test_a_folder_without_a_checkpoint_is_refused_with_what_to_pass(tmp_path: Path) -> None:
    (tmp_path / "weights.bin").write_bytes(b"x")
    with pytest.raises(ConfigError, match=r"holds files plugnav did not write \(weights.bin\), not a model"):
        resolve_model_source(str(tmp_path))
    with pytest.raises(ConfigError, match="does not exist"):
        resolve_model_source(str(tmp_path / "missing" / "ckpt"))
    (tmp_path / "config.json").write_text('{"model_type": "qwen2_5_vl", ')
    with pytest.raises(ConfigError, match=r"config.json: not valid JSON .*; the checkpoint is damaged"):
        resolve_model_source(str(tmp_path))
    (tmp_path / "config.json").write_text('{"model_type": "qwen2_5_vl"}')
    assert resolve_model_source(str(tmp_path)) is False
    (tmp_path / "weights.bin").unlink()
    (tmp_path / "notes.txt").write_text("")
    with pytest.raises(ConfigError, match=r"holds no weights \(\*.safetensors or \*.bin\)"):
        resolve_model_source(str(tmp_path))


def test_a_hub_id_that_is_not_cached_fails_at_once_when_offline(monkeypatch: pytest.MonkeyPatch) -> None:
    from huggingface_hub import HfApi, constants

    def no_network(*args: object, **kwargs: object) -> None:
        raise AssertionError("offline: the hub must not be asked")

    monkeypatch.setattr(constants, "HF_HUB_OFFLINE", True)
    monkeypatch.setattr(HfApi, "model_info", no_network)
    with pytest.raises(ConfigError, match="not in the local Hugging Face cache and HF_HUB_OFFLINE is set"):
        resolve_model_source("Qwen/Qwen2.5-VL-7B-Instruct")


def test_an_unreachable_hub_is_one_line_not_minutes_of_retries(monkeypatch: pytest.MonkeyPatch) -> None:
    from huggingface_hub import HfApi, constants

    def refused(*args: object, **kwargs: object) -> None:
        raise ConnectionError("connection refused")

    monkeypatch.setattr(constants, "HF_HUB_OFFLINE", False)
    monkeypatch.setattr(HfApi, "model_info", refused)
    with pytest.raises(ConfigError, match="the hub cannot be reached within 4 s"):
        resolve_model_source("Qwen/Qwen2.5-VL-7B-Instruct")


def test_names_are_read_as_paths_or_hub_ids() -> None:
    assert not looks_like_path("Qwen/Qwen2.5-VL-7B-Instruct")
    assert looks_like_path("./ckpt") and looks_like_path("/data/ckpt") and looks_like_path("runs/x/ckpt")


def test_the_transformers_backend_refuses_a_folder_that_is_no_checkpoint(tmp_path: Path) -> None:
    from plugnav.config import HFConfig, VLMConfig
    from plugnav.vlm.hf import HFVisionLanguageModel

    with pytest.raises(ConfigError, match="is an empty folder, not a model"):
        HFVisionLanguageModel(VLMConfig(backend="hf", model=str(tmp_path)), HFConfig())
