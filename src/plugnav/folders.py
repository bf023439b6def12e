"""What kind of folder a path is, and whether a command may write into it or read it.

Every folder plugnav writes holds a small marker, ``plugnav_folder.json`` (its kind, the plugnav version, and
for some kinds the settings a resume must repeat). Folders written before the markers existed are recognised
from their files. :func:`claim_output` is the one gate for a command's output folder, :func:`check_input` for
a folder a command reads, :func:`claim_output_file` for a command that writes one file.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from plugnav.errors import PlugnavError

MARKER = "plugnav_folder.json"

RUN = "run"
SWEEP = "sweep"
EXPORT = "export"
CHECKPOINT = "checkpoint"  # what `train sft` writes: a LoRA adapter or a fully fine-tuned model
MODEL = "model"  # a loadable checkpoint: `vlm make-tiny`, `train merge`, any save_pretrained folder
KINDS = (RUN, SWEEP, EXPORT, CHECKPOINT, MODEL)

# Not plugnav kinds: what else a path can be.
MISSING = "missing"
FILE = "file"
EMPTY = "empty"
FOREIGN = "foreign"  # a non-empty folder plugnav did not write

DESCRIPTIONS = {
    RUN: "a plugnav run folder",
    SWEEP: "a plugnav sweep folder",
    EXPORT: "a plugnav export folder",
    CHECKPOINT: "a fine-tuned checkpoint folder (plugnav train sft)",
    MODEL: "a model checkpoint folder",
    FOREIGN: "a folder of files plugnav did not write",
    FILE: "a file",
}
WANTED = {  # what a command asks for, in a refusal's "not ..."
    RUN: "a run folder",
    SWEEP: "a sweep folder",
    EXPORT: "an export folder (plugnav data export)",
    CHECKPOINT: "a fine-tuned checkpoint (plugnav train sft)",
    MODEL: "a model",
}
NOUNS = {RUN: "a run", SWEEP: "a sweep", EXPORT: "an export", CHECKPOINT: "a checkpoint", MODEL: "a model"}


def _json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def read_json_file(
    path: Path, *, unreadable: str, error: type[PlugnavError] = PlugnavError, where: str = "", damaged: str = ""
) -> Any:
    """The JSON document at ``path``, or one line saying why not.

    Args:
        unreadable: the message when the file cannot be read; ``{reason}`` in it becomes the system's reason.
        error: the exception raised.
        where: what leads the not-valid-JSON message (default: the path).
        damaged: what follows it (``"; the checkpoint is damaged"``).
    """
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise error(unreadable.replace("{reason}", str(exc.strerror or exc))) from None
    except ValueError as exc:
        raise error(f"{where or path}: not valid JSON ({exc}){damaged}") from None


def read_marker(folder: str | Path) -> dict[str, Any] | None:
    """The folder's marker, or ``None`` when it has none (or an unreadable one)."""
    data = _json(Path(folder) / MARKER)
    return data if isinstance(data, dict) and data.get("kind") in KINDS else None


def _kind_from_files(path: Path, names: set[str]) -> str:
    """The kind of a folder without a marker, from the files plugnav and save_pretrained write."""
    if "sweep.json" in names:
        return SWEEP
    if "plugnav_export.json" in names:
        return EXPORT
    config = _json(path / "config.json") if "config.json" in names else None
    if isinstance(config, dict) and ("episodes.jsonl" in names or isinstance(config.get("config"), dict)):
        return RUN
    if "adapter_config.json" in names:
        return CHECKPOINT
    note = _json(path / "plugnav_checkpoint.json") if "plugnav_checkpoint.json" in names else None
    if isinstance(note, dict):
        return MODEL if note.get("kind") == "merged" else CHECKPOINT
    if isinstance(config, dict) and "model_type" in config:
        return MODEL
    if "config.json" in names and config is None and any(n.endswith((".safetensors", ".bin")) for n in names):
        return MODEL  # weights beside a damaged config.json: a damaged model, which the model checks name
    if "checkpoints" in names and (path / "checkpoints").is_dir():
        return CHECKPOINT  # a `train sft` killed before its first save
    return FOREIGN


def folder_kind(path: str | Path) -> str:
    """One of :data:`KINDS`, or ``missing``, ``file``, ``empty`` (nothing, or only a marker) or ``foreign``."""
    path = Path(path).expanduser()
    if not path.exists():
        return MISSING
    if not path.is_dir():
        return FILE
    try:
        names = {entry.name for entry in path.iterdir()}
    except OSError as exc:
        raise PlugnavError(f"{path}: cannot list the folder ({exc.strerror})") from None
    marker = read_marker(path) if MARKER in names else None
    if not names - {MARKER}:
        return EMPTY  # a command that failed before writing anything left at most its marker
    if marker is not None:
        return str(marker["kind"])
    return _kind_from_files(path, names)


def describe(path: str | Path, kind: str | None = None) -> str:
    """``"is a plugnav run folder"``-style words for what ``path`` holds."""
    kind = folder_kind(path) if kind is None else kind
    if kind == FOREIGN:
        shown = sorted(p.name for p in Path(path).iterdir())
        more = f", … ({len(shown)} entries)" if len(shown) > 3 else ""
        return f"holds files plugnav did not write ({', '.join(shown[:3])}{more})"
    return f"is {DESCRIPTIONS.get(kind, kind)}"


def write_marker(folder: str | Path, kind: str, settings: Mapping[str, Any] | None = None) -> Path:
    """Write (atomically) the marker that says ``folder`` is of ``kind``; ``settings``: what a resume must repeat."""
    from plugnav import __version__

    path = Path(folder) / MARKER
    document: dict[str, Any] = {"kind": kind, "plugnav_version": __version__}
    if settings is not None:
        document["settings"] = dict(settings)
    partial = path.with_name(path.name + ".partial")
    partial.write_text(json.dumps(document, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    partial.replace(path)
    return path


def claim_output(
    path: str | Path,
    kind: str,
    *,
    force: bool = False,
    flag: str = "--out",
    settings: Mapping[str, Any] | None = None,
    compare: Sequence[str] | None = None,
    resumable: bool = True,
) -> Path:
    """Make ``path`` the output folder of a command that writes ``kind``, or refuse in one line.

    A missing or empty folder is created and marked. A folder of the same kind is resumed; with ``force`` it is
    emptied first. ``settings`` (with ``compare``: the keys a resume must repeat, default all) are kept in the
    marker; a resume whose settings differ is refused, naming each differing key. Any other kind, and any
    non-empty folder plugnav did not write, is refused, ``force`` or not. A command that cannot resume
    (``resumable=False``) replaces a folder of its own kind only with ``force``.

    Raises:
        PlugnavError: the path is empty, a file, a folder of another kind, not writable, or other settings.
    """
    text = str(path)
    if not text.strip():
        raise PlugnavError(f"{flag}: the {kind} folder's path is empty")
    out = Path(path).expanduser()
    found = folder_kind(out)
    noun = NOUNS[kind]
    if found == FILE:
        raise PlugnavError(f"{flag} {out}: is a file, not a folder; give a folder for the {kind}")
    if found not in (MISSING, EMPTY, kind):
        extra = f" (--force replaces only {DESCRIPTIONS[kind]})" if force else ""
        raise PlugnavError(
            f"{flag} {out}: {describe(out, found)}; refusing to write {noun} into it: use a new or empty folder{extra}"
        )
    if found == kind and not force and not resumable:
        raise PlugnavError(f"{flag} {out}: already holds {noun}; pass --force to replace it")
    if found == kind and force:
        for entry in out.iterdir():
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry)
            else:
                entry.unlink()
    elif found == kind and settings is not None:
        _check_settings(out, flag, settings, compare)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise PlugnavError(f"{flag} {out}: cannot create the {kind} folder ({exc.strerror})") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise PlugnavError(f"{flag} {out}: the folder is not writable")
    marker = read_marker(out) if found == kind and not force else None
    if marker is None or (settings is not None and "settings" not in marker):
        write_marker(out, kind, settings)  # a new, emptied or left-over folder takes this command's settings
    return out


def _check_settings(out: Path, flag: str, settings: Mapping[str, Any], compare: Sequence[str] | None) -> None:
    marker = read_marker(out)
    saved = marker.get("settings") if marker else None
    if not isinstance(saved, Mapping):
        return  # written before settings were kept: nothing to compare
    keys = list(compare) if compare is not None else sorted(set(saved) | set(settings))
    wanted = json.loads(json.dumps(dict(settings)))
    differing = [k for k in keys if saved.get(k) != wanted.get(k)]
    if differing:
        changes = "; ".join(f"{k}: {saved.get(k)!r} in the folder, {wanted.get(k)!r} now" for k in differing)
        raise PlugnavError(
            f"{flag} {out}: holds {NOUNS[str(marker['kind'])]} made with other settings ({changes}); "
            "repeat them to resume, pass --force to replace it, or use another folder"
        )


def check_input(path: str | Path, accepted: Sequence[str], *, flag: str = "") -> str:
    """The kind of input folder ``path``, one of ``accepted``, or a one-line refusal naming what it is.

    Raises:
        PlugnavError: the path does not exist, is a file, is empty, or is a folder of another kind.
    """
    folder = Path(path).expanduser()
    found = folder_kind(folder)
    where = f"{flag} {folder}" if flag else str(folder)
    wanted = " or ".join(WANTED[k] for k in accepted)
    if found == MISSING:
        raise PlugnavError(f"{where}: does not exist; expected {wanted}")
    if found == EMPTY:
        raise PlugnavError(f"{where}: is an empty folder, not {wanted}")
    if found not in accepted:
        raise PlugnavError(f"{where}: {describe(folder, found)}, not {wanted}")
    return found


def claim_output_file(path: str | Path, *, force: bool, flag: str = "--out") -> Path:
    """Where a command may write one file: missing parent folders are created; an existing file is replaced only
    with ``force``, and never inside a folder plugnav wrote (a run, export, model…), whose files are its own.

    Raises:
        PlugnavError: the path is empty or a folder, the file exists, or the folder cannot be written.
    """
    if not str(path).strip():
        raise PlugnavError(f"{flag}: the path is empty")
    out = Path(path).expanduser()
    if out.is_dir():
        raise PlugnavError(f"{flag} {out}: is a folder; give a file name")
    parent_kind = folder_kind(out.parent)
    if parent_kind == FILE:
        raise PlugnavError(f"{flag} {out}: {out.parent} is a file, not a folder")
    if out.exists():
        if parent_kind in KINDS:
            raise PlugnavError(
                f"{flag} {out}: {out.parent} {describe(out.parent, parent_kind)}; refusing to replace its "
                f"{out.name}: write the file elsewhere"
            )
        if not force:
            raise PlugnavError(f"{flag} {out}: exists; pass --force to overwrite it")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise PlugnavError(f"{flag} {out}: cannot create the folder {out.parent} ({exc.strerror})") from None
    if not os.access(out.parent, os.W_OK):
        raise PlugnavError(f"{flag} {out}: the folder {out.parent} is not writable")
    return out
