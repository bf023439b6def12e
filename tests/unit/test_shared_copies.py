"""The given test contract: tests/data equals the ``shared`` folder beside the checkout; where the tests look."""

from pathlib import Path

import pytest
from tests import shared_files
from tests.shared_files import COPY_DIR, shared_dir, shared_file


@pytest.mark.parametrize("name", ["metric_vectors.json", "r2r_vlnce_example.json"])
def test_the_copy_in_tests_data_equals_the_shared_contract(name):
    folder = shared_dir()
    if folder is None:
        pytest.skip("no shared folder beside this checkout: the tests use the copy in tests/data")
    assert (COPY_DIR / name).read_bytes() == (folder / name).read_bytes()


def _contract(folder: Path) -> Path:
    folder.mkdir(parents=True)
    (folder / "metric_vectors.json").write_text("[]")
    return folder


def test_an_unset_variable_never_means_the_working_folder(tmp_path, monkeypatch) -> None:
    monkeypatch.delenv("PLUGNAV_SHARED", raising=False)
    monkeypatch.chdir(_contract(tmp_path / "cwd"))
    monkeypatch.setattr(shared_files, "REPO", tmp_path / "clone" / "repo")  # nothing beside this one
    assert shared_dir() is None
    assert shared_file("metric_vectors.json") == COPY_DIR / "metric_vectors.json"
    monkeypatch.setenv("PLUGNAV_SHARED", "")
    assert shared_dir() is None


def test_the_folder_beside_the_repository(tmp_path, monkeypatch) -> None:
    monkeypatch.delenv("PLUGNAV_SHARED", raising=False)
    beside = _contract(tmp_path / "shared")
    monkeypatch.setattr(shared_files, "REPO", tmp_path / "repo")
    assert shared_dir() == beside
    assert shared_file("metric_vectors.json") == beside / "metric_vectors.json"
    assert shared_file("r2r_vlnce_example.json") == COPY_DIR / "r2r_vlnce_example.json"  # absent there: the copy


def test_the_variable_wins_and_a_wrong_one_fails_loudly(tmp_path, monkeypatch) -> None:
    _contract(tmp_path / "shared")
    monkeypatch.setattr(shared_files, "REPO", tmp_path / "repo")
    chosen = _contract(tmp_path / "elsewhere")
    monkeypatch.setenv("PLUGNAV_SHARED", str(chosen))
    assert shared_dir() == chosen
    monkeypatch.setenv("PLUGNAV_SHARED", str(tmp_path / "typo"))
    with pytest.raises(FileNotFoundError, match="PLUGNAV_SHARED"):
        shared_dir()
