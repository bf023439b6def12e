"""Every command pointed at the wrong folder: exit 2, one line, no traceback, and not one byte of it changed.

One table of commands that write a folder and one of commands that read one, run in-process against a folder of
every other kind (run, sweep, export, checkpoint, model, foreign files, a file, and older folders without
markers); then one table of the single cases (damaged shards, a resume with other settings, a damaged base,
no network, flags the command would ignore).
"""

from __future__ import annotations

import hashlib
import json
import shutil
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from plugnav.cli import main
from plugnav.folders import CHECKPOINT, MARKER, claim_output

pytestmark = [pytest.mark.miniworld, pytest.mark.hf, pytest.mark.slow]

SETS = ["--set", "agent.prompt=compact", "--set", "hf.min_pixels=3136", "--set", "hf.max_pixels=3136"]
SETS += ["--set", "spec.width=32", "--set", "spec.height=32"]
ONE = ["--episodes", "embedded:val_unseen:1"]
DAGGER = ["data", "export", "--episodes", "embedded:train:1", "--dagger-rate", "0.5", "--dagger-model"]


def tree_digest(path: Path) -> str:
    """Every path and every byte under ``path`` (a file: its bytes), as one hash."""
    digest = hashlib.sha256()
    if path.is_file():
        digest.update(path.read_bytes())
        return digest.hexdigest()
    for item in sorted(path.rglob("*")):
        digest.update(str(item.relative_to(path)).encode() + b"\0")
        if item.is_file():
            digest.update(item.read_bytes())
    return digest.hexdigest()


def run_refused(argv: list[str], capsys: pytest.CaptureFixture[str], *watched: Path) -> str:
    """Run ``plugnav ARGV`` in-process; assert exit 2, one error line, no traceback, ``watched`` unchanged."""
    before = [tree_digest(p) if p.exists() else None for p in watched]
    code = main(argv)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip() and not line.startswith("plugnav: warning:")]
    assert code == 2, f"exit {code}: {err[-2000:]}"
    assert len(lines) == 1 and lines[0].startswith("plugnav: error: "), err[-2000:]
    assert "Traceback" not in err and "plugnav: error: plugnav:" not in err
    assert [tree_digest(p) if p.exists() else None for p in watched] == before, "the folder was changed"
    return lines[0]


@pytest.fixture(scope="module")
def kinds(tiny_checkpoint: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A folder of every kind, made by the commands that make them (the adapter: its files as peft writes them)."""
    root = tmp_path_factory.mktemp("kinds")
    assert main(["eval", "--agent", "zero", *ONE, "--out", str(root / "run")]) == 0
    sweep = ["sweep", "--agent", "zero", "--grid", "run.max_steps=1,2", *ONE, "--out", str(root / "sweep")]
    assert main(sweep) == 0
    export = ["data", "export", "--episodes", "embedded:train:1", "--max-steps", "3", *SETS]
    assert main([*export, "--out", str(root / "export")]) == 0
    model = root / "model"
    shutil.copytree(tiny_checkpoint, model)
    adapter = root / "checkpoint"
    adapter.mkdir()
    (adapter / "adapter_config.json").write_text(json.dumps({"base_model_name_or_path": str(model), "r": 4}))
    (adapter / "adapter_model.safetensors").write_bytes(b"")
    claim_output(adapter, CHECKPOINT)
    (root / "foreign").mkdir()
    (root / "foreign" / "notes.txt").write_text("my notes")
    (root / "a_file.txt").write_text("my text")
    folders = {
        "run": root / "run",
        "sweep": root / "sweep",
        "export": root / "export",
        "checkpoint": adapter,
        "model": model,
        "foreign": root / "foreign",
        "file": root / "a_file.txt",
    }
    for kind in ("run", "sweep", "export", "model"):  # as written before folders held markers
        legacy = root / f"legacy-{kind}"
        shutil.copytree(folders[kind], legacy)
        (legacy / MARKER).unlink()
        folders[f"legacy-{kind}"] = legacy
    return folders


def _kind(name: str) -> str:
    return name.removeprefix("legacy-")


# Commands that write a folder: their own kind, and argv with OUT (and the folders they read).
WRITERS: dict[str, tuple[str, Callable[[dict[str, Path]], list[str]]]] = {
    "eval": ("run", lambda k: ["eval", "--agent", "zero", *ONE]),
    "merge": ("run", lambda k: ["merge", str(k["run"])]),
    "sweep": ("sweep", lambda k: ["sweep", "--agent", "zero,forward", "--max-steps", "3", *ONE]),
    "data export": ("export", lambda k: ["data", "export", "--episodes", "embedded:train:1", *SETS]),
    "train sft": ("checkpoint", lambda k: ["train", "sft", "--data", str(k["export"]), "--model", str(k["model"])]),
    "train merge": ("model", lambda k: ["train", "merge", "--adapter", str(k["checkpoint"])]),
    "vlm make-tiny": ("model", lambda k: ["vlm", "make-tiny"]),
}
FORCEABLE = ("data export", "train sft", "train merge", "vlm make-tiny")
TARGETS = ("run", "sweep", "export", "checkpoint", "model", "foreign", "file")
TARGETS += ("legacy-run", "legacy-sweep", "legacy-export", "legacy-model")


def _marks(first_wrong: bool, target: str, force: bool = False) -> tuple:
    """The default suite runs, per command, its first wrong kind and a file; ``make test-thorough`` all of them."""
    return () if (first_wrong or target == "file") and not force else (pytest.mark.thorough,)


OUTPUT_CASES = [
    pytest.param(
        command,
        target,
        force,
        id=f"{command}-{target}{'-force' if force else ''}",
        marks=_marks(target == next(t for t in TARGETS if _kind(t) != own), target, force),
    )
    for command, (own, _) in WRITERS.items()
    for target in TARGETS
    if _kind(target) != own
    for force in ((False, True) if command in FORCEABLE else (False,))
]


@pytest.mark.parametrize(("command", "target", "force"), OUTPUT_CASES)
def test_a_command_never_writes_into_a_folder_of_another_kind(
    command: str, target: str, force: bool, kinds: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    _, argv = WRITERS[command]
    out = kinds[target]
    line = run_refused([*argv(kinds), "--out", str(out), *(["--force"] if force else [])], capsys, out)
    if target == "file":
        assert "is a file, not a folder" in line
    elif target == "foreign":
        assert "holds files plugnav did not write (notes.txt)" in line
    else:
        assert f"is a plugnav {_kind(target)} folder" in line or "checkpoint folder" in line, line
    assert "refusing to write" in line or target == "file"


# Commands that read a folder: argv with IN, and the kinds they accept.
READERS: dict[str, tuple[tuple[str, ...], Callable[[Path, Path], list[str]]]] = {
    "eval --model": (
        ("checkpoint", "model"),
        lambda i, tmp: ["eval", "--agent", "vlm", "--vlm", "hf", "--model", str(i), *ONE, "--out", str(tmp / "r")],
    ),
    "data export --dagger-model": (
        ("checkpoint", "model"),
        lambda i, tmp: [*DAGGER, str(i), "--out", str(tmp / "d")],
    ),
    "train sft --model": (
        ("checkpoint", "model"),
        lambda i, tmp: (
            ["train", "sft", "--data", str(tmp.parent / "export"), "--model", str(i), "--out", str(tmp / "c")]
        ),
    ),
    "train sft --data": (
        ("export",),
        lambda i, tmp: [
            "train",
            "sft",
            "--data",
            str(i),
            "--model",
            str(tmp.parent / "model"),
            "--out",
            str(tmp / "c"),
        ],
    ),
    "train merge --adapter": (
        ("checkpoint",),
        lambda i, tmp: ["train", "merge", "--adapter", str(i), "--out", str(tmp / "m")],
    ),
    "report": (("run",), lambda i, tmp: ["report", str(i)]),
    "compare": (("run",), lambda i, tmp: ["compare", str(i)]),
    "export predictions": (("run",), lambda i, tmp: ["export", "predictions", str(i), "--out", str(tmp / "p.json")]),
    "merge": (("run",), lambda i, tmp: ["merge", str(i), "--out", str(tmp / "merged")]),
}
INPUT_CASES = [
    pytest.param(
        command,
        target,
        id=f"{command}-{target}",
        marks=_marks(target == next(t for t in TARGETS if _kind(t) not in accepted), target),
    )
    for command, (accepted, _) in READERS.items()
    for target in TARGETS
    if _kind(target) not in accepted
]


@pytest.mark.parametrize(("command", "target"), INPUT_CASES)
def test_a_folder_of_the_wrong_kind_is_named_as_what_it_is(
    command: str, target: str, kinds: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _, argv = READERS[command]
    scratch = kinds["run"].parent / f"scratch-{tmp_path.name}"
    scratch.mkdir()
    line = run_refused(argv(kinds[target], scratch), capsys, kinds[target])
    if target == "file":
        assert "is a file" in line
    elif target == "foreign":
        assert "holds files plugnav did not write" in line
    else:
        assert f"is a plugnav {_kind(target)} folder" in line or "checkpoint folder" in line, line
    assert ", not a" in line or target == "file", line
    shutil.rmtree(scratch)


def _damaged_copy(kinds: dict[str, Path], root: Path, name: str, damage: Callable[[Path], None]) -> Path:
    copy = root / name
    shutil.copytree(kinds["export"], copy)
    damage(next((copy / "data").glob("episode-*.parquet")))
    return copy


def _truncate(shard: Path) -> None:
    shard.write_bytes(shard.read_bytes()[: shard.stat().st_size // 2])


def _overwrite(shard: Path) -> None:
    shard.write_bytes(b"PAR1" + b"\0" * 64 + b"PAR1")


def _sft(kinds: dict[str, Path], tmp: Path, *extra: str, data: Path | None = None) -> list[str]:
    data = kinds["export"] if data is None else data
    return ["train", "sft", "--data", str(data), "--model", str(kinds["model"]), "--out", str(tmp / "c"), *extra]


SINGLE_CASES = {
    "truncated shard": (
        lambda k, t: _sft(k, t, data=_damaged_copy(k, t, "cut", _truncate)),
        "was changed or truncated after the export wrote it",
    ),
    "overwritten shard": (
        lambda k, t: _sft(k, t, data=_damaged_copy(k, t, "over", _overwrite)),
        "was changed or truncated after the export wrote it",
    ),
    "deleted shard": (
        lambda k, t: _sft(k, t, data=_damaged_copy(k, t, "gone", Path.unlink)),
        "shard(s) the manifest lists are missing",
    ),
    "sft --lora-rank 100000": (
        lambda k, t: _sft(k, t, "--lora-rank", "100000"),
        "argument --lora-rank: must be between 0 and 65536; got 100000",
    ),
    "sft --lora-rank above the width": (
        lambda k, t: _sft(k, t, "--lora-rank", "65"),
        "--lora-rank must be at most the model's width (64); got 65",
    ),
    "sft --batch-size beyond memory": (
        lambda k, t: _sft(k, t, "--batch-size", "4096"),
        "GiB free. Lower --batch-size",
    ),
    "sft --model that does not exist": (
        lambda k, t: ["train", "sft", "--data", str(k["export"]), "--model", str(t / "nope"), "--out", str(t / "c")],
        "nope does not exist; pass a checkpoint folder or a hub id",
    ),
    "--agent waypoints-oracle --strategy seed": (
        lambda k, t: ["eval", "--agent", "waypoints-oracle", "--strategy", "seed", *ONE, "--out", str(t / "r")],
        "--strategy: only used with --agent vlm; this run's agent is waypoints-oracle",
    ),
    "episodes build --language without rxr": (
        lambda k, t: ["episodes", "build", "--language", "hi-IN", "--out", str(t / "e.json")],
        "--language hi-IN: only used with --layout rxr",
    ),
    "--grid a renamed key": (
        lambda k, t: ["sweep", "--grid", "vlm.min_pixels=1,2", "--out", str(t / "s")],
        "plugnav: error: --grid: 'vlm.min_pixels' is now 'hf.min_pixels'",
    ),
    "--grid a bad value": (
        lambda k, t: ["sweep", "--grid", "agent.frames=1,x", "--agent", "vlm", "--out", str(t / "s")],
        "plugnav: error: --grid: 'agent.frames' must be an integer",
    ),
    "data export --base-url": (
        lambda k, t: ["data", "export", "--episodes", "embedded:train:1", "--base-url", "http://h:1", "--out", str(t)],
        "plugnav: error: unrecognized arguments: --base-url http://h:1",
    ),
}


@pytest.mark.parametrize("case", sorted(SINGLE_CASES))
def test_each_case_is_one_line(
    case: str, kinds: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv, expected = SINGLE_CASES[case]
    args = argv(kinds, tmp_path)
    line = run_refused(args, capsys, *(Path(a) for a in args if a.startswith(str(tmp_path)) and Path(a).exists()))
    assert expected in line, line


def _resumable(kinds: dict[str, Path], out: Path, rank: int) -> Path:
    """A checkpoint folder as `train sft --lora-rank RANK` leaves it when killed after its first save."""
    from plugnav.train.export import read_manifest
    from plugnav.train.sft import RESUME_KEYS, SFTSettings, resume_settings

    settings = SFTSettings(data=str(kinds["export"]), model=str(kinds["model"]), out=str(out), lora_rank=rank)
    claim_output(
        out, CHECKPOINT, settings=resume_settings(settings, read_manifest(kinds["export"])), compare=RESUME_KEYS
    )
    (out / "checkpoints" / "checkpoint-2").mkdir(parents=True)
    (out / "checkpoints" / "checkpoint-2" / "adapter_model.safetensors").write_bytes(b"weights")
    return out


def test_a_resume_with_another_rank_or_other_data_names_the_setting(
    kinds: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = _resumable(kinds, tmp_path / "c", rank=4)
    base = ["train", "sft", "--model", str(kinds["model"]), "--out", str(out)]
    line = run_refused([*base, "--data", str(kinds["export"]), "--lora-rank", "8"], capsys, out, kinds["export"])
    assert "lora_rank: 4 in the folder, 8 now" in line
    line = run_refused([*base, "--data", str(kinds["legacy-export"]), "--lora-rank", "4"], capsys, out)
    assert "data: " in line and "legacy-export" in line


def test_merging_an_adapter_whose_base_is_damaged_is_one_line(
    kinds: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    base = tmp_path / "base"
    shutil.copytree(kinds["model"], base)
    (base / "config.json").write_text('{"model_type": "qwen2_5_vl", ')  # cut short
    adapter = tmp_path / "adapter"
    shutil.copytree(kinds["checkpoint"], adapter)
    (adapter / "adapter_config.json").write_text(json.dumps({"base_model_name_or_path": str(base), "r": 4}))
    line = run_refused(
        ["train", "merge", "--adapter", str(adapter), "--out", str(tmp_path / "m")], capsys, adapter, base
    )
    assert "its base model" in line and "not valid JSON" in line


OFFLINE_COMMANDS = {
    "eval": lambda k, t, m: ["eval", "--agent", "vlm", "--vlm", "hf", "--model", m, *ONE, "--out", str(t / "r")],
    "data export": lambda k, t, m: [*DAGGER, m, "--out", str(t / "d")],
    "train sft": lambda k, t, m: ["train", "sft", "--data", str(k["export"]), "--model", m, "--out", str(t / "c")],
}


@pytest.mark.parametrize("offline_flag", [True, False], ids=["HF_HUB_OFFLINE", "no-network"])
@pytest.mark.parametrize("command", sorted(OFFLINE_COMMANDS))
def test_an_uncached_hub_id_without_network_is_one_line_within_10_s(
    command: str,
    offline_flag: bool,
    kinds: dict[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from huggingface_hub import constants

    monkeypatch.setattr(constants, "HF_HUB_OFFLINE", offline_flag)
    monkeypatch.setattr(constants, "ENDPOINT", "http://127.0.0.1:9")  # the discard port: nothing answers
    started = time.monotonic()
    line = run_refused(OFFLINE_COMMANDS[command](kinds, tmp_path, "plugnav-test/not-cached-anywhere"), capsys)
    assert time.monotonic() - started < 10.0
    assert "is not in the local Hugging Face cache" in line
    assert ("HF_HUB_OFFLINE is set" in line) == offline_flag
