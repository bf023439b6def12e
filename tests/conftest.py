"""Settings for the whole suite."""

import os

from hypothesis import settings

# `make mutation` runs the suite once per mutant: with the examples drawn the same way every time (and no
# example database carried from run to run), a mutant's verdict, and so the score, does not depend on luck.
settings.register_profile("mutation", derandomize=True, database=None)
settings.load_profile(os.environ.get("PLUGNAV_HYPOTHESIS_PROFILE", "default"))
