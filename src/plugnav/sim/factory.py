"""``make_simulator``: the one place that picks a concrete ``Simulator`` for a ``SimConfig``."""

from __future__ import annotations

from collections.abc import Sequence

from plugnav.config import SimConfig
from plugnav.core import AgentSpec, Episode, Simulator
from plugnav.errors import ConfigError


def make_simulator(sim_cfg: SimConfig, spec: AgentSpec) -> Simulator:
    """A simulator for ``sim_cfg.backend`` in this process; heavy backends are imported only when chosen.

    (``sim.workers`` > 0 puts a run's simulators in worker processes: ``plugnav.sim.process.SimulatorPool``.)
    """
    if sim_cfg.backend == "house":
        from plugnav.sim.house.simulator import HouseSimulator

        return HouseSimulator(spec, depth=sim_cfg.depth)
    if sim_cfg.backend in ("habitat", "habitat-lab"):
        from plugnav.sim import habitat

        return habitat.make_habitat_simulator(sim_cfg, spec)
    raise ConfigError(f"sim.backend: expected 'house', 'habitat' or 'habitat-lab', got {sim_cfg.backend!r}")


def check_backend_ready(sim_cfg: SimConfig, episodes: Sequence[Episode]) -> None:
    """Fail before a run starts, not at its first episode, when the backend cannot run ``episodes``.

    Habitat: habitat-sim must be importable (else ``MissingDependency`` with the install command) and
    every scene file, and the ``.navmesh`` beside it, must exist under ``sim.scenes_dir`` (one
    ``ConfigError`` listing all missing ones).
    """
    if sim_cfg.backend not in ("habitat", "habitat-lab"):
        return
    from plugnav._optional import require
    from plugnav.sim.habitat import HABITAT_SIM_HINT
    from plugnav.sim.habitat_config import check_scenes

    require("habitat_sim", feature=f"--sim {sim_cfg.backend} (the habitat-sim backend)", hint=HABITAT_SIM_HINT)
    check_scenes(episodes, sim_cfg.scenes_dir)
