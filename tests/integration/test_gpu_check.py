"""`tools/gpu_check.sh --smoke`: every stage of the GPU check, on the CPU with the tiny model, as one command."""

from __future__ import annotations

import importlib.metadata
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from tests.built_once import built_once

# One worker runs the module: its fixture is built once, and the other worker never waits for it.
pytestmark = [pytest.mark.hf, pytest.mark.miniworld, pytest.mark.slow, pytest.mark.xdist_group("gpu-check")]

ROOT = Path(__file__).resolve().parents[2]
STAGES = ("bandwidth", "main_load", "main_fixed", "main_schema", "main_decode", "main_eval", "export", "main_sft")
# Imported here only because this machine's versions are newer than the GPU machine's (transformers 5.17 and
# huggingface-hub 1.33 there need neither), or not a distribution at all.
HERE_ONLY = {
    "kernels": "transformers >= 5.2x imports it; 5.17 does not",
    "httpx2": "huggingface-hub 2.x; 1.33 uses httpx",
    "httpcore2": "httpx2's transport",
    "truststore": "httpx2's certificates",
    "sniffio": "httpcore2's event-loop detection (a smoke run with the GPU machine's versions does not import it)",
    "plugnav": "the working tree itself (PYTHONPATH=src)",
}


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _listed(path: Path) -> set[str]:
    lines = (line.split("#", 1)[0].strip() for line in path.read_text(encoding="utf-8").splitlines())
    return {_norm(line.split("==")[0]) for line in lines if line}


@pytest.fixture(scope="module")
def smoke(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, str]:
    out = built_once(tmp_path_factory, "gpu-check", _run_smoke)
    return json.loads((out / "gpu_check.json").read_text()), (out / "gpu_check.log").read_text()


def _run_smoke(out: Path) -> None:
    """``tools/gpu_check.sh --smoke`` into ``out``, once per test run."""
    out.mkdir(parents=True)
    env = {**os.environ, "PYTHON": sys.executable, "PYTHONPATH": str(ROOT / "src")}
    done = subprocess.run(
        ["bash", str(ROOT / "tools" / "gpu_check.sh"), "--smoke", "--out", str(out)],
        env=env,
        capture_output=True,
        text=True,
        timeout=1900,
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]


def test_every_stage_runs_and_reports_its_numbers(smoke):
    result, log = smoke
    assert result["smoke"] is True and result["device"]["cuda"] is False
    assert {name: stage["status"] for name, stage in result["stages"].items()} == dict.fromkeys(STAGES, "ok")
    for name in STAGES:
        assert f"{name}: done in" in log
    budget = result["settings"]["max_new_tokens"]
    fixed, schema = result["main_fixed"], result["main_schema"]
    assert fixed["completion_tokens_per_step_k1"] == budget  # forced to the budget without the grammar
    assert 1 <= schema["completion_tokens_per_step_k1"] <= budget
    for numbers in (fixed, schema):
        assert numbers["s_per_step_k1"] > 0 and numbers["steps_per_s_k2"] > 0
        assert numbers["speedup_k2"] == pytest.approx(numbers["steps_per_s_k2"] / numbers["steps_per_s_k1"])
        assert numbers["prompt_tokens_per_step_k1"] == numbers["prompt_tokens_per_step_k2"] > 100
    decode = result["main_decode"]
    assert decode["decode_tokens"] == result["settings"]["decode_tokens"]
    assert decode["decode_limit_tokens_per_s"] == pytest.approx(decode["bandwidth_gbs"] / decode["weight_gb"])
    assert result["main_eval"]["episodes"] == 2 and result["main_eval"]["steps"] >= 2
    assert result["main_sft"]["steps"] == 2 and result["main_sft"]["examples_per_s"] > 0


def test_every_module_the_check_imports_is_carried_or_on_the_gpu_machine(smoke):
    result, _log = smoke
    provided = _listed(ROOT / "tools" / "gpu_wheels.txt") | _listed(ROOT / "tools" / "gpu_machine_packages.txt")
    distributions = importlib.metadata.packages_distributions()
    missing = []
    for module in result["modules_imported"]:
        if module in sys.stdlib_module_names or module in HERE_ONLY or module not in distributions:
            continue  # the standard library, an allowance above, or a module no distribution owns (cython_runtime)
        names = {_norm(d) for d in distributions[module]}
        if not names & provided and not names & set(HERE_ONLY):
            missing.append(f"{module} ({', '.join(sorted(names))})")
    assert missing == []
    assert {"miniworld", "pyglet", "xgrammar", "trl", "datasets", "torch", "transformers"} <= set(
        result["modules_imported"]
    )
