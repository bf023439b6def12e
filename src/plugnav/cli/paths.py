"""Where a command may write a file: the check every file-writing command shares (``folders.claim_output_file``)."""

from __future__ import annotations

from pathlib import Path


def output_file(path: str | Path, *, force: bool) -> Path:
    """Where a command may write a file, or a ``PlugnavError`` that says in one line why not."""
    from plugnav.folders import claim_output_file

    return claim_output_file(path, force=force)
