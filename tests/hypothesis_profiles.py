"""Hypothesis profiles, chosen by ``PLUGNAV_HYPOTHESIS_PROFILE`` (loaded by ``tests/conftest.py``).

- ``ci`` (the default): the case counts each test names, Hypothesis's 100 where it names none.
- ``thorough``: ten times as many cases (``make test-thorough``).
- ``mutation``: the ``ci`` counts, derandomized and without the example database, so that a mutant's verdict
  (``make mutation``) does not depend on the examples drawn.

A test that names its own count writes ``max_examples=examples(N)``: N under ``ci`` and ``mutation``, ten times
N under ``thorough``.
"""

from __future__ import annotations

import os

from hypothesis import settings

PROFILE_VARIABLE = "PLUGNAV_HYPOTHESIS_PROFILE"
BASE_EXAMPLES = 100  # Hypothesis's own default; a profile's max_examples over it scales every named count
THOROUGH_FACTOR = 10

settings.register_profile("ci", max_examples=BASE_EXAMPLES, print_blob=True)
settings.register_profile("thorough", max_examples=BASE_EXAMPLES * THOROUGH_FACTOR, print_blob=True, deadline=None)
settings.register_profile("mutation", max_examples=BASE_EXAMPLES, derandomize=True, database=None)
PROFILES = ("ci", "thorough", "mutation")


def load_profile() -> str:
    """Load the profile ``$PLUGNAV_HYPOTHESIS_PROFILE`` names (``ci`` when unset) and return its name.

    Raises:
        ValueError: the variable names no profile (a typo must not silently run the default counts).
    """
    name = os.environ.get(PROFILE_VARIABLE, "") or "ci"
    if name not in PROFILES:
        raise ValueError(f"{PROFILE_VARIABLE}={name!r}: expected one of {', '.join(PROFILES)}")
    settings.load_profile(name)
    return name


def examples(count: int) -> int:
    """``count`` scaled by the loaded profile: ``count`` under ``ci``, ``count * 10`` under ``thorough``."""
    return count * settings().max_examples // BASE_EXAMPLES
