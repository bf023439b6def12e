"""``make_simulator``: the one place that picks a concrete ``Simulator`` for a ``SimConfig``."""

from __future__ import annotations

from plugnav.config import SimConfig
from plugnav.core import AgentSpec, Simulator
from plugnav.errors import ConfigError


def make_simulator(sim_cfg: SimConfig, spec: AgentSpec) -> Simulator:
    """A simulator for ``sim_cfg.backend``; heavy backends are imported only when chosen."""
    if sim_cfg.backend == "house":
        from plugnav.sim.house.simulator import HouseSimulator

        return HouseSimulator(spec, depth=sim_cfg.depth)
    if sim_cfg.backend in ("habitat", "habitat-lab"):
        from plugnav.sim import habitat

        return habitat.make_habitat_simulator(sim_cfg, spec)
    raise ConfigError(f"sim.backend: expected 'house', 'habitat' or 'habitat-lab', got {sim_cfg.backend!r}")
