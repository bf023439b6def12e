"""Debian's Chromium, headless, as the report and video tests drive it."""

from __future__ import annotations

from pathlib import Path

CHROMIUM = Path("/usr/bin/chromium")
MISSING = "Debian chromium is not installed at /usr/bin/chromium"


def chromium(profile: Path, *flags: str) -> list[str]:
    """The command line of a headless Chromium with its own profile folder, then ``flags``."""
    return [
        str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
        f"--user-data-dir={profile}", *flags,
    ]  # fmt: skip
