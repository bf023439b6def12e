"""Where a command may write: the checks of ``--out`` every writing command shares."""

from __future__ import annotations

import os
from pathlib import Path

from plugnav.errors import PlugnavError


def output_file(path: str | Path, *, force: bool) -> Path:
    """Where a command may write a file, or a ``PlugnavError`` that says in one line why not."""
    out = Path(path)
    if not str(path).strip():
        raise PlugnavError("--out: the path is empty")
    if out.is_dir():
        raise PlugnavError(f"--out {out}: is a folder; give a file name")
    if out.exists() and not force:
        raise PlugnavError(f"--out {out}: exists; pass --force to overwrite it")
    if not out.parent.is_dir():
        raise PlugnavError(f"--out {out}: the folder {out.parent} does not exist")
    if not os.access(out.parent, os.W_OK):
        raise PlugnavError(f"--out {out}: the folder {out.parent} is not writable")
    return out


def output_folder(path: str, *, force: bool) -> Path:
    """A folder a command may fill, or a ``PlugnavError``: not a file, not already holding files unless ``force``."""
    out = Path(path)
    if not path.strip():
        raise PlugnavError("--out: the path is empty")
    if out.exists() and not out.is_dir():
        raise PlugnavError(f"--out {out}: is a file; give a folder")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise PlugnavError(f"--out {out}: already holds files; pass --force to overwrite them")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise PlugnavError(f"--out {out}: cannot create the folder ({exc.strerror})") from None
    if not os.access(out, os.W_OK):
        raise PlugnavError(f"--out {out}: the folder is not writable")
    return out
