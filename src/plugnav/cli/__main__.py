"""``python -m plugnav.cli``: the same as the ``plugnav`` command."""

import sys

from plugnav.cli.main import main

sys.exit(main())
