"""The shipped fakes and ``check_vlm_backend``: the fakes pass it, and it catches what a broken backend does."""

from __future__ import annotations

import json
from collections.abc import Sequence

import pytest
from tests.unit.runner_doubles import make_episode

from plugnav.bench.instant import InstantModel
from plugnav.core import Completion, GenerationSettings, Message
from plugnav.sim.check import check_simulator
from plugnav.testing import PlaneSimulator, ScriptedModel, check_vlm_backend

REPLY = json.dumps({"action": "move_forward", "reflection": "a corridor"})


def _by_text(conversation: Sequence[Message]) -> str:
    return json.dumps({"action": "turn_left", "reflection": str(conversation[-1].content[0])[:60]})


def test_the_scripted_model_passes_the_check() -> None:
    check_vlm_backend(ScriptedModel([REPLY]), prompt_dependent=False)
    check_vlm_backend(ScriptedModel(_by_text))
    check_vlm_backend(ScriptedModel(_by_text, tokens=False))


def test_the_benchmarks_instant_model_passes_the_check() -> None:
    check_vlm_backend(InstantModel(), prompt_dependent=False)


def test_the_plane_simulator_passes_the_simulator_check() -> None:
    check_simulator(PlaneSimulator(), make_episode(0))


class _Broken(ScriptedModel):
    def __init__(self, fault: str) -> None:
        super().__init__(_by_text)
        self.fault = fault

    def generate(self, batch: Sequence[Sequence[Message]], settings: GenerationSettings) -> list[Completion]:
        out = super().generate(batch, settings)
        if self.fault == "drops a row" and len(out) > 1:
            return out[:-1]
        if self.fault == "reorders":
            return out[::-1] if len(out) > 2 else out
        if self.fault == "float tokens":
            return [Completion(c.text, c.latency_s, prompt_tokens=1.5) for c in out]  # type: ignore[arg-type]
        if self.fault == "ignores the schema" and settings.json_schema is not None:
            return [Completion("I would walk on", 0.0) for _ in out]
        if self.fault == "tuple" and batch:
            return tuple(out)  # type: ignore[return-value]
        if self.fault == "empty batch" and not batch:
            return [Completion("", 0.0)]
        return out


@pytest.mark.parametrize(
    ("fault", "message"),
    [
        ("drops a row", "completions for a batch of"),
        ("reorders", "alone answered"),
        ("float tokens", "prompt_tokens must be a non-negative int"),
        ("ignores the schema", "did not parse"),
        ("tuple", "must return a list"),
        ("empty batch", "empty batch"),
    ],
)
def test_the_check_finds_each_broken_contract(fault: str, message: str) -> None:
    with pytest.raises(AssertionError, match=message):
        check_vlm_backend(_Broken(fault))
