"""``make_simulator`` builds the simulator ``sim.backend`` names in :data:`plugnav.tables.SIMULATORS`."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from plugnav.config import SimConfig
from plugnav.core import AgentSpec, Episode, Simulator
from plugnav.errors import ConfigError
from plugnav.tables import SIMULATORS, resolve


def make_simulator(sim_cfg: SimConfig, spec: AgentSpec) -> Simulator:
    """A simulator for ``sim_cfg.backend`` in this process; heavy backends are imported only when chosen.

    (``sim.workers`` > 0 puts a run's simulators in worker processes: ``plugnav.sim.process.SimulatorPool``.)
    """
    return simulator_class(sim_cfg).from_config(sim_cfg, spec)


def simulator_class(sim_cfg: SimConfig) -> Any:
    """The class ``sim.backend`` names (imported, not built)."""
    return resolve(SIMULATORS, sim_cfg.backend, key="sim.backend")


def check_provides(sim_cfg: SimConfig, requires: frozenset[str]) -> None:
    """Raise ``ConfigError`` unless the backend's observations can carry everything in ``requires``."""
    provides = simulator_class(sim_cfg).provides
    missing = sorted(requires - provides)
    if missing:
        raise ConfigError(
            f"sim.backend = {sim_cfg.backend} cannot provide {', '.join(missing)}, which the agent needs "
            f"(it provides {', '.join(sorted(provides))})"
        )


def check_backend_ready(
    sim_cfg: SimConfig, episodes: Sequence[Episode], spec: AgentSpec, *, allow_off_map: bool = False
) -> list[str]:
    """Fail before a run starts, not at its first episode, when the backend cannot run ``episodes``.

    Habitat: habitat-sim must be importable (else ``MissingDependency`` with the install command),
    every scene file, and the ``.navmesh`` beside it, must exist under ``sim.scenes_dir`` (one
    ``ConfigError`` listing all missing ones), and every start and goal must be navigable on it. Embedded
    houses: every scene must be a ``house/<seed>`` id, and every start and goal must lie on the free floor at
    the agent's radius.

    Returns:
        warnings for starts or goals off the free floor when ``allow_off_map`` (else they are errors).

    Raises:
        ConfigError: the first episode whose scene the backend cannot load, or the starts and goals off the map.
    """
    if sim_cfg.backend == "house":
        from plugnav.sim.house.checks import check_house_episodes

        return check_house_episodes(episodes, spec, allow_off_map=allow_off_map)
    if sim_cfg.backend not in ("habitat", "habitat-lab"):
        return []
    from plugnav._optional import require
    from plugnav.sim.habitat import HABITAT_SIM_HINT
    from plugnav.sim.habitat_config import check_scenes

    require("habitat_sim", feature=f"--sim {sim_cfg.backend} (the habitat-sim backend)", hint=HABITAT_SIM_HINT)
    check_scenes(episodes, sim_cfg.scenes_dir)
    from plugnav.sim.habitat import check_habitat_episodes

    return check_habitat_episodes(episodes, sim_cfg.scenes_dir, backend=sim_cfg.backend, allow_off_map=allow_off_map)
