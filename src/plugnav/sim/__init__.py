"""Simulators: the embedded MiniWorld houses (``sim/house/``) and Habitat (``sim/habitat.py``)."""

from __future__ import annotations

from plugnav.sim.factory import make_simulator

__all__ = ["make_simulator"]
