"""Starts and goals off the navigable floor, reported alike for every backend: refused, or warnings."""

from __future__ import annotations

from collections.abc import Sequence

from plugnav.core import Point
from plugnav.errors import ConfigError

MAX_LISTED = 5  # off-map episodes named in one message


def off_map_line(episode_id: str, which: str, point: Point, where: str) -> str:
    """``episode 7: its start (1.00, 0.00, 2.00) is off the free floor``."""
    return f"episode {episode_id}: its {which} {format_point(point)} is off {where}"


def report_off_map(off: Sequence[str], rule: str, *, allow_off_map: bool) -> list[str]:
    """``off`` as warnings when ``allow_off_map``, else one ``ConfigError`` naming the first few and ``rule``.

    Raises:
        ConfigError: ``off`` is not empty and ``allow_off_map`` is false.
    """
    if not off or allow_off_map:
        return list(off)
    more = f"; and {len(off) - MAX_LISTED} more" if len(off) > MAX_LISTED else ""
    raise ConfigError(f"{'; '.join(off[:MAX_LISTED])}{more}. {rule}; --allow-off-map runs such episodes anyway")


def format_point(point: Point) -> str:
    return "(" + ", ".join(f"{v:.2f}" for v in point) + ")"
