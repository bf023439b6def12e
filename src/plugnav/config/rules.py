"""What a field's metadata says is valid (its :func:`~plugnav.knobs.knob`), and the one-line error when it is not."""

from __future__ import annotations

import dataclasses
import enum
import typing
from collections.abc import Mapping
from typing import Any, Literal

from plugnav.errors import ConfigError
from plugnav.knobs import CHOICES, DOC, RANGE, Bound
from plugnav.tables import is_target


def doc_of(f: dataclasses.Field[Any]) -> str:
    """The field's one-line description; ``""`` for a field not written with ``knob``."""
    return str(f.metadata.get(DOC, ""))


def range_of(f: dataclasses.Field[Any]) -> tuple[Bound, Bound] | None:
    """``(lowest, highest)`` of a numeric field (``(None, None)``: any number); ``None``: the field has no range."""
    bounds = f.metadata.get(RANGE)
    return None if bounds is None else (bounds[0], bounds[1])


def table_of(f: dataclasses.Field[Any]) -> Mapping[str, Any] | None:
    """The lazy table whose names the field takes (besides a ``module:Class``); ``None`` when it names none."""
    choices = f.metadata.get(CHOICES)
    return choices if isinstance(choices, Mapping) else None


def choices_of(f: dataclasses.Field[Any], hint: Any) -> tuple[Any, ...] | None:
    """The values a field may take: its ``Literal`` type's, its ``Enum``'s, its table's names or its ``choices``."""
    if typing.get_origin(hint) is Literal:
        return typing.get_args(hint)
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        return tuple(member.value for member in hint)
    choices = f.metadata.get(CHOICES)
    return None if choices is None else tuple(choices)


def range_missed(value: float, low: float | None, high: float | None) -> str | None:
    """What ``value`` should have been (``"at least 1"``, ``"between 0 and 1000000"``); ``None`` when in range."""
    if not ((low is not None and value < low) or (high is not None and value > high)):
        return None
    if high is None:
        return f"at least {_plain(low)}"
    if low is None:
        return f"at most {_plain(high)}"
    return f"between {_plain(low)} and {_plain(high)}"


def describe_range(low: Bound, high: Bound) -> str:
    """A range as the reference page writes it: ``"≥ 1"``, ``"0 – 1"``, ``"any"``."""
    if low is None and high is None:
        return "any"
    if high is None:
        return f"≥ {_plain(low)}"
    if low is None:
        return f"≤ {_plain(high)}"
    return f"{_plain(low)} – {_plain(high)}"


def _plain(value: float | None) -> str:
    return str(int(value)) if value is not None and float(value).is_integer() else f"{value:g}"


def check_field(key: str, value: Any, f: dataclasses.Field[Any], hint: Any, *, source: str = "") -> None:
    """Raise ``ConfigError`` naming ``key`` when ``value`` is not one of its choices or is outside its range."""
    prefix = f"{source}: " if source else ""
    if typing.get_origin(hint) is Literal and value not in typing.get_args(hint):
        choices = ", ".join(map(str, typing.get_args(hint)))
        raise ConfigError(f"{prefix}'{key}' must be one of {choices}; got {value!r}")
    table = table_of(f)
    if table is not None and value not in table and not is_target(str(value)):
        known = ", ".join(table)
        raise ConfigError(f"{prefix}'{key}' must be one of {known}, or a module:Class of your own; got {value!r}")
    listed = f.metadata.get(CHOICES)
    if table is None and listed is not None and value not in listed:
        raise ConfigError(f"{prefix}'{key}' must be one of {', '.join(map(str, listed))}; got {value!r}")
    bounds = range_of(f)
    if bounds is None or value is None:
        return
    expected = range_missed(value, *bounds)
    if expected is not None:
        raise ConfigError(f"{prefix}'{key}' must be {expected}; got {value!r}")
