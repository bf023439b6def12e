"""HouseSimulator on MiniWorld: the Simulator contract, determinism, sliding, camera geometry, depth, spawn."""

from __future__ import annotations

import math
import multiprocessing
import random

import numpy as np
import pytest

from plugnav.core import Action, AgentSpec, Episode
from plugnav.geometry import yaw_to_quaternion
from plugnav.sim.check import check_simulator
from plugnav.sim.house.plan import Doorway, HousePlan, Landmark, Room
from plugnav.sim.house.simulator import HouseSimulator

pytestmark = pytest.mark.miniworld


def two_rooms() -> HousePlan:
    """A 4 x 4 m brick room west of a 5 x 4 m drywall room, a door at x = 4 (z 1.5..2.7), three objects."""
    rooms = (
        Room(0.0, 4.0, 0.0, 4.0, "brick_wall", "wood", "ceiling_tiles", "the room with brick walls"),
        Room(4.0, 9.0, 0.0, 4.0, "drywall", "floor_tiles_bw", "ceiling_tiles", "the room with white walls"),
    )
    doors = (Doorway(0, 1, "x", 4.0, 1.5, 2.7, 2.1),)
    landmarks = (
        Landmark("box", "red", 0, 1.0, 3.0, 0.25, 0.5, 0.0, "the red box"),
        Landmark("barrel", None, 1, 7.5, 1.0, 0.3, 0.8, 0.0, "the barrel"),
        Landmark("office_desk", None, 1, 7.5, 3.2, 0.5, 0.8, 0.0, "the office desk"),
    )
    return HousePlan(seed=1_000_001, rooms=rooms, doorways=doors, landmarks=landmarks)


def box_room(box_x: float = 3.0, box_z: float = 2.0) -> HousePlan:
    """One 6 x 6 m white room with a red box: a target at a known bearing for camera checks."""
    room = Room(0.0, 6.0, 0.0, 6.0, "drywall", "floor_tiles_bw", "ceiling_tiles", "the room with white walls")
    box = Landmark("box", "red", 0, box_x, box_z, 0.25, 0.5, 0.0, "the red box")
    return HousePlan(seed=1_000_002, rooms=(room,), doorways=(), landmarks=(box,))


def episode_in(plan: HousePlan, start: tuple[float, float], yaw: float, goal: tuple[float, float]) -> Episode:
    return Episode(
        episode_id="test",
        scene_id=plan.scene_id,
        instruction_text="walk",
        start_position=(start[0], 0.0, start[1]),
        start_rotation=yaw_to_quaternion(yaw),
        goal_position=(goal[0], 0.0, goal[1]),
    )


def simulator(plan: HousePlan, spec: AgentSpec = AgentSpec(), **kwargs: bool) -> HouseSimulator:  # noqa: B008
    return HouseSimulator(spec, resolve_plan=lambda scene_id: plan, **kwargs)


EAST = -math.pi / 2  # Habitat yaw looking along +x


def test_check_simulator_passes_with_depth() -> None:
    plan = two_rooms()
    check_simulator(simulator(plan, depth=True), episode_in(plan, (2.0, 2.0), EAST, (7.0, 2.0)))


def test_check_simulator_passes_at_hfov_120_non_square() -> None:
    plan = two_rooms()
    sim = simulator(plan, AgentSpec(width=320, height=180, hfov_deg=120.0))
    check_simulator(sim, episode_in(plan, (2.0, 2.0), 0.7, (7.0, 2.0)))


def test_same_actions_give_identical_poses_and_frames() -> None:
    plan = two_rooms()
    sim = simulator(plan, depth=True)
    episode = episode_in(plan, (2.0, 2.0), EAST, (7.0, 2.0))
    actions = random.Random(0).choices([Action.MOVE_FORWARD] * 3 + [Action.TURN_LEFT, Action.TURN_RIGHT], k=60)

    def run() -> list:
        return [sim.reset(episode)] + [sim.step(action) for action in actions]

    first, second = run(), run()
    assert len({obs.position for obs in first}) > 10  # it really moved
    for a, b in zip(first, second, strict=True):
        assert a.position == b.position and a.heading_rad == b.heading_rad and a.collided == b.collided
        assert np.array_equal(a.rgb, b.rgb)
        assert np.array_equal(a.depth, b.depth)


def test_motion_without_rendering_matches() -> None:
    plan = two_rooms()
    episode = episode_in(plan, (2.0, 2.0), EAST, (7.0, 2.0))
    actions = [Action.MOVE_FORWARD] * 12 + [Action.TURN_LEFT] * 5 + [Action.MOVE_FORWARD] * 10
    drawn, blind = simulator(plan), simulator(plan, render=False)
    drawn.reset(episode)
    blind.reset(episode)
    for action in actions:
        a, b = drawn.step(action), blind.step(action)
        assert (a.position, a.heading_rad, a.collided) == (b.position, b.heading_rad, b.collided)
        assert not b.rgb.any() and b.rgb.shape == (256, 256, 3)


def test_walking_into_a_wall_at_30_degrees_slides_along_it() -> None:
    plan = two_rooms()
    sim = simulator(plan, render=False)
    # Heading (cos 30, -sin 30) in (x, z): toward the wall z = 0, 30 degrees off it.
    obs = sim.reset(episode_in(plan, (0.6, 0.5), math.radians(-60.0), (7.0, 2.0)))
    collisions = 0
    for _ in range(10):
        before = obs.position
        obs = sim.step(Action.MOVE_FORWARD)
        x, _, z = obs.position
        assert sim.navgrid.is_free(x, z), f"ended inside a wall at {obs.position}"
        assert z >= sim.spec.radius_m - 0.03  # never through the wall (grid resolution aside)
        if obs.collided:
            collisions += 1
            assert x - before[0] == pytest.approx(0.25 * math.cos(math.radians(30.0)), abs=0.03)
    assert collisions >= 5
    assert obs.position[0] > 0.6 + 10 * 0.2


def test_walking_into_an_object_slides_around_it() -> None:
    plan = two_rooms()
    sim = simulator(plan, render=False)
    # Toward the red box (1.0, 3.0; half side 0.25) from the east, 30 degrees off its face's normal.
    obs = sim.reset(episode_in(plan, (2.0, 3.2), math.radians(90.0 - 30.0), (7.0, 2.0)))
    collided = False
    for _ in range(8):
        obs = sim.step(Action.MOVE_FORWARD)
        x, _, z = obs.position
        assert sim.navgrid.is_free(x, z), f"ended inside the box at {obs.position}"
        assert not (abs(x - 1.0) < 0.25 + 0.05 and abs(z - 3.0) < 0.25 + 0.05)
        collided |= obs.collided
    assert collided


def red_columns(rgb: np.ndarray) -> np.ndarray:
    """Column indices of the saturated red pixels (the red box)."""
    r, g, b = (rgb[..., i].astype(int) for i in range(3))
    return np.nonzero((r > 100) & (g < 50) & (b < 50))[1]


@pytest.mark.parametrize(("width", "height", "hfov"), [(256, 256, 90.0), (320, 180, 90.0), (240, 320, 120.0)])
def test_horizontal_fov_places_an_object_at_its_bearing(width: int, height: int, hfov: float) -> None:
    plan = box_room()
    bearing = math.radians(30.0)  # the box stands this far left of the heading
    sim = simulator(plan, AgentSpec(width=width, height=height, hfov_deg=hfov))
    obs = sim.reset(episode_in(plan, (3.0, 5.0), -bearing, (1.0, 1.0)))
    columns = red_columns(obs.rgb)
    assert columns.size > 20
    expected = width / 2 * (1.0 - math.tan(bearing) / math.tan(math.radians(hfov) / 2))
    assert columns.mean() == pytest.approx(expected, abs=0.03 * width)


def test_hfov_120_sees_what_hfov_90_does_not() -> None:
    plan = box_room()
    episode = episode_in(plan, (3.0, 5.0), -math.radians(53.0), (1.0, 1.0))
    narrow = simulator(plan, AgentSpec(hfov_deg=90.0)).reset(episode)
    wide = simulator(plan, AgentSpec(hfov_deg=120.0)).reset(episode)
    assert red_columns(narrow.rgb).size == 0
    assert red_columns(wide.rgb).size > 20


@pytest.mark.parametrize(("width", "height"), [(256, 256), (200, 120)])
def test_depth_is_in_metres(width: int, height: int) -> None:
    plan = box_room()
    sim = simulator(plan, AgentSpec(width=width, height=height), depth=True)
    obs = sim.reset(episode_in(plan, (3.0, 4.0), EAST, (1.0, 1.0)))  # the wall x = 6 is 3 m ahead
    assert obs.depth is not None and obs.depth.dtype == np.float32 and obs.depth.shape == (height, width)
    assert obs.depth[height // 2, width // 2] == pytest.approx(3.0, abs=0.03)
    obs = sim.step(Action.MOVE_FORWARD)
    assert obs.depth[height // 2, width // 2] == pytest.approx(2.75, abs=0.03)


def _render_in_worker(plan: HousePlan) -> np.ndarray:
    from plugnav.sim.house.render import HouseRenderer

    renderer = HouseRenderer.shared()
    renderer.load(plan)
    return renderer.render((2.0, 0.0, 2.0), EAST, AgentSpec())[0]


def test_spawned_worker_renders_the_same_frame() -> None:
    plan = two_rooms()
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        remote = pool.apply(_render_in_worker, (plan,))
    assert remote.shape == (256, 256, 3) and remote.std() > 5
    assert np.array_equal(remote, _render_in_worker(plan))


def test_two_simulators_in_one_process_keep_their_own_houses() -> None:
    plan_a, plan_b = two_rooms(), box_room()
    episode_a = episode_in(plan_a, (2.0, 2.0), EAST, (7.0, 2.0))
    episode_b = episode_in(plan_b, (3.0, 4.0), EAST, (1.0, 1.0))

    def alone(plan: HousePlan, episode: Episode, action: Action) -> np.ndarray:
        sim = simulator(plan)
        sim.reset(episode)
        return sim.step(action).rgb

    expected_a = alone(plan_a, episode_a, Action.TURN_LEFT)
    expected_b = alone(plan_b, episode_b, Action.TURN_RIGHT)
    sim_a, sim_b = simulator(plan_a), simulator(plan_b)
    sim_a.reset(episode_a)
    sim_b.reset(episode_b)  # the process's one renderer now holds plan_b
    assert np.array_equal(sim_a.step(Action.TURN_LEFT).rgb, expected_a)
    assert np.array_equal(sim_b.step(Action.TURN_RIGHT).rgb, expected_b)
    assert not np.array_equal(expected_a, expected_b)


def test_revisited_houses_come_from_the_world_cache_and_evicted_ones_are_rebuilt(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from dataclasses import replace

    from plugnav.sim.house import render

    # Seeds no other test uses: these plans are not in the process's cache yet.
    plans = [replace(two_rooms(), seed=2_000_001), replace(box_room(), seed=2_000_002)]
    plans.append(replace(box_room(box_x=1.5, box_z=4.0), seed=2_000_003))
    episodes = [
        episode_in(plans[0], (2.0, 2.0), EAST, (7.0, 2.0)),
        episode_in(plans[1], (3.0, 4.0), EAST, (1.0, 1.0)),
        episode_in(plans[2], (3.0, 2.0), 0.0, (1.0, 1.0)),
    ]
    sims = [simulator(plan) for plan in plans]
    sims[0].reset(episodes[0])  # the shared renderer and its env exist from here on
    renderer = render.HouseRenderer.shared()
    builds: list[int] = []
    reset = renderer._env.reset

    def counting_reset(*args: object, **kwargs: object) -> object:
        builds.append(plans.index(renderer._env.plan))
        return reset(*args, **kwargs)

    monkeypatch.setattr(renderer._env, "reset", counting_reset)
    monkeypatch.setattr(render, "WORLD_CACHE_SIZE", 2)
    expected = [(s.reset(e).rgb, s.step(Action.TURN_LEFT).rgb) for s, e in zip(sims, episodes, strict=True)]
    assert len({frame.tobytes() for pair in expected for frame in pair}) == 6
    assert builds == [1, 2]  # 0 was current already; the cache now holds 1 and 2
    for index in (1, 2, 0, 2, 1, 1):  # hit, hit, miss (1 goes), hit, miss (0 goes), same house
        assert np.array_equal(sims[index].reset(episodes[index]).rgb, expected[index][0]), index
        assert np.array_equal(sims[index].step(Action.TURN_LEFT).rgb, expected[index][1]), index
    assert builds == [1, 2, 0, 1]
    assert list(renderer._worlds) == [plans[2], plans[1]]
    gl = render._modules()["gl"]
    assert gl.glIsList(renderer._worlds[plans[2]].room_lists[0])


def test_a_house_that_fails_to_build_leaves_the_previous_one_drawn() -> None:
    from dataclasses import replace

    from plugnav.errors import PlugnavError

    plan = replace(two_rooms(), seed=2_000_011)
    episode = episode_in(plan, (2.0, 2.0), EAST, (7.0, 2.0))
    sim = simulator(plan)
    first = sim.reset(episode).rgb
    turned = sim.step(Action.TURN_LEFT).rgb
    good, bad = two_rooms().rooms
    broken = replace(plan, seed=2_000_012, rooms=(good, replace(bad, wall_texture="no_such_texture")))
    with pytest.raises(PlugnavError, match="no_such_texture"):
        simulator(broken).reset(episode_in(broken, (2.0, 2.0), EAST, (7.0, 2.0)))
    # The first room was added before the second failed: none of that may show in the house drawn before.
    assert np.array_equal(sim.step(Action.TURN_RIGHT).rgb, first)
    assert np.array_equal(sim.step(Action.TURN_LEFT).rgb, turned)


@pytest.mark.parametrize(
    ("folder", "name"),
    [("meshes", "medkit"), ("textures", "picket_fence_1"), ("meshes", "potion")],  # RGB; RGBA odd width; RGBA
)
def test_pil_texture_decoding_gives_miniworld_pixels(folder: str, name: str) -> None:
    from plugnav.sim.house import render

    path = render.miniworld_asset(folder, name, "png")
    ours = render.read_texture_rgb(render.load_texture_with_pil(path))
    theirs = render.read_texture_rgb(render.load_texture_with_miniworld(path))
    assert ours.shape == theirs.shape and ours.std() > 1
    assert np.array_equal(ours, theirs)


def test_check_simulator_passes_on_generated_episodes() -> None:
    from plugnav.sim.house.episodes import make_episodes

    sim = HouseSimulator(depth=True)
    for episode in make_episodes("val_unseen", 2) + make_episodes("train", 1):
        check_simulator(sim, episode)


def test_drawing_only_visible_rooms_changes_no_visible_content() -> None:
    """Portal culling against drawing the whole house: only sub-pixel seams may differ."""
    from plugnav.sim.house.layout import make_plan
    from plugnav.sim.house.navgrid import NavGrid
    from plugnav.sim.house.render import HouseRenderer

    renderer = HouseRenderer.shared()
    rng = random.Random(0)
    for seed in (0, 3):
        plan = make_plan(seed)
        renderer.load(plan)
        grid = NavGrid(plan)
        for _ in range(10):
            room = plan.rooms[rng.randrange(len(plan.rooms))]
            x, z = rng.uniform(room.min_x, room.max_x), rng.uniform(room.min_z, room.max_z)
            if not grid.is_free(x, z):
                continue
            yaw = rng.uniform(-math.pi, math.pi)
            culled = renderer.render((x, 0.0, z), yaw, AgentSpec())[0]
            renderer.cull_rooms = False
            try:
                whole = renderer.render((x, 0.0, z), yaw, AgentSpec())[0]
            finally:
                renderer.cull_rooms = True
            differing = np.abs(culled.astype(int) - whole).max(axis=2) > 0
            assert differing.mean() < 0.01, f"house {seed} at ({x:.2f}, {z:.2f}), yaw {yaw:.2f}"


@pytest.mark.parametrize("mesh", ["office_desk", "office_chair", "barrel", "duckie", "cone", "ball_red", "potion"])
def test_vectorised_obj_reading_gives_miniworld_meshes(mesh: str) -> None:
    from plugnav.sim.house import render

    path = render.miniworld_asset("meshes", mesh, "obj")
    ours, theirs = render.load_mesh(path), render.load_mesh_with_miniworld(path)
    assert np.array_equal(ours.min_coords, theirs.min_coords)
    assert np.array_equal(ours.max_coords, theirs.max_coords)
    assert len(ours.vlists) == len(theirs.vlists)
    for a, b in zip(ours.vlists, theirs.vlists, strict=True):
        for attribute in ("vertices", "tex_coords", "normals", "colors"):
            assert list(getattr(a, attribute)) == list(getattr(b, attribute)), attribute
    assert [t is None for t in ours.textures] == [t is None for t in theirs.textures]
