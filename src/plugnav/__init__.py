"""plugnav: plug-and-play vision-and-language navigation with a frozen VLM."""

from __future__ import annotations

__version__ = "0.1.0"
