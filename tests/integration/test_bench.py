"""``plugnav bench`` on a cheap subset: the result's keys and that every measurement is a finite positive number.

Timing targets are checked by the benchmark's own table, never here.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest

from plugnav.bench import QUICK, format_bench, run_bench
from plugnav.errors import ConfigError

SUBSET_KEYS = (
    "sim_steps_per_s",
    "first_reset_s",
    "other_house_reset_s",
    "overhead_ms_median",
    "overhead_ms_p95",
    "overhead_noencode_ms_median",
    "prompt_tokens_image1",
    "prompt_tokens_video2",
    "prompt_tokens_images2",
    "prompt_tokens_image1_w0",
    "prompt_tokens_video2_w0",
    "prompt_tokens_images2_w0",
    "visual_tokens_video2",
    "video2_to_image1_ratio",
    "completion_tokens_mean",
    "prompt_shared_prefix_fraction",
)


@pytest.mark.slow
@pytest.mark.hf
@pytest.mark.miniworld
def test_quick_subset_writes_finite_positive_numbers(tmp_path: Path, tiny_checkpoint: Path) -> None:
    out = tmp_path / "bench.json"
    # Fewer steps than QUICK: the numbers are checked for shape here, not for speed.
    settings = dataclasses.replace(QUICK, sim_steps=60, overhead_steps=30)
    result = run_bench(
        quick=True, json_path=out, only="sim,overhead,tokens", checkpoint=tiny_checkpoint, settings=settings
    )

    written = json.loads(out.read_text())
    assert written == json.loads(json.dumps(result))
    assert set(SUBSET_KEYS) <= set(written)
    for key in SUBSET_KEYS:
        value = written[key]
        assert isinstance(value, (int, float)) and math.isfinite(value) and value > 0, (key, value)
    assert "cores" in written["machine"]
    assert written["overhead_ms_p95"] >= written["overhead_ms_median"]
    # Sections not asked for are not measured.
    assert not any(key.startswith(("inprocess_", "server_")) for key in written)
    table = format_bench(result)
    assert "overhead/step, median" in table and "prompt tokens, 2 frames as video" in table


@pytest.mark.parametrize("only", ["", "sim,gpu", "everything"])
def test_unknown_sections_are_rejected(only: str) -> None:
    with pytest.raises(ConfigError, match="--only"):
        run_bench(only=only)
