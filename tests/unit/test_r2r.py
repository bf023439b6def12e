"""R2R VLN-CE episode files: the shared literal example, round trips, and every bad-input case."""

from __future__ import annotations

import copy
import gzip
import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
from tests.shared_files import shared_file

from plugnav.core import Episode
from plugnav.data.episode_stats import format_summary, summarize_episodes
from plugnav.data.r2r import default_gt_path, find_gt_path, load_episodes, save_episodes, save_gt
from plugnav.errors import EpisodeFormatError

# The keys habitat-lab's VLNEpisode / InstructionData / NavigationGoal accept (attrs classes reject others).
HABITAT_EPISODE_KEYS = {
    "episode_id",
    "scene_id",
    "start_position",
    "start_rotation",
    "info",
    "goals",
    "reference_path",
    "instruction",
    "trajectory_id",
}


@pytest.fixture
def example_path() -> Path:
    return shared_file("r2r_vlnce_example.json")


@pytest.fixture
def example_document(example_path: Path) -> dict[str, Any]:
    return json.loads(example_path.read_text())


def write(path: Path, document: Any) -> Path:
    path.write_text(json.dumps(document))
    return path


def rich_episodes() -> list[Episode]:
    """Episodes that exercise every field, including the optional ones left empty."""
    return [
        Episode(
            episode_id="17",
            scene_id="mp3d/7y3sRwLe3Va/7y3sRwLe3Va.glb",
            instruction_text="Walk past the sofa, then stop at the second door.",
            start_position=(-16.267200469970703, 0.1518409252166748, 0.7207760214805603),
            start_rotation=(0.0, 0.0007963267107332633, 0.0, 0.9999996829318346),
            goal_position=(-12.337400436401367, 0.1518409252166748, 4.213699817657471),
            success_distance=3.0,
            reference_path=((-16.2672, 0.15, 0.72), (-12.3374, 0.15, 4.2137)),
            gt_locations=((-16.2672, 0.15, 0.72), (-16.2672, 0.15, 0.72), (-16.0, 0.15, 0.9), (-12.3374, 0.15, 4.2137)),
            geodesic_distance=6.425291538238525,
            trajectory_id=4,
            instruction_tokens=(982, 141, 2202, 0, 0),
        ),
        Episode(
            episode_id="house-3",
            scene_id="house/3",
            instruction_text="Turn left and go into the kitchen.",
            start_position=(1.0, 0.0, -2.5),
            start_rotation=(0.0, 0.7071067811865476, 0.0, 0.7071067811865476),
            goal_position=(4.0, 0.0, -6.0),
            success_distance=1.5,
        ),
        Episode(
            episode_id="007",
            scene_id="house/7",
            instruction_text="Stop.",
            start_position=(0.0, 0.0, 0.0),
            start_rotation=(0.0, 0.0, 0.0, 1.0),
            goal_position=(0.5, 0.0, 0.5),
            geodesic_distance=0.0,
            trajectory_id=0,
        ),
    ]


# --- the shared example ---------------------------------------------------------------------------


def test_loads_the_shared_example_field_by_field(example_path: Path, example_document: dict[str, Any]) -> None:
    (episode,) = load_episodes(example_path)
    raw = example_document["episodes"][0]
    assert episode.episode_id == str(raw["episode_id"])
    assert isinstance(episode.episode_id, str)
    assert episode.trajectory_id == raw["trajectory_id"]
    assert episode.scene_id == raw["scene_id"]
    assert episode.start_position == tuple(raw["start_position"])
    assert episode.start_rotation == tuple(raw["start_rotation"])
    assert episode.goal_position == tuple(raw["goals"][0]["position"])
    assert episode.success_distance == raw["goals"][0]["radius"]
    assert episode.instruction_text == raw["instruction"]["instruction_text"]
    assert episode.instruction_tokens == tuple(raw["instruction"]["instruction_tokens"])
    assert episode.reference_path == tuple(tuple(p) for p in raw["reference_path"])
    assert episode.geodesic_distance == raw["info"]["geodesic_distance"]
    assert episode.gt_locations == ()


def test_shared_example_summary(example_path: Path) -> None:
    summary = summarize_episodes(load_episodes(example_path))
    assert summary["count"] == 1
    assert summary["scenes"] == {"mp3d/7y3sRwLe3Va/7y3sRwLe3Va.glb": 1}
    assert summary["geodesic_distance"]["mean"] == pytest.approx(6.425291538238525)
    assert format_summary(example_path, summary) == (
        f"file: {example_path}\nepisodes: 1\nscenes: 1\n  mp3d/7y3sRwLe3Va/7y3sRwLe3Va.glb  1\n"
        "geodesic distance (m): mean 6.43, range 6.43 - 6.43 (1 episodes)\n"
        "instruction length (words): mean 13.0, median 13, 10th-90th percentile 13 - 13, range 13 - 13\n"
        "  R2R val_unseen for comparison: mean 26.1, median 24, 10th-90th percentile 14 - 41"
    )


def test_missing_radius_defaults_to_three_metres(tmp_path: Path, example_document: dict[str, Any]) -> None:
    del example_document["episodes"][0]["goals"][0]["radius"]
    (episode,) = load_episodes(write(tmp_path / "e.json", example_document))
    assert episode.success_distance == 3.0


# --- round trips ----------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".json", ".json.gz"])
def test_round_trip_keeps_every_field(tmp_path: Path, suffix: str) -> None:
    episodes = rich_episodes()
    path = tmp_path / f"split{suffix}"
    save_episodes(episodes, path, gt_path=default_gt_path(path))
    assert path.read_bytes().startswith(b"\x1f\x8b") == suffix.endswith(".gz")
    assert load_episodes(path, gt_path=find_gt_path(path)) == episodes


def test_saved_file_is_what_habitat_lab_reads(tmp_path: Path) -> None:
    episodes = rich_episodes()
    path = tmp_path / "split.json.gz"
    save_episodes(episodes, path)
    document = json.loads(gzip.decompress(path.read_bytes()))
    words = document["instruction_vocab"]["word_list"]
    assert words[:2] == ["<pad>", "<unk>"]
    assert {"walk", "sofa", "kitchen", "stop"} <= set(words)
    assert len(words) == len(set(words))
    for raw in document["episodes"]:
        assert set(raw) == HABITAT_EPISODE_KEYS
        assert set(raw["instruction"]) == {"instruction_text", "instruction_tokens"}
        assert set(raw["goals"][0]) == {"position", "radius"}
    assert [raw["info"] for raw in document["episodes"]] == [
        {"geodesic_distance": 6.425291538238525},
        {},
        {"geodesic_distance": 0.0},
    ]
    # VLN-CE stores numeric ids as ints; other strings stay strings.
    assert [raw["episode_id"] for raw in document["episodes"]] == [17, "house-3", "007"]


def test_gt_file_written_beside_by_vlnce_naming(tmp_path: Path) -> None:
    episodes = rich_episodes()
    path = tmp_path / "val_unseen.json.gz"
    assert find_gt_path(path) is None
    save_episodes(episodes, path, gt_path=default_gt_path(path))
    assert find_gt_path(path) == tmp_path / "val_unseen_gt.json.gz"
    gt = json.loads(gzip.decompress(find_gt_path(path).read_bytes()))
    assert set(gt) == {e.episode_id for e in episodes}
    first = gt["17"]
    assert first["locations"] == [list(p) for p in episodes[0].gt_locations]
    assert first["actions"] == []
    assert first["forward_steps"] == 2  # 3 moves between 4 locations, one of them a turn in place


def test_gt_is_loaded_only_when_asked(tmp_path: Path) -> None:
    path = tmp_path / "split.json"
    save_episodes(rich_episodes(), path, gt_path=default_gt_path(path))
    assert all(e.gt_locations == () for e in load_episodes(path))


def test_save_gt_alone_round_trips_locations(tmp_path: Path) -> None:
    episodes = rich_episodes()
    save_episodes(episodes, tmp_path / "a.json")
    save_gt(episodes, tmp_path / "elsewhere.json")
    assert load_episodes(tmp_path / "a.json", gt_path=tmp_path / "elsewhere.json") == episodes


def test_order_is_kept_and_limit_takes_the_first(tmp_path: Path) -> None:
    base = rich_episodes()[1]
    ids = ["9", "2", "5", "31", "1"]
    episodes = [replace(base, episode_id=i) for i in ids]
    path = tmp_path / "e.json"
    save_episodes(episodes, path)
    assert [e.episode_id for e in load_episodes(path)] == ids
    assert [e.episode_id for e in load_episodes(path, limit=2)] == ids[:2]
    assert load_episodes(path, limit=0) == []
    assert len(load_episodes(path, limit=100)) == len(ids)


def test_limit_still_validates_the_whole_file(tmp_path: Path, example_document: dict[str, Any]) -> None:
    good = example_document["episodes"][0]
    bad = {**copy.deepcopy(good), "episode_id": 2, "start_position": [0.0, 1.0]}
    path = write(tmp_path / "e.json", {"episodes": [good, bad]})
    with pytest.raises(EpisodeFormatError, match=r"episode #1 \(episode_id 2\): field 'start_position'"):
        load_episodes(path, limit=1)


# --- bad input ------------------------------------------------------------------------------------


def assert_names(message: str, *parts: str) -> None:
    for part in parts:
        assert part in message, f"{part!r} not in {message!r}"


def broken(tmp_path: Path, document: dict[str, Any], edit) -> tuple[Path, str]:
    """Write the example with ``edit`` applied to its episode; return the file and the error message."""
    edit(document["episodes"][0])
    path = write(tmp_path / "broken.json", document)
    with pytest.raises(EpisodeFormatError) as caught:
        load_episodes(path)
    return path, str(caught.value)


def test_not_json(tmp_path: Path) -> None:
    path = tmp_path / "e.json"
    path.write_text('{"episodes": [')
    with pytest.raises(EpisodeFormatError) as caught:
        load_episodes(path)
    assert_names(str(caught.value), str(path), "expected JSON", "line 1")


def test_truncated_gzip(tmp_path: Path, example_path: Path) -> None:
    path = tmp_path / "e.json.gz"
    data = gzip.compress(example_path.read_bytes())
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(EpisodeFormatError) as caught:
        load_episodes(path)
    assert_names(str(caught.value), str(path), "gzip", "truncated")


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(EpisodeFormatError, match="no such file"):
        load_episodes(tmp_path / "absent.json.gz")


@pytest.mark.parametrize("document", [{"episode": []}, [1, 2], {"episodes": {"0": {}}}])
def test_missing_episodes_list(tmp_path: Path, document: Any) -> None:
    path = write(tmp_path / "e.json", document)
    with pytest.raises(EpisodeFormatError) as caught:
        load_episodes(path)
    assert_names(str(caught.value), str(path), "'episodes'", "expected")


@pytest.mark.parametrize(
    ("field", "path"),
    [
        ("episode_id", ("episode_id",)),
        ("scene_id", ("scene_id",)),
        ("start_position", ("start_position",)),
        ("start_rotation", ("start_rotation",)),
        ("goals[0].position", ("goals", 0, "position")),
        ("instruction", ("instruction",)),
        ("instruction.instruction_text", ("instruction", "instruction_text")),
    ],
)
def test_missing_field(tmp_path: Path, example_document: dict[str, Any], field: str, path: tuple) -> None:
    def remove(raw: dict[str, Any]) -> None:
        container = raw
        for key in path[:-1]:
            container = container[key]
        del container[path[-1]]

    file, message = broken(tmp_path, example_document, remove)
    episode_named = "episode_id unknown" if field == "episode_id" else "episode_id 1"
    assert_names(message, str(file), "episode #0", episode_named, f"field '{field}'", "it is missing", "expected")


@pytest.mark.parametrize(
    ("field", "edit"),
    [
        ("episode_id", lambda raw: raw.update(episode_id=[1])),
        ("episode_id", lambda raw: raw.update(episode_id=True)),
        ("scene_id", lambda raw: raw.update(scene_id=5)),
        ("trajectory_id", lambda raw: raw.update(trajectory_id="4")),
        ("instruction.instruction_text", lambda raw: raw["instruction"].update(instruction_text=12)),
        ("instruction.instruction_tokens", lambda raw: raw["instruction"].update(instruction_tokens=["go"])),
        ("info.geodesic_distance", lambda raw: raw["info"].update(geodesic_distance="far")),
        ("info.geodesic_distance", lambda raw: raw["info"].update(geodesic_distance=-1.0)),
        ("goals[0].radius", lambda raw: raw["goals"][0].update(radius=0)),
        ("reference_path", lambda raw: raw.update(reference_path={"0": [0, 0, 0]})),
        ("reference_path[1]", lambda raw: raw["reference_path"].__setitem__(1, [0, 0])),
        ("info", lambda raw: raw.update(info=[6.4])),
    ],
)
def test_mistyped_field(tmp_path: Path, example_document: dict[str, Any], field: str, edit) -> None:
    file, message = broken(tmp_path, example_document, edit)
    assert_names(message, str(file), "episode #0", f"field '{field}'", "expected", "got")


@pytest.mark.parametrize(
    "value",
    [
        [1.0, 2.0],
        [1.0, 2.0, 3.0, 4.0],
        [1.0, "2", 3.0],
        [1.0, float("nan"), 3.0],
        [float("inf"), 0, 0],
        [True, 0, 0],
        7,
    ],
)
@pytest.mark.parametrize("field", ["start_position", "goals[0].position"])
def test_position_not_three_finite_numbers(tmp_path: Path, example_document: dict[str, Any], value, field) -> None:
    def edit(raw: dict[str, Any]) -> None:
        if field == "start_position":
            raw["start_position"] = value
        else:
            raw["goals"][0]["position"] = value

    file, message = broken(tmp_path, example_document, edit)
    assert_names(message, str(file), "episode #0", "episode_id 1", f"field '{field}'", "3 finite numbers")


@pytest.mark.parametrize("value", [[0.0, 0.0, 0.0, 2.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0, 0, 0, "1"]])
def test_rotation_not_unit_quaternion(tmp_path: Path, example_document: dict[str, Any], value) -> None:
    file, message = broken(tmp_path, example_document, lambda raw: raw.update(start_rotation=value))
    assert_names(message, str(file), "episode #0", "episode_id 1", "field 'start_rotation'", "unit quaternion")


def test_rotation_within_tolerance_is_accepted(tmp_path: Path, example_document: dict[str, Any]) -> None:
    example_document["episodes"][0]["start_rotation"] = [0.0, 0.0, 0.0, 1.0009]
    (episode,) = load_episodes(write(tmp_path / "e.json", example_document))
    assert episode.start_rotation == (0.0, 0.0, 0.0, 1.0009)


def test_episodes_without_goals_load_as_a_test_split(tmp_path: Path, example_document: dict[str, Any]) -> None:
    for raw in example_document["episodes"]:
        del raw["goals"]
    episodes = load_episodes(write(tmp_path / "test.json", example_document))
    assert episodes and not any(e.has_goal for e in episodes)
    assert all(e.goal_position == e.start_position for e in episodes)
    save_episodes(episodes, tmp_path / "again.json")
    assert [e.has_goal for e in load_episodes(tmp_path / "again.json")] == [False] * len(episodes)


def test_goals_on_some_episodes_only_is_an_error(tmp_path: Path, example_document: dict[str, Any]) -> None:
    if len(example_document["episodes"]) < 2:
        example_document["episodes"].append({**example_document["episodes"][0], "episode_id": 99})
    del example_document["episodes"][1]["goals"]
    path = write(tmp_path / "mixed.json", example_document)
    with pytest.raises(EpisodeFormatError) as caught:
        load_episodes(path)
    assert_names(str(caught.value), str(path), "episode #1", "field 'goals'", "every episode")


def test_no_goal(tmp_path: Path, example_document: dict[str, Any]) -> None:
    file, message = broken(tmp_path, example_document, lambda raw: raw.update(goals=[]))
    assert_names(message, str(file), "episode #0", "episode_id 1", "field 'goals'", "non-empty list")


def test_episode_not_an_object(tmp_path: Path) -> None:
    path = write(tmp_path / "e.json", {"episodes": ["x"]})
    with pytest.raises(EpisodeFormatError) as caught:
        load_episodes(path)
    assert_names(str(caught.value), str(path), "episode #0", "expected a JSON object")


def test_duplicate_episode_ids(tmp_path: Path, example_document: dict[str, Any]) -> None:
    first = example_document["episodes"][0]
    second = {**copy.deepcopy(first), "episode_id": "1"}  # the int 1 and the string "1" are the same id
    path = write(tmp_path / "e.json", {"episodes": [first, second]})
    with pytest.raises(EpisodeFormatError) as caught:
        load_episodes(path)
    assert_names(str(caught.value), str(path), "episode #1", "episode_id '1'", "field 'episode_id'", "episode #0")


def test_save_refuses_duplicate_ids(tmp_path: Path) -> None:
    episode = rich_episodes()[0]
    with pytest.raises(EpisodeFormatError, match="unique"):
        save_episodes([episode, episode], tmp_path / "e.json")
    assert not (tmp_path / "e.json").exists()


def test_gt_ids_do_not_match(tmp_path: Path, example_path: Path) -> None:
    gt = write(tmp_path / "e_gt.json", {"2": {"actions": [], "forward_steps": 0, "locations": [[0, 0, 0]]}})
    with pytest.raises(EpisodeFormatError) as caught:
        load_episodes(example_path, gt_path=gt)
    assert_names(str(caught.value), str(gt), str(example_path), "do not match", "'1'")


def test_gt_locations_mistyped(tmp_path: Path, example_path: Path) -> None:
    gt = write(tmp_path / "e_gt.json", {"1": {"locations": [[0, 0, 0], [0, "a", 0]]}})
    with pytest.raises(EpisodeFormatError) as caught:
        load_episodes(example_path, gt_path=gt)
    assert_names(str(caught.value), str(gt), "episode #0", "episode_id '1'", "locations[1]", "3 finite numbers")


def test_gt_entry_without_locations(tmp_path: Path, example_path: Path) -> None:
    gt = write(tmp_path / "e_gt.json", {"1": {"actions": [1, 0]}})
    with pytest.raises(EpisodeFormatError) as caught:
        load_episodes(example_path, gt_path=gt)
    assert_names(str(caught.value), str(gt), "episode_id '1'", "locations", "it is missing")


def test_summary_of_mixed_episodes() -> None:
    episodes = rich_episodes()
    summary = summarize_episodes(episodes)
    assert summary["count"] == 3
    assert summary["scenes"] == {"house/3": 1, "house/7": 1, "mp3d/7y3sRwLe3Va/7y3sRwLe3Va.glb": 1}
    geodesic = [e.geodesic_distance for e in episodes if e.geodesic_distance is not None]
    assert summary["geodesic_distance"] == {
        "count": 2,
        "mean": pytest.approx(sum(geodesic) / 2),
        "min": min(geodesic),
        "max": max(geodesic),
    }
    lengths = [len(e.instruction_text.split()) for e in episodes]
    assert summary["instruction_words"]["min"] == min(lengths) == 1
    assert summary["instruction_words"]["max"] == max(lengths)


def test_summary_of_nothing() -> None:
    summary = summarize_episodes([])
    assert summary["count"] == 0
    assert summary["geodesic_distance"] is None
    assert "episodes: 0" in format_summary("none.json", summary)


# --- exact messages: what a user reads when a file is wrong ----------------------------------------

_POSITION = "a position [x, y, z] of 3 finite numbers (metres)"
_QUATERNION = "a unit quaternion [x, y, z, w] of 4 finite numbers (norm within 0.001 of 1)"
_SCENE = "'mp3d/<scan>/<scan>.glb'"


def _drop(*path):
    def edit(raw: dict[str, Any]) -> None:
        for key in path[:-1]:
            raw = raw[key]
        del raw[path[-1]]

    return edit


def _set(*path_and_value):
    *path, value = path_and_value

    def edit(raw: dict[str, Any]) -> None:
        for key in path[:-1]:
            raw = raw[key]
        raw[path[-1]] = value

    return edit


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (
            _drop("episode_id"),
            "episode #0 (episode_id unknown): field 'episode_id': expected an int or a non-empty string, it is missing",
        ),
        (
            _set("episode_id", [1]),
            "episode #0 (episode_id [1]): field 'episode_id': expected an int or a non-empty string, got list [1]",
        ),
        (_drop("scene_id"), f"field 'scene_id': expected a scene path such as {_SCENE}, it is missing"),
        (_set("scene_id", 5), f"field 'scene_id': expected a non-empty string such as {_SCENE}, got int 5"),
        (_drop("start_position"), "field 'start_position': expected [x, y, z], it is missing"),
        (_set("start_position", [1.0, 2.0]), f"field 'start_position': expected {_POSITION}, got list [1.0, 2.0]"),
        (
            _set("start_position", [float("nan"), 0, 0]),
            f"field 'start_position': expected {_POSITION}, got list [NaN, 0, 0]",
        ),
        (_drop("start_rotation"), "field 'start_rotation': expected a unit quaternion [x, y, z, w], it is missing"),
        (
            _set("start_rotation", [0.0, 0.0, 1.0]),
            f"field 'start_rotation': expected {_QUATERNION}, got list [0.0, 0.0, 1.0]",
        ),
        (
            _set("start_rotation", [0.0, 0.0, 0.0, 2.0]),
            f"field 'start_rotation': expected {_QUATERNION}, got list [0.0, 0.0, 0.0, 2.0] (norm 2)",
        ),
        (
            _set("goals", []),
            "field 'goals': expected a non-empty list of goals {'position', 'radius'} (or none: a test split), "
            "got list []",
        ),
        (_set("goals", [[1, 2, 3]]), "field 'goals[0]': expected a JSON object, got list [1, 2, 3]"),
        (_drop("goals", 0, "position"), "field 'goals[0].position': expected [x, y, z], it is missing"),
        (_set("goals", 0, "radius", "3"), "field 'goals[0].radius': expected a finite number, got str \"3\""),
        (_set("goals", 0, "radius", 0), "field 'goals[0].radius': expected a positive number of metres, got int 0"),
        (_drop("instruction"), "field 'instruction': expected an object {'instruction_text', ...}, it is missing"),
        (_set("instruction", "go"), "field 'instruction': expected a JSON object, got str \"go\""),
        (
            _drop("instruction", "instruction_text"),
            "field 'instruction.instruction_text': expected a string, it is missing",
        ),
        (
            _set("instruction", "instruction_text", 12),
            "field 'instruction.instruction_text': expected a string, got int 12",
        ),
        (
            _set("instruction", "instruction_tokens", ["go"]),
            "field 'instruction.instruction_tokens': expected a list of ints (word_list indices), got list [\"go\"]",
        ),
        (
            _set("reference_path", {"0": [0, 0, 0]}),
            "field 'reference_path': expected a list of positions [x, y, z], got dict {\"0\": [0, 0, 0]}",
        ),
        (_set("info", [6.4]), "field 'info': expected a JSON object, got list [6.4]"),
        (
            _set("info", "geodesic_distance", -1.0),
            "field 'info.geodesic_distance': expected a finite number >= 0.0, got float -1.0",
        ),
        (_set("trajectory_id", "4"), "field 'trajectory_id': expected an int or null, got str \"4\""),
        (_set("trajectory_id", "x" * 78), f"field 'trajectory_id': expected an int or null, got str \"{'x' * 78}\""),
        (  # values are quoted up to 80 characters
            _set("trajectory_id", "x" * 79),
            f"field 'trajectory_id': expected an int or null, got str \"{'x' * 76}...",
        ),
    ],
)
def test_each_bad_field_gets_its_own_message(tmp_path: Path, example_document: dict[str, Any], edit, message) -> None:
    file, got = broken(tmp_path, example_document, edit)
    prefix = f"{file}: episode #0 (episode_id 1): "
    assert got == (f"{file}: {message}" if message.startswith("episode #") else prefix + message)


@pytest.mark.parametrize(
    ("document", "message"),
    [
        ([1, 2], "expected a JSON object with an 'episodes' list at the top level, got list [1, 2]"),
        ({"episodes": {"0": {}}}, "field 'episodes': expected a list, got dict {\"0\": {}}"),
        ({"episodes": ["x"]}, 'episode #0: expected a JSON object, got str "x"'),
    ],
)
def test_a_file_of_the_wrong_shape_gets_its_own_message(tmp_path: Path, document: Any, message: str) -> None:
    path = write(tmp_path / "e.json", document)
    with pytest.raises(EpisodeFormatError) as caught:
        load_episodes(path)
    assert str(caught.value) == f"{path}: {message}"


def test_unreadable_files_say_why(tmp_path: Path) -> None:
    with pytest.raises(EpisodeFormatError) as caught:
        load_episodes(tmp_path)  # a folder
    assert str(caught.value) == f"{tmp_path}: cannot be read (Is a directory)"
    path = tmp_path / "e.json"
    path.write_bytes(b'{"episodes": ["\xff"]}')
    with pytest.raises(EpisodeFormatError) as caught:
        load_episodes(path)
    assert str(caught.value).startswith(f"{path}: expected UTF-8 JSON text (or gzip of it), got undecodable bytes (")
    with pytest.raises(ValueError, match=r"^limit must be >= 0 or None, got -1$"):
        load_episodes(shared_file("r2r_vlnce_example.json"), limit=-1)


@pytest.mark.parametrize(
    ("gt", "message"),
    [
        ([1, 2], "expected a JSON object mapping episode ids to {'locations', ...}, got list [1, 2]"),
        ({"1": [1, 2]}, "episode #0 (episode_id '1'): field '['1']': expected a JSON object, got list [1, 2]"),
        (
            {"1": {}},
            "episode #0 (episode_id '1'): field '['1'].locations': expected a list of positions [x, y, z], "
            "it is missing",
        ),
    ],
)
def test_a_bad_gt_file_gets_its_own_message(tmp_path: Path, example_path: Path, gt: Any, message: str) -> None:
    path = write(tmp_path / "e_gt.json", gt)
    with pytest.raises(EpisodeFormatError) as caught:
        load_episodes(example_path, gt_path=path)
    assert str(caught.value) == f"{path}: {message}"


@pytest.mark.parametrize(("count", "shown"), [(5, "'0', '1', '2', '3', '4'"), (6, "'0', '1', '2', '3', '4', ...")])
def test_missing_gt_entries_are_counted_and_the_first_five_named(tmp_path: Path, count: int, shown: str) -> None:
    episodes = [replace(rich_episodes()[1], episode_id=str(i)) for i in range(count)]
    path = tmp_path / "e.json"
    save_episodes(episodes, path)
    gt = write(tmp_path / "e_gt.json", {})
    with pytest.raises(EpisodeFormatError) as caught:
        load_episodes(path, gt_path=gt)
    assert str(caught.value) == (
        f"{gt}: expected an entry for every episode of {path}; its episode ids do not match: "
        f"{count} of {count} missing ({shown})"
    )


def test_optional_fields_may_be_null(tmp_path: Path, example_document: dict[str, Any]) -> None:
    raw = example_document["episodes"][0]
    raw.update(reference_path=None, info=None, trajectory_id=None)
    raw["instruction"]["instruction_tokens"] = None
    raw["goals"][0]["radius"] = 0.5  # a small radius is still a radius
    (episode,) = load_episodes(write(tmp_path / "e.json", example_document))
    assert (episode.reference_path, episode.geodesic_distance, episode.trajectory_id) == ((), None, None)
    assert episode.instruction_tokens == ()
    assert episode.success_distance == 0.5


def test_gt_naming_for_each_suffix(tmp_path: Path) -> None:
    assert default_gt_path(tmp_path / "val_unseen.json") == tmp_path / "val_unseen_gt.json"
    assert default_gt_path(tmp_path / "val_unseen.json.gz") == tmp_path / "val_unseen_gt.json.gz"
    assert default_gt_path(tmp_path / "episodes.txt") == tmp_path / "episodes.txt_gt.json.gz"  # no JSON suffix


def test_find_gt_path_prefers_the_same_suffix_then_takes_the_other(tmp_path: Path) -> None:
    plain, packed = tmp_path / "split_gt.json", tmp_path / "split_gt.json.gz"
    plain.write_text("{}")
    assert find_gt_path(tmp_path / "split.json.gz") == plain
    packed.write_text("{}")
    assert find_gt_path(tmp_path / "split.json") == plain  # both there: the episode file's own suffix
    plain.unlink()
    assert find_gt_path(tmp_path / "split.json") == packed


def test_saved_files_are_reproducible_and_refuse_non_finite_numbers(tmp_path: Path) -> None:
    path = tmp_path / "new" / "folder" / "split.json.gz"  # folders are created
    save_episodes(rich_episodes(), path)
    assert path.read_bytes()[4:8] == b"\0\0\0\0"  # gzip mtime 0: the same episodes give the same bytes
    bad = replace(rich_episodes()[0], geodesic_distance=float("nan"))
    with pytest.raises(ValueError, match="Out of range float values are not JSON compliant"):
        save_episodes([bad], tmp_path / "nan.json")
    assert not (tmp_path / "nan.json").exists()


def test_save_names_the_target_of_duplicate_ids(tmp_path: Path) -> None:
    episode = rich_episodes()[0]
    for save, name in ((save_episodes, "e.json"), (save_gt, "e_gt.json")):
        with pytest.raises(EpisodeFormatError) as caught:
            save([episode, episode], tmp_path / name)
        assert str(caught.value) == (
            f"{tmp_path / name}: episode #1 (episode_id '17'): field 'episode_id': expected ids unique in the file, "
            "episode #0 has the same id"
        )


def test_summary_text_of_nothing_and_of_one() -> None:
    assert format_summary("none.json", summarize_episodes([])) == (
        "file: none.json\nepisodes: 0\nscenes: 0\ngeodesic distance (m): not in the file\n"
        "instruction length (words): no episodes"
    )
    assert format_summary("x.json", summarize_episodes(rich_episodes()[1:2])) == (
        "file: x.json\nepisodes: 1\nscenes: 1\n  house/3  1\ngeodesic distance (m): not in the file\n"
        "instruction length (words): mean 7.0, median 7, 10th-90th percentile 7 - 7, range 7 - 7\n"
        "  R2R val_unseen for comparison: mean 26.1, median 24, 10th-90th percentile 14 - 41"
    )
