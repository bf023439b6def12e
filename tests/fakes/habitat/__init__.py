"""A test-only stand-in for habitat-lab (``habitat``). Never installed: tests put ``tests/fakes`` on ``sys.path``.

What it is: the part of habitat-lab v0.3.3 that plugnav's cross-check (``HabitatLabSimulator``) uses, under
habitat-lab's module paths and names, read from habitat-lab v0.3.3 (``habitat/core/env.py``,
``habitat/core/dataset.py``, ``habitat/config/default.py`` and ``default_structured_configs.py``,
``habitat/config/benchmark/nav/vln_r2r.yaml`` with its defaults, ``habitat/sims/habitat_simulator/
habitat_simulator.py``, ``habitat/tasks/nav/nav.py``, ``habitat/tasks/vln/vln.py``,
``habitat/datasets/vln/r2r_vln_dataset.py``). It runs on the habitat-sim stand-in beside it.

Faithful where plugnav depends on it: ``get_config`` composes the benchmark's R2R config (only that one)
and applies Hydra overrides, refusing a key the config does not have, a deletion of a missing key and a
value of the wrong type (``turn_angle`` and ``hfov`` are ints); ``Env`` takes the scene dataset from the
first episode, closes (``destroy=False``) and reconfigures its simulator when the scene changes, steps
task actions by name, counts success only after STOP and reports ``distance_to_goal``, ``success`` and
``spl`` as habitat-lab's measures compute them; the sensors drop RGB's alpha and give depth ``(H, W, 1)``
clipped to ``[min_depth, max_depth]``.

Not modelled (why this stays a few hundred lines): Hydra's defaults lists and other config files, the
structured-config classes beyond the keys of this one config, registries, gym spaces, other tasks, sensors
and measures, navmesh recomputation (``default_agent_navmesh=True`` raises here), dataset file loading,
episode shuffling.
"""

from habitat.config.default import get_config
from habitat.core.env import Env

__version__ = "0.3.3"
__all__ = ["Env", "get_config"]
