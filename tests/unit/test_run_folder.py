"""The run folder: config.json, reading and repairing episodes.jsonl, dropping errors, the lock, frames, maps."""

from __future__ import annotations

import json
import os
import re
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from tests.old_configs import save_with_old_key_names

from plugnav import __version__
from plugnav.config import Config, RunConfig, apply_overrides
from plugnav.core import TopDownMap
from plugnav.errors import ConfigError, PlugnavError
from plugnav.eval.run_folder import (
    CONFIG_FILE,
    EPISODES_FILE,
    EXECUTION_KEYS,
    LOCK_FILE,
    RecordWriter,
    RunLock,
    clear_frames,
    config_document,
    drop_error_records,
    drop_records,
    frames_dir,
    load_episode_map,
    load_run_config,
    make_run_dir,
    prepare_run_folder,
    read_config_document,
    read_records,
    safe_name,
    save_episode_map,
    scrub_secrets,
)
from plugnav.scoring.records import EpisodeRecord


def _record(episode_id: str, end_reason: str = "stopped") -> EpisodeRecord:
    return EpisodeRecord(episode_id, "house/1", "go", (0.0, 0.0, -1.0), end_reason, end_reason == "stopped", 1)


def _lines(*records: EpisodeRecord) -> str:
    return "".join(r.to_json() + "\n" for r in records)


# --- config.json -----------------------------------------------------------------------------------


def test_config_document_fields(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sys, "argv", ["plugnav", "eval", "--base-url", "http://u:pw@h/v1"])
    document = config_document(Config(), None)  # no command given: the process's own
    assert set(document) == {"label", "plugnav_version", "command", "created_at", "config"}
    assert document["label"] == "" and document["plugnav_version"] == __version__
    assert document["command"] == ["plugnav", "eval", "--base-url", "http://<redacted>@h/v1"]
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d[+-]\d{4}", document["created_at"])
    assert config_document(Config(), ["x"], label="mine")["command"] == ["x"]


def test_prepare_writes_a_readable_config_in_new_folders(tmp_path: Path) -> None:
    run_dir = tmp_path / "runs" / "a"  # parents are created
    prepare_run_folder(run_dir, Config(run=RunConfig(max_steps=9)), ["plugnav", "eval"], label="café run")
    text = (run_dir / CONFIG_FILE).read_text(encoding="utf-8")
    assert '"label": "café run"' in text  # indented, non-ASCII kept as it is
    assert text.startswith('{\n  "label"') and text.endswith("}\n")
    document = read_config_document(run_dir)
    assert document["command"] == ["plugnav", "eval"] and document["label"] == "café run"
    assert load_run_config(run_dir).run.max_steps == 9


def test_an_empty_episodes_file_holds_no_run(tmp_path: Path) -> None:
    prepare_run_folder(tmp_path, Config(run=RunConfig(max_steps=9)))
    (tmp_path / EPISODES_FILE).write_text("")  # created by a writer that never appended
    prepare_run_folder(tmp_path, Config(run=RunConfig(max_steps=10)))
    assert load_run_config(tmp_path).run.max_steps == 10


def test_every_differing_key_is_named(tmp_path: Path) -> None:
    prepare_run_folder(tmp_path, Config(run=RunConfig(max_steps=9, limit=2)))
    (tmp_path / EPISODES_FILE).write_text(_lines(_record("a")))
    with pytest.raises(ConfigError) as caught:
        prepare_run_folder(tmp_path, Config(run=RunConfig(max_steps=10, limit=1)))  # a smaller limit is no extension
    assert str(caught.value) == (
        f"{tmp_path / CONFIG_FILE}: this run folder was made with a different configuration, so it cannot be "
        "resumed (2 key(s) differ: run.limit: 2 in the folder, 1 now; run.max_steps: 9 in the folder, 10 now). "
        "Use another --out folder, or the folder's settings."
    )


OTHER_EXECUTION = {
    "run.episode_ids": "a",
    "run.max_consecutive_errors": "7",
    "run.executor": "ray",
    "ray.address": "auto",
    "ray.workers": "3",
    "ray.actor_cpus": "2",
    "ray.actor_gpus": "1",
    "ray.episode_retries": "2",
    "run.batch": "4",
    "run.retry_errors": "true",
    "sim.workers": "2",
    "sim.render": "on",
}


def test_a_run_resumes_however_its_episodes_are_executed(tmp_path: Path) -> None:
    assert set(OTHER_EXECUTION) == set(EXECUTION_KEYS)
    first = Config()
    prepare_run_folder(tmp_path, first)
    (tmp_path / EPISODES_FILE).write_text(_lines(_record("a")))
    prepare_run_folder(tmp_path, apply_overrides(first, OTHER_EXECUTION))
    assert load_run_config(tmp_path) == first  # config.json keeps the first session's values


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "cannot read the run's configuration (No such file or directory); not a run folder?"),
        ('{"config": [1]}', "expected an object with a 'config' section"),
        ('{"label": "x"}', "expected an object with a 'config' section"),
        ("[1]", "expected an object with a 'config' section"),
    ],
)
def test_a_bad_config_json_says_why(tmp_path: Path, content: str | None, message: str) -> None:
    if content is not None:
        (tmp_path / CONFIG_FILE).write_text(content)
    with pytest.raises(PlugnavError) as caught:
        read_config_document(tmp_path)
    assert str(caught.value) == f"{tmp_path / CONFIG_FILE}: {message}"


def test_config_json_that_is_not_json(tmp_path: Path) -> None:
    (tmp_path / CONFIG_FILE).write_text("{oops")
    with pytest.raises(PlugnavError) as caught:
        read_config_document(tmp_path)
    assert str(caught.value).startswith(f"{tmp_path / CONFIG_FILE}: not valid JSON (")


def test_a_bad_value_in_config_json_names_the_file(tmp_path: Path) -> None:
    (tmp_path / CONFIG_FILE).write_text(json.dumps({"config": {"run": {"max_steps": "x"}}}))
    with pytest.raises(ConfigError) as caught:
        load_run_config(tmp_path)
    assert str(caught.value) == f"{tmp_path / CONFIG_FILE}: 'run.max_steps' must be an integer; got 'x'"


def test_secrets_in_lists_and_urls() -> None:
    scrubbed = scrub_secrets(["https://bob:pw@host/v1", {"hf_token": "t", "token": ""}, 3])
    assert scrubbed == ["https://<redacted>@host/v1", {"hf_token": "<redacted>", "token": ""}, 3]


def test_make_run_dir_creates_the_folder_or_says_why_not(tmp_path: Path) -> None:
    assert make_run_dir(tmp_path / "a" / "b") == tmp_path / "a" / "b"
    assert (tmp_path / "a" / "b").is_dir()
    assert make_run_dir(str(tmp_path / "a" / "b")) == tmp_path / "a" / "b"  # an existing folder is fine
    for path, message in (
        ("  ", "--out: the run folder's path is empty"),
        (tmp_path / "file", f"--out {tmp_path / 'file'}: is a file, not a folder; give a folder for the run"),
        (tmp_path / "file" / "x", f"--out {tmp_path / 'file' / 'x'}: cannot create the run folder (Not a directory)"),
    ):
        (tmp_path / "file").write_text("")
        with pytest.raises(PlugnavError) as caught:
            make_run_dir(path)
        assert str(caught.value) == message


def test_make_run_dir_refuses_a_folder_it_cannot_write(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    asked: list[int] = []

    def no_write(path: object, mode: int) -> bool:  # as for a user without write permission (root always has it)
        asked.append(mode)
        return False

    monkeypatch.setattr(os, "access", no_write)
    with pytest.raises(PlugnavError) as caught:
        make_run_dir(tmp_path)
    assert str(caught.value) == f"--out {tmp_path}: the folder is not writable"
    assert asked == [os.W_OK | os.X_OK]


# --- episodes.jsonl ------------------------------------------------------------------------------


def test_an_intact_file_is_read_and_not_rewritten(tmp_path: Path) -> None:
    path = tmp_path / EPISODES_FILE
    path.write_text(_lines(_record("a"), _record("b")))
    inode = path.stat().st_ino
    assert [r.episode_id for r in read_records(tmp_path, repair=True)] == ["a", "b"]
    assert path.stat().st_ino == inode  # repairing replaces the file: an intact one is left alone
    assert not (tmp_path / LOCK_FILE).exists()


def test_blank_lines_are_skipped_and_kept_by_a_repair(tmp_path: Path) -> None:
    path = tmp_path / EPISODES_FILE
    intact = _record("a").to_json() + "\n\n" + _record("b").to_json() + "\n"
    path.write_text(intact + _record("c").to_json()[:40])
    assert [r.episode_id for r in read_records(tmp_path, repair=True)] == ["a", "b"]
    assert path.read_text() == intact


def test_a_broken_last_line_with_its_newline_is_dropped_too(tmp_path: Path) -> None:
    path = tmp_path / EPISODES_FILE
    path.write_text(_lines(_record("a")) + '{"episode_id": "b", "sce\n')
    assert [r.episode_id for r in read_records(tmp_path)] == ["a"]
    assert [r.episode_id for r in read_records(tmp_path, repair=True)] == ["a"]
    assert path.read_text() == _lines(_record("a"))


def test_duplicates_are_named_up_to_twenty(tmp_path: Path) -> None:
    ids = [f"e{i:02d}" for i in range(21)]
    (tmp_path / EPISODES_FILE).write_text(_lines(*(_record(i) for i in ids + ids)))
    with pytest.raises(PlugnavError) as caught:
        read_records(tmp_path)
    shown = ", ".join(ids[:20])
    assert str(caught.value) == f"{tmp_path / EPISODES_FILE}: episode id(s) recorded more than once: {shown}"


def test_drop_error_records_keeps_the_rest_in_order(tmp_path: Path) -> None:
    path = tmp_path / EPISODES_FILE
    path.write_text(_lines(_record("a"), _record("b", "error"), _record("c"), _record("d", "error")) + '{"cut')
    assert drop_error_records(tmp_path) == ["b", "d"]
    assert path.read_text() == _lines(_record("a"), _record("c"))


def test_drop_error_records_without_errors_changes_nothing(tmp_path: Path) -> None:
    assert drop_error_records(tmp_path) == []  # no file yet
    path = tmp_path / EPISODES_FILE
    path.write_text(_lines(_record("a")))
    inode = path.stat().st_ino
    assert drop_error_records(tmp_path) == []
    assert path.stat().st_ino == inode


# --- the lock ------------------------------------------------------------------------------------


def test_the_lock_file_and_the_message_of_a_held_lock(tmp_path: Path) -> None:
    previous = os.umask(0o022)
    try:
        lock = RunLock(tmp_path)
    finally:
        os.umask(previous)
    assert (tmp_path / LOCK_FILE).stat().st_mode & 0o777 == 0o644
    with pytest.raises(PlugnavError) as caught:
        RunLock(tmp_path)
    assert str(caught.value) == (
        f"{tmp_path}: another plugnav process is writing this run folder ({tmp_path / LOCK_FILE} is locked); "
        "wait for it to finish or stop it"
    )
    lock.release()
    lock.release()  # twice is harmless
    RunLock(tmp_path).release()


def test_without_fcntl_there_is_no_lock(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "fcntl", None)  # `import fcntl` raises ImportError, as on Windows
    first, second = RunLock(tmp_path), RunLock(tmp_path)
    first.release()
    second.release()
    assert not (tmp_path / LOCK_FILE).exists()


# --- frames and maps -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "name"), [("Ep-A.1_b", "Ep-A.1_b"), ("X1", "X1"), ("..hidden", "hidden"), ("a/b c", "a_b_c")]
)
def test_safe_name_keeps_what_a_file_name_may_hold(text: str, name: str) -> None:
    assert safe_name(text) == name


def test_frames_of_an_episode_are_cleared(tmp_path: Path) -> None:
    folder = frames_dir(tmp_path, "mp3d/a b")
    assert folder == tmp_path / "frames" / "mp3d_a_b"
    folder.mkdir(parents=True)
    (folder / "0.jpg").write_bytes(b"jpeg")
    clear_frames(tmp_path, "mp3d/a b")
    assert not folder.exists() and (tmp_path / "frames").is_dir()
    clear_frames(tmp_path, "never-run")  # nothing there: fine


def test_a_map_is_saved_and_read_back(tmp_path: Path) -> None:
    image = np.zeros((4, 6, 3), np.uint8)
    image[1, 2] = (10, 200, 30)
    top_down = TopDownMap(image, 12.5, -3.25, 4.5, (1, 2, 3))
    save_episode_map(tmp_path, "ep/1", top_down)
    assert sorted(p.name for p in (tmp_path / "maps").iterdir()) == ["ep_1.json", "ep_1.png"]
    again = load_episode_map(tmp_path, "ep/1")
    assert again is not None
    assert (again.scale, again.origin_x, again.origin_z, again.path_color) == (12.5, -3.25, 4.5, (1, 2, 3))
    assert again.image.shape == (4, 6, 3) and (again.image == image).all()


def test_a_map_without_a_colour_gets_the_default(tmp_path: Path) -> None:
    save_episode_map(tmp_path, "e", TopDownMap(np.zeros((2, 2, 3), np.uint8), 1.0, 0.0, 0.0))
    transform = tmp_path / "maps" / "e.json"
    transform.write_text(json.dumps({k: v for k, v in json.loads(transform.read_text()).items() if k != "path_color"}))
    again = load_episode_map(tmp_path, "e")
    assert again is not None and again.path_color == TopDownMap.path_color


@pytest.mark.parametrize("damage", ["no json", "bad json", "no scale", "no png"])
def test_a_missing_or_broken_map_is_none(tmp_path: Path, damage: str) -> None:
    save_episode_map(tmp_path, "e", TopDownMap(np.zeros((2, 2, 3), np.uint8), 1.0, 0.0, 0.0))
    transform = tmp_path / "maps" / "e.json"
    if damage == "no json":
        transform.unlink()
    elif damage == "bad json":
        transform.write_text("{oops")
    elif damage == "no scale":
        transform.write_text(json.dumps({"origin_x": 0.0, "origin_z": 0.0}))
    else:
        (tmp_path / "maps" / "e.png").unlink()
    assert load_episode_map(tmp_path, "e") is None
    assert load_episode_map(tmp_path, "other") is None


# --- a caller that holds the folder's lock -------------------------------------------------------


def test_a_caller_holding_the_lock_can_repair_drop_and_append(tmp_path: Path) -> None:
    path = tmp_path / EPISODES_FILE
    path.write_text(_lines(_record("a")) + '{"cut')
    lock = RunLock(tmp_path)
    try:
        assert [r.episode_id for r in read_records(tmp_path, repair=True, lock=lock)] == ["a"]
        path.write_text(_lines(_record("a"), _record("b", "error")) + '{"cut')
        assert drop_error_records(tmp_path, lock=lock) == ["b"]
        with RecordWriter(tmp_path, lock=lock) as writer:
            writer.append(_record("c"))
    finally:
        lock.release()
    assert path.read_text() == _lines(_record("a"), _record("c"))


def test_dropping_no_errors_still_repairs_a_cut_line(tmp_path: Path) -> None:
    path = tmp_path / EPISODES_FILE
    path.write_text(_lines(_record("a")) + '{"cut')
    assert drop_error_records(tmp_path) == []
    assert path.read_text() == _lines(_record("a"))


def test_a_lock_file_removed_while_it_was_taken_is_taken_again(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import fcntl

    real_flock = fcntl.flock
    calls: list[int] = []

    def racing_flock(fd: int, operation: int) -> None:
        real_flock(fd, operation)
        if not calls:  # the previous holder released and removed run.lock just after we opened it
            (tmp_path / LOCK_FILE).unlink()
        calls.append(fd)

    monkeypatch.setattr(fcntl, "flock", racing_flock)
    lock = RunLock(tmp_path)
    assert len(calls) == 2 and (tmp_path / LOCK_FILE).exists()
    monkeypatch.setattr(fcntl, "flock", real_flock)
    with pytest.raises(PlugnavError, match="another plugnav process"):
        RunLock(tmp_path)  # the lock is on the file that is there
    (tmp_path / LOCK_FILE).unlink()  # someone removed it by hand: releasing still works
    lock.release()


def test_config_json_with_old_key_names_is_read(tmp_path: Path) -> None:
    prepare_run_folder(tmp_path, Config(run=RunConfig(max_steps=9)))
    assert read_config_document(tmp_path)["label"] == ""  # no label given
    save_with_old_key_names(tmp_path)
    assert load_run_config(tmp_path).run.max_steps == 9


def test_maps_go_into_new_folders_and_existing_ones(tmp_path: Path) -> None:
    run_dir = tmp_path / "not" / "yet"
    for episode_id in ("a", "b"):
        save_episode_map(run_dir, episode_id, TopDownMap(np.zeros((2, 2, 3), np.uint8), 1.0, 0.0, 0.0))
    assert sorted(p.name for p in (run_dir / "maps").iterdir()) == ["a.json", "a.png", "b.json", "b.png"]


def test_a_map_saved_with_transparency_is_read_as_rgb(tmp_path: Path) -> None:
    save_episode_map(tmp_path, "e", TopDownMap(np.zeros((2, 2, 3), np.uint8), 1.0, 0.0, 0.0))
    Image.fromarray(np.full((2, 3, 4), 200, np.uint8), "RGBA").save(tmp_path / "maps" / "e.png")
    again = load_episode_map(tmp_path, "e")
    assert again is not None and again.image.shape == (2, 3, 3)


def test_drop_records_drops_the_chosen_ones_and_repairs_under_a_held_lock(tmp_path: Path) -> None:
    path = tmp_path / EPISODES_FILE
    path.write_text(_lines(_record("a"), _record("b")) + '{"cut')
    lock = RunLock(tmp_path)
    try:
        assert drop_records(tmp_path, {"x"}, lock=lock) == []  # none of them there: only the repair
        assert path.read_text() == _lines(_record("a"), _record("b"))
        assert drop_records(tmp_path, {"a", "x"}, lock=lock) == ["a"]
    finally:
        lock.release()
    assert path.read_text() == _lines(_record("b"))


def test_a_config_with_the_old_key_names_still_loads(tmp_path: Path) -> None:
    prepare_run_folder(tmp_path, Config(run=RunConfig(max_steps=9)))
    save_with_old_key_names(tmp_path)
    assert load_run_config(tmp_path).run.max_steps == 9


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda path: None, "does not exist; expected a run folder"),
        (lambda path: path.write_text("x"), "is a file, not a run folder"),
    ],
    ids=["missing", "file"],
)
def test_what_is_not_a_run_folder_is_named_before_its_config_is_read(tmp_path: Path, make, message: str) -> None:
    path = tmp_path / "run"
    make(path)
    with pytest.raises(PlugnavError) as caught:
        read_config_document(path)
    assert str(caught.value) == f"{path}: {message}"
