"""Folder kinds: recognised from markers and from the files of folders written before markers existed."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from plugnav.errors import PlugnavError
from plugnav.folders import (
    CHECKPOINT,
    EMPTY,
    EXPORT,
    FILE,
    FOREIGN,
    MARKER,
    MISSING,
    MODEL,
    RUN,
    SWEEP,
    check_input,
    claim_output,
    claim_output_file,
    folder_kind,
    read_marker,
)

# The files each kind held before plugnav wrote markers.
LEGACY = {
    RUN: {"config.json": json.dumps({"config": {"run": {}}}), "episodes.jsonl": ""},
    SWEEP: {"sweep.json": "{}", "report.html": ""},
    EXPORT: {"plugnav_export.json": "{}", "README.md": ""},
    CHECKPOINT: {"adapter_config.json": "{}", "adapter_model.safetensors": ""},
    MODEL: {"config.json": json.dumps({"model_type": "qwen2_5_vl"}), "model.safetensors": ""},
}


def _make(folder: Path, files: dict[str, str]) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (folder / name).write_text(text)
    return folder


@pytest.mark.parametrize("kind", sorted(LEGACY))
def test_a_folder_without_a_marker_is_known_by_its_files(tmp_path: Path, kind: str) -> None:
    assert folder_kind(_make(tmp_path / kind, LEGACY[kind])) == kind


def test_what_is_not_a_plugnav_folder(tmp_path: Path) -> None:
    (tmp_path / "f").write_text("x")
    assert folder_kind(tmp_path / "nothing") == MISSING
    assert folder_kind(tmp_path / "f") == FILE
    assert folder_kind(_make(tmp_path / "e", {})) == EMPTY
    assert folder_kind(_make(tmp_path / "m", {MARKER: json.dumps({"kind": RUN})})) == EMPTY  # a failed start
    assert folder_kind(_make(tmp_path / "o", {"notes.txt": "mine"})) == FOREIGN
    assert folder_kind(_make(tmp_path / "c", {"config.json": "{}"})) == FOREIGN  # neither a run nor a model


def test_a_merged_model_and_a_fine_tuned_checkpoint_differ_by_their_note(tmp_path: Path) -> None:
    weights = {"config.json": json.dumps({"model_type": "qwen2_5_vl"}), "model.safetensors": ""}
    merged = _make(tmp_path / "merged", {**weights, "plugnav_checkpoint.json": json.dumps({"kind": "merged"})})
    full = _make(tmp_path / "full", {**weights, "plugnav_checkpoint.json": json.dumps({"kind": "full"})})
    assert (folder_kind(merged), folder_kind(full)) == (MODEL, CHECKPOINT)


def test_claim_marks_a_new_folder_and_resumes_its_own_kind(tmp_path: Path) -> None:
    out = claim_output(tmp_path / "a" / "run", RUN)
    assert read_marker(out)["kind"] == RUN  # type: ignore[index]
    (out / "episodes.jsonl").write_text("")
    assert claim_output(out, RUN) == out
    assert (out / "episodes.jsonl").exists()


@pytest.mark.parametrize("kind", sorted(LEGACY))
@pytest.mark.parametrize("wanted", sorted(LEGACY))
def test_claim_refuses_every_other_kind_and_changes_nothing(tmp_path: Path, kind: str, wanted: str) -> None:
    if kind == wanted:
        return
    folder = _make(tmp_path / "x", LEGACY[kind])
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    for force in (False, True):
        with pytest.raises(PlugnavError, match=r"refusing to write .* into it") as caught:
            claim_output(folder, wanted, force=force)
        assert "\n" not in str(caught.value)
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before


def test_force_replaces_only_the_commands_own_kind(tmp_path: Path) -> None:
    folder = claim_output(tmp_path / "m", MODEL)
    (folder / "model.safetensors").write_text("old")
    with pytest.raises(PlugnavError, match="already holds a model; pass --force to replace it"):
        claim_output(folder, MODEL, resumable=False)
    claim_output(folder, MODEL, force=True, resumable=False)
    assert sorted(p.name for p in folder.iterdir()) == [MARKER]
    foreign = _make(tmp_path / "o", {"notes.txt": "mine"})
    with pytest.raises(PlugnavError, match=r"holds files plugnav did not write \(notes.txt\).*--force replaces only"):
        claim_output(foreign, MODEL, force=True)
    assert (foreign / "notes.txt").read_text() == "mine"


def test_a_resume_with_other_settings_names_each_difference(tmp_path: Path) -> None:
    out = claim_output(tmp_path / "c", CHECKPOINT, settings={"lora_rank": 8, "seed": 0})
    (out / "checkpoints").mkdir()
    claim_output(out, CHECKPOINT, settings={"lora_rank": 8, "seed": 0})
    with pytest.raises(PlugnavError, match="other settings \\(lora_rank: 8 in the folder, 4 now\\)"):
        claim_output(out, CHECKPOINT, settings={"lora_rank": 4, "seed": 0})


def test_check_input_names_what_the_folder_is(tmp_path: Path) -> None:
    run = _make(tmp_path / "run", LEGACY[RUN])
    with pytest.raises(PlugnavError, match=r"--model .*run: is a plugnav run folder, not a model"):
        check_input(run, (MODEL,), flag="--model")
    with pytest.raises(PlugnavError, match="does not exist; expected an export folder"):
        check_input(tmp_path / "none", (EXPORT,), flag="--data")
    assert check_input(run, (RUN,)) == RUN


def test_an_output_file_is_never_replaced_inside_a_plugnav_folder(tmp_path: Path) -> None:
    run = _make(tmp_path / "run", LEGACY[RUN])
    with pytest.raises(PlugnavError, match=r"is a plugnav run folder; refusing to replace its config\.json"):
        claim_output_file(run / "config.json", force=True)
    assert claim_output_file(run / "predictions.json", force=False) == run / "predictions.json"
    assert claim_output_file(tmp_path / "new" / "deeper" / "m.png", force=False).parent.is_dir()  # parents made
    (tmp_path / "m.png").write_text("")
    with pytest.raises(PlugnavError, match="exists; pass --force"):
        claim_output_file(tmp_path / "m.png", force=False)
    assert claim_output_file(tmp_path / "m.png", force=True) == tmp_path / "m.png"
