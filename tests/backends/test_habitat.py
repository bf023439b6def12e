"""``check_simulator`` on habitat-sim's small public test scene (marker ``habitat``).

Runs where habitat-sim is importable and the scene is on disk; otherwise it is skipped with the reason
(pytest's ``-ra`` prints it). Get the scene with::

    python -m habitat_sim.utils.datasets_download --uids habitat_test_scenes --data-path data/

and point ``PLUGNAV_HABITAT_TEST_SCENE`` at ``skokloster-castle.glb`` if it is not under ``./data``.
"""

import math
import os
from pathlib import Path

import pytest

from plugnav.config import SimConfig
from plugnav.core import AgentSpec, Episode
from plugnav.geometry import yaw_to_quaternion

pytestmark = pytest.mark.habitat

SCENE_ENV = "PLUGNAV_HABITAT_TEST_SCENE"
SCENE_RELATIVE = Path("scene_datasets/habitat-test-scenes/skokloster-castle.glb")
DATA_DIRS = (Path("data"), Path.home() / "habitat-sim" / "data")  # datasets_download's usual targets
EPISODE_SEED = 7  # pathfinder seed for the start and goal points
MIN_GEODESIC_M, MAX_GEODESIC_M = 2.0, 15.0  # a goal a few steps away, reachable
POINT_TRIES = 200


def _test_scene() -> Path:
    candidates = [Path(os.environ[SCENE_ENV])] if os.environ.get(SCENE_ENV) else [d / SCENE_RELATIVE for d in DATA_DIRS]
    for path in candidates:
        if path.is_file():
            return path
    pytest.skip(
        f"habitat test scene not found (looked at {', '.join(map(str, candidates))}); set {SCENE_ENV} or run "
        "python -m habitat_sim.utils.datasets_download --uids habitat_test_scenes --data-path data/"
    )


def _episode_in(habitat_sim, scene: Path) -> Episode:
    """A reachable start/goal pair sampled on the scene's own navmesh, independently of plugnav's backend."""
    navmesh = scene.with_suffix(".navmesh")
    if not navmesh.is_file():
        pytest.skip(f"the test scene has no navmesh next to it ({navmesh})")
    finder = habitat_sim.PathFinder()
    finder.load_nav_mesh(str(navmesh))
    finder.seed(EPISODE_SEED)
    for _ in range(POINT_TRIES):
        start, goal = finder.get_random_navigable_point(), finder.get_random_navigable_point()
        path = habitat_sim.ShortestPath()
        path.requested_start, path.requested_end = start, goal
        if finder.find_path(path) and MIN_GEODESIC_M <= path.geodesic_distance <= MAX_GEODESIC_M:
            return Episode(
                episode_id="habitat-test-0",
                scene_id=scene.name,
                instruction_text="Walk to the goal.",
                start_position=tuple(float(v) for v in start),
                start_rotation=yaw_to_quaternion(math.radians(30.0)),
                goal_position=tuple(float(v) for v in goal),
                geodesic_distance=float(path.geodesic_distance),
            )
    pytest.fail(f"no start/goal pair {MIN_GEODESIC_M}-{MAX_GEODESIC_M} m apart in {POINT_TRIES} tries")


@pytest.mark.parametrize("depth", [False, True])
def test_habitat_simulator_passes_check_simulator(depth):
    habitat_sim = pytest.importorskip("habitat_sim", reason="habitat-sim is not installed (conda only)")
    from plugnav.sim.check import check_simulator
    from plugnav.sim.habitat import HabitatSimulator

    scene = _test_scene()
    episode = _episode_in(habitat_sim, scene)
    spec = AgentSpec(hfov_deg=120.0, width=160, height=120)
    sim = HabitatSimulator(spec, SimConfig(backend="habitat", scenes_dir=str(scene.parent), depth=depth))
    try:
        check_simulator(sim, episode)
        obs = sim.reset(episode)
        assert (obs.depth is not None) == depth
        assert sim.geodesic_distance(episode.start_position, episode.goal_position) == pytest.approx(
            episode.geodesic_distance, abs=1e-3
        )
    finally:
        sim.close()
