"""The Hypothesis profiles the suite runs under: ``ci`` keeps each test's count, ``thorough`` multiplies it."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from hypothesis import settings
from tests.hypothesis_profiles import PROFILE_VARIABLE, examples, load_profile


@pytest.fixture
def restore_profile() -> Iterator[None]:
    name = settings.get_current_profile_name()
    yield
    settings.load_profile(name)


@pytest.mark.parametrize(
    ("variable", "profile", "scaled"),
    [("", "ci", 300), ("ci", "ci", 300), ("thorough", "thorough", 3000), ("mutation", "mutation", 300)],
)
def test_each_profile_scales_a_named_count(
    variable: str, profile: str, scaled: int, monkeypatch: pytest.MonkeyPatch, restore_profile: None
) -> None:
    monkeypatch.setenv(PROFILE_VARIABLE, variable)
    assert load_profile() == profile
    assert settings.get_current_profile_name() == profile
    assert examples(300) == scaled
    assert settings().max_examples == scaled // 3


def test_the_mutation_profile_draws_the_same_examples_every_run(
    monkeypatch: pytest.MonkeyPatch, restore_profile: None
) -> None:
    monkeypatch.setenv(PROFILE_VARIABLE, "mutation")
    load_profile()
    assert settings().derandomize is True and settings().database is None


def test_an_unknown_profile_is_refused(monkeypatch: pytest.MonkeyPatch, restore_profile: None) -> None:
    monkeypatch.setenv(PROFILE_VARIABLE, "thorogh")
    with pytest.raises(ValueError) as raised:
        load_profile()
    assert str(raised.value) == "PLUGNAV_HYPOTHESIS_PROFILE='thorogh': expected one of ci, thorough, mutation"
