"""``--shard I/N``: a deterministic partition of the episode list, and clear errors for bad specs."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from plugnav.config import build_config
from plugnav.errors import ConfigError
from plugnav.eval.selection import parse_shard, select_shard, shard_episodes


@given(total=st.integers(min_value=0, max_value=300), count=st.integers(min_value=1, max_value=40))
def test_shards_are_disjoint_cover_everything_and_keep_order(total: int, count: int) -> None:
    items = [f"ep{i}" for i in range(total)]
    shards = [shard_episodes(items, index, count) for index in range(1, count + 1)]
    # Concatenated in shard order they are the list itself: disjoint, covering, order kept inside each.
    assert [item for shard in shards for item in shard] == items
    sizes = [len(shard) for shard in shards]
    assert max(sizes) - min(sizes) <= 1  # balanced


@given(total=st.integers(min_value=0, max_value=100), count=st.integers(min_value=1, max_value=12))
def test_the_same_shard_is_the_same_episodes_every_time(total: int, count: int) -> None:
    items = list(range(total))
    for index in range(1, count + 1):
        assert shard_episodes(items, index, count) == shard_episodes(tuple(items), index, count)


def test_contiguous_blocks() -> None:
    items = list("abcdefg")
    assert [shard_episodes(items, i, 3) for i in (1, 2, 3)] == [["a", "b"], ["c", "d"], ["e", "f", "g"]]
    assert shard_episodes(items, 1, 1) == items
    assert [shard_episodes(["a"], i, 3) for i in (1, 2, 3)] == [[], [], ["a"]]


@pytest.mark.parametrize(("spec", "expected"), [("2/3", (2, 3)), (" 1 / 1 ", (1, 1)), ("10/10", (10, 10))])
def test_parse_shard(spec: str, expected: tuple[int, int]) -> None:
    assert parse_shard(spec) == expected


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("3", "expected I/N"),
        ("a/3", "expected I/N"),
        ("1/", "expected I/N"),
        ("-1/3", "expected I/N"),
        ("1.5/3", "expected I/N"),
        ("0/3", "counts from 1 to N=3"),
        ("4/3", "counts from 1 to N=3"),
        ("1/0", "at least 1"),
    ],
)
def test_parse_shard_errors_name_the_flag_and_the_value(spec: str, message: str) -> None:
    with pytest.raises(ConfigError) as err:
        parse_shard(spec)
    assert message in str(err.value)
    assert str(err.value).startswith("--shard:")
    assert repr(spec) in str(err.value)


def test_shard_index_out_of_range_is_refused() -> None:
    with pytest.raises(ConfigError, match="counts from 1 to 2"):
        shard_episodes([1, 2, 3], 3, 2)


def test_run_shard_setting_selects_the_shard() -> None:
    items = list(range(10))
    assert select_shard(items, "") == items
    assert select_shard(items, "2/2") == [5, 6, 7, 8, 9]
    with pytest.raises(ConfigError, match=r"^run\.shard: "):
        select_shard(items, "2-2")


def test_shard_is_a_run_setting() -> None:
    assert build_config().run.shard == ""
    assert build_config(overrides={"run.shard": "1/4"}).run.shard == "1/4"
