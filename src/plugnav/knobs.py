"""One configuration field with its rules beside its default: :func:`knob`.

A field of a config dataclass is written ``name: type = knob(default, "one-line description", range=...)``;
its description, its range or its choices sit in the field's metadata, where validation, error messages, the
CLI's flag types and the generated configuration reference read them. This module imports nothing of plugnav,
so ``core.AgentSpec`` uses it as the config sections do.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any

Bound = float | None
"""One end of a range, inclusive; ``None`` = no bound on that side."""

UNBOUNDED: tuple[Bound, Bound] = (None, None)
"""``range=UNBOUNDED``: a numeric field that takes any value, said explicitly (every numeric field says one)."""

DOC, RANGE, CHOICES = "doc", "range", "choices"
"""The metadata keys a knob sets."""


def knob(
    default: Any = dataclasses.MISSING,
    doc: str = "",
    *,
    range: tuple[Bound, Bound] | None = None,
    choices: tuple[str, ...] | Mapping[str, Any] | None = None,
    factory: Callable[[], Any] | None = None,
) -> Any:
    """A dataclass field whose metadata holds its description and its valid values.

    Args:
        default: the value when nothing sets the field (or give ``factory``).
        doc: one line saying what the field is for (units, meaning of special values); no range in it.
        range: ``(lowest, highest)`` for a number, either end inclusive, ``None`` for an open end;
            ``UNBOUNDED`` when any number will do. Required for an ``int`` or ``float`` default.
        choices: the names a string may take: a tuple, or a lazy table of :mod:`plugnav.tables` (its names, or a
            ``module:Class`` of one's own). A ``Literal`` or ``Enum`` type needs none: its values are the choices.
        factory: a default factory, for mutable or composite defaults.

    Raises:
        TypeError: no description, a numeric default without ``range``, or a range on a non-number.
    """
    if not doc or "\n" in doc:
        raise TypeError("knob() needs a one-line description")
    numeric = isinstance(default, (int, float)) and not isinstance(default, bool)
    if numeric and range is None:
        raise TypeError(f"knob({default!r}, {doc!r}): a number needs range=(low, high) or range=UNBOUNDED")
    if range is not None and not numeric and default is not None:
        raise TypeError(f"knob({default!r}, {doc!r}): range= is for numbers")
    metadata: dict[str, Any] = {DOC: doc}
    if range is not None:
        metadata[RANGE] = range
    if choices is not None:
        metadata[CHOICES] = choices
    if factory is not None:
        return dataclasses.field(default_factory=factory, metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)
