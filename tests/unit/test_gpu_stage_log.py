"""The GPU check's result file: rewritten after every stage; a failing stage is recorded and the next one runs."""

from __future__ import annotations

import json

from plugnav.bench.gpu import FULL, SMOKE, StageLog, imported_modules


def test_each_stage_is_on_disk_as_soon_as_it_finishes_and_a_failure_does_not_stop_the_rest(tmp_path):
    path = tmp_path / "gpu_check.json"
    lines: list[str] = []
    log = StageLog(path, {"commit": "abc1234"}, lines.append)
    assert json.loads(path.read_text()) == {"commit": "abc1234", "stages": {}}

    def first() -> dict:
        assert json.loads(path.read_text())["stages"] == {}  # nothing claimed before it ends
        return {"s_per_step": 1.5}

    def broken() -> dict:
        raise RuntimeError("EGL device not found\nsecond line")

    assert log.stage("first", first) == {"s_per_step": 1.5}
    on_disk = json.loads(path.read_text())
    assert on_disk["first"] == {"s_per_step": 1.5} and on_disk["stages"]["first"]["status"] == "ok"

    assert log.stage("render", broken) is None
    assert log.stage("last", lambda: {"n": 2}) == {"n": 2}
    on_disk = json.loads(path.read_text())
    assert on_disk["stages"]["render"]["status"] == "skipped"
    assert on_disk["stages"]["render"]["reason"] == "RuntimeError: EGL device not found"
    assert "render" not in on_disk and on_disk["last"] == {"n": 2}
    assert any(line == "render: skipped (RuntimeError: EGL device not found)" for line in lines)
    assert not list(tmp_path.glob("*.tmp"))  # written atomically


def test_the_full_check_measures_k8_lockstep_and_20_sft_steps_and_the_smoke_run_is_small():
    assert FULL.batch_sizes == (1, 8) and FULL.sft_steps == 20 and FULL.eval_episodes == 4 and FULL.eval_batch == 4
    assert FULL.compare_base and FULL.pixels == 0  # the 7B's own processor bounds
    assert SMOKE.eval_episodes == 2 and SMOKE.sft_steps <= 2 and not SMOKE.compare_base


def test_imported_modules_are_top_level_names():
    names = imported_modules()
    assert "json" in names and "plugnav" in names and all("." not in n for n in names)
