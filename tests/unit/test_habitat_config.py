"""The Habitat backends' pure helpers: configuration values, actions, quaternions, scenes, habitat-lab overrides."""

import dataclasses
import importlib.util
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from plugnav.config import PRESETS, SimConfig, apply_overrides, build_config
from plugnav.core import Action, AgentSpec, Episode
from plugnav.errors import ConfigError, MissingDependency
from plugnav.geometry import forward_vector, quaternion_to_yaw, yaw_to_quaternion
from plugnav.sim.habitat_config import (
    DEPTH_UUID,
    MISSING_SCENES_LISTED,
    RGB_UUID,
    action_from_habitat,
    action_key,
    check_scenes,
    geodesic_from,
    habitat_lab_overrides,
    habitat_settings,
    lab_episode_fields,
    mp3d_scene_id,
    navmesh_path,
    path_from,
    resolve_scene,
    scene_path,
    wxyz_to_xyzw,
    xyzw_to_wxyz,
)
from plugnav.sim.house.motion import forward_delta

# An embodiment where every value differs from habitat-sim's defaults, so each must come from the spec.
ODD_SPEC = AgentSpec(
    forward_step_m=0.3,
    turn_deg=30.0,
    hfov_deg=120.0,
    width=320,
    height=240,
    radius_m=0.2,
    camera_height_m=1.1,
    agent_height_m=1.6,
)


def _episode(episode_id: str, scene_id: str, yaw: float = 0.0) -> Episode:
    return Episode(
        episode_id=episode_id,
        scene_id=scene_id,
        instruction_text="Walk past the sofa and stop at the door.",
        start_position=(1.0, 0.1, -2.0),
        start_rotation=yaw_to_quaternion(yaw),
        goal_position=(4.0, 0.1, -6.0),
        success_distance=3.0,
        reference_path=((1.0, 0.1, -2.0), (4.0, 0.1, -6.0)),
        geodesic_distance=5.2,
        trajectory_id=77,
        instruction_tokens=(5, 9, 2),
    )


# --- habitat-sim configuration ----------------------------------------------------------------------


def test_vlnce_defaults_become_habitat_sim_values():
    settings = habitat_settings(AgentSpec(), SimConfig(backend="habitat"), "scenes/mp3d/a/a.glb")
    assert dataclasses.asdict(settings.backend) == {
        "scene_id": "scenes/mp3d/a/a.glb",
        "scene_dataset_config_file": "default",
        "gpu_device_id": 0,
        "allow_sliding": True,
        "enable_physics": False,
        "load_semantic_mesh": False,  # habitat-sim's default is on, and it finds MP3D's semantic mesh itself
    }
    agent = settings.agent
    assert (agent.height, agent.radius) == (1.5, 0.1)
    assert [(a.name, a.amount) for a in agent.actions] == [
        ("move_forward", 0.25),
        ("turn_left", 15.0),
        ("turn_right", 15.0),
    ]
    [rgb] = agent.sensors
    assert (rgb.uuid, rgb.sensor_type, rgb.resolution, rgb.position, rgb.hfov_deg) == (
        RGB_UUID,
        "COLOR",
        (256, 256),
        (0.0, 1.25, 0.0),
        90.0,
    )


def test_every_value_comes_from_the_spec_and_sim_config():
    cfg = SimConfig(backend="habitat", depth=True, gpu_device_id=3, scene_dataset="mp3d.scene_dataset_config.json")
    settings = habitat_settings(ODD_SPEC, cfg, "x.glb")
    assert settings.backend.gpu_device_id == 3
    assert settings.backend.scene_dataset_config_file == "mp3d.scene_dataset_config.json"
    assert (settings.agent.height, settings.agent.radius) == (1.6, 0.2)
    assert {a.name: a.amount for a in settings.agent.actions} == {
        "move_forward": 0.3,
        "turn_left": 30.0,
        "turn_right": 30.0,
    }
    rgb, depth = settings.agent.sensors
    assert (rgb.uuid, rgb.sensor_type, depth.uuid, depth.sensor_type) == (RGB_UUID, "COLOR", DEPTH_UUID, "DEPTH")
    for sensor in (rgb, depth):
        assert sensor.resolution == (240, 320)  # habitat-sim wants (height, width)
        assert sensor.position == (0.0, 1.1, 0.0)
        assert sensor.hfov_deg == 120.0


def test_paper_preset_reaches_the_camera():
    cfg = build_config(preset="paper", overrides={"sim.backend": "habitat"})
    [rgb] = habitat_settings(cfg.spec, cfg.sim, "x.glb").agent.sensors
    assert (rgb.resolution, rgb.hfov_deg) == ((256, 256), 120.0)
    assert PRESETS["paper"]["spec.hfov_deg"] == rgb.hfov_deg


# --- actions ----------------------------------------------------------------------------------------


def test_moving_actions_map_to_habitat_names_and_back():
    names = {Action.MOVE_FORWARD: "move_forward", Action.TURN_LEFT: "turn_left", Action.TURN_RIGHT: "turn_right"}
    for action, name in names.items():  # habitat-sim's action names
        key = action_key(action)
        assert key == name
        assert action_from_habitat(key) is action
        assert action_from_habitat(action.habitat_id) is action
    assert action_from_habitat("stop") is Action.STOP
    assert action_from_habitat(0) is Action.STOP


def test_stop_has_no_habitat_sim_control_and_bad_keys_are_rejected():
    with pytest.raises(ValueError, match="no 'stop' control"):
        action_key(Action.STOP)
    with pytest.raises(ValueError, match="move_forward"):
        action_from_habitat("move_backward")
    with pytest.raises(ValueError):
        action_from_habitat(7)
    with pytest.raises(ValueError):
        action_from_habitat(True)


# --- quaternions ------------------------------------------------------------------------------------

unit_quaternions = (
    st.tuples(*[st.floats(-1.0, 1.0, allow_nan=False)] * 4)
    .filter(lambda q: math.sqrt(sum(v * v for v in q)) > 0.1)
    .map(lambda q: tuple(v / math.sqrt(sum(u * u for u in q)) for v in q))
)


def test_orders_are_swapped_not_shuffled():
    assert xyzw_to_wxyz((0.0, 0.6, 0.0, 0.8)) == (0.8, 0.0, 0.6, 0.0)
    assert wxyz_to_xyzw((0.8, 0.0, 0.6, 0.0)) == (0.0, 0.6, 0.0, 0.8)
    assert xyzw_to_wxyz((0.0, 0.0, 0.0, 1.0)) == (1.0, 0.0, 0.0, 0.0)  # identity: w is 1 in both


@given(unit_quaternions)
def test_round_trips_in_both_orders(q):
    assert wxyz_to_xyzw(xyzw_to_wxyz(q)) == pytest.approx(q)
    assert xyzw_to_wxyz(wxyz_to_xyzw(q)) == pytest.approx(q)


def test_non_unit_or_malformed_quaternions_are_rejected():
    with pytest.raises(ValueError, match="unit quaternion"):
        xyzw_to_wxyz((0.0, 0.0, 0.0, 2.0))
    with pytest.raises(ValueError, match="4 finite numbers"):
        wxyz_to_xyzw((1.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="4 finite numbers"):
        xyzw_to_wxyz((math.nan, 0.0, 0.0, 1.0))


def _hamilton(p, q):
    """Product of two (w, x, y, z) quaternions (numpy-quaternion's order), written out independently of core."""
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return (
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    )


def _rotate_wxyz(q, v):
    w, x, y, z = q
    _, rx, ry, rz = _hamilton(_hamilton(q, (0.0, *v)), (w, -x, -y, -z))
    return (rx, ry, rz)


def _habitat_forward(start_rotation_xyzw):
    """Where habitat-sim's move_forward goes: the agent's local -Z turned by the quaternion it was given."""
    return _rotate_wxyz(xyzw_to_wxyz(start_rotation_xyzw), (0.0, 0.0, -1.0))


def test_a_left_yaw_of_90_degrees_faces_minus_x_on_both_backends():
    start_rotation = yaw_to_quaternion(math.pi / 2)  # as written in an episode file
    dx, dz = forward_delta(quaternion_to_yaw(start_rotation), 1.0)  # the embedded simulator's step
    assert (dx, dz) == pytest.approx((-1.0, 0.0), abs=1e-12)
    assert _habitat_forward(start_rotation) == pytest.approx((-1.0, 0.0, 0.0), abs=1e-12)


def test_swapping_the_order_would_be_caught():
    # The classic bug: handing [x, y, z, w] to numpy-quaternion unchanged reads w as x. For a pure yaw the
    # misread is a half turn about a horizontal axis: it still looks the right way, but upside down.
    start_rotation = yaw_to_quaternion(math.radians(30.0))
    up = (0.0, 1.0, 0.0)
    assert _rotate_wxyz(xyzw_to_wxyz(start_rotation), up) == pytest.approx(up, abs=1e-12)
    assert _rotate_wxyz(start_rotation, up) == pytest.approx((0.0, -1.0, 0.0), abs=1e-12)


@given(st.floats(-math.pi + 1e-6, math.pi, allow_nan=False))
def test_an_episode_start_rotation_means_the_same_heading_on_both_backends(yaw):
    start_rotation = yaw_to_quaternion(yaw)
    # Habitat: file -> numpy-quaternion order -> agent state -> back -> heading.
    read_back = wxyz_to_xyzw(xyzw_to_wxyz(start_rotation))
    assert quaternion_to_yaw(read_back) == pytest.approx(quaternion_to_yaw(start_rotation), abs=1e-9)
    # Both move the same way: the embedded step and habitat's rotated -Z agree.
    dx, dz = forward_delta(quaternion_to_yaw(start_rotation), 1.0)
    hx, hy, hz = _habitat_forward(start_rotation)
    assert (hx, hy, hz) == pytest.approx((dx, 0.0, dz), abs=1e-9)
    assert (hx, hy, hz) == pytest.approx(forward_vector(yaw), abs=1e-9)
    # And habitat's camera stays upright (the order swap would flip it).
    up = (0.0, 1.0, 0.0)
    assert _rotate_wxyz(xyzw_to_wxyz(start_rotation), up) == pytest.approx(up, abs=1e-9)


def test_habitat_turn_left_adds_to_the_heading():
    # habitat-sim's turn_left rotates the body about its local +Y by +amount degrees.
    yaw, turn = 0.4, math.radians(15.0)
    body = xyzw_to_wxyz(yaw_to_quaternion(yaw))
    turned = _hamilton(body, (math.cos(turn / 2), 0.0, math.sin(turn / 2), 0.0))
    assert quaternion_to_yaw(wxyz_to_xyzw(turned)) == pytest.approx(yaw + turn, abs=1e-12)


# --- scenes -----------------------------------------------------------------------------------------


def test_scene_paths_follow_vlnce_and_habitat_lab(tmp_path):
    assert mp3d_scene_id("zsNo4HB9uLZ") == "mp3d/zsNo4HB9uLZ/zsNo4HB9uLZ.glb"
    expected = tmp_path / "mp3d" / "zsNo4HB9uLZ" / "zsNo4HB9uLZ.glb"
    assert scene_path("mp3d/zsNo4HB9uLZ/zsNo4HB9uLZ.glb", tmp_path) == expected
    assert scene_path("data/scene_datasets/mp3d/zsNo4HB9uLZ/zsNo4HB9uLZ.glb", tmp_path) == expected
    assert scene_path(str(expected), "elsewhere") == expected


def test_resolve_scene_finds_the_file_or_names_the_one_expected(tmp_path):
    scene = tmp_path / "mp3d" / "abc" / "abc.glb"
    with pytest.raises(ConfigError) as info:
        resolve_scene("mp3d/abc/abc.glb", tmp_path)
    assert f"expected the file {scene}" in str(info.value)
    assert "sim.scenes_dir" in str(info.value) and "mp3d/<scan>/<scan>.glb" in str(info.value)
    scene.parent.mkdir(parents=True)
    scene.write_bytes(b"glTF")
    assert resolve_scene("mp3d/abc/abc.glb", tmp_path) == scene


def test_embedded_house_episodes_are_pointed_to_the_house_backend(tmp_path):
    with pytest.raises(ConfigError, match="--sim house"):
        resolve_scene("house/12", tmp_path)


def test_check_scenes_lists_every_missing_scene_at_once(tmp_path):
    present = tmp_path / "mp3d" / "ok" / "ok.glb"
    present.parent.mkdir(parents=True)
    present.write_bytes(b"glTF")
    navmesh_path(present).write_bytes(b"navmesh")
    episodes = [
        _episode("1", "mp3d/gone1/gone1.glb"),
        _episode("2", "mp3d/ok/ok.glb"),
        _episode("3", "mp3d/gone2/gone2.glb"),
        _episode("4", "mp3d/gone1/gone1.glb"),
    ]
    with pytest.raises(ConfigError) as info:
        check_scenes(episodes, tmp_path)
    message = str(info.value)
    assert "2 of 3 scenes" in message and "3 episodes cannot run" in message
    assert f"{tmp_path / 'mp3d' / 'gone1' / 'gone1.glb'}  (2 episodes" in message
    assert f"{tmp_path / 'mp3d' / 'gone2' / 'gone2.glb'}  (1 episode," in message
    assert str(present) not in message
    assert check_scenes(episodes[1:2], tmp_path) == [present]


def test_check_scenes_caps_a_long_list(tmp_path):
    episodes = [_episode(str(i), mp3d_scene_id(f"s{i}")) for i in range(MISSING_SCENES_LISTED + 5)]
    with pytest.raises(ConfigError) as info:
        check_scenes(episodes, tmp_path)
    assert "... and 5 more" in str(info.value)
    assert str(tmp_path / "mp3d" / f"s{MISSING_SCENES_LISTED}") not in str(info.value)


# --- pathfinder results -----------------------------------------------------------------------------


def test_pathfinder_failures_become_inf_and_empty():
    assert geodesic_from(False, 4.0) == math.inf
    assert geodesic_from(True, math.inf) == math.inf
    assert geodesic_from(True, math.nan) == math.inf
    assert geodesic_from(True, 4.5) == 4.5
    assert path_from(False, 4.0, [(0, 0, 0), (1, 0, 0)]) == []
    assert path_from(True, math.inf, [(0, 0, 0)]) == []
    assert path_from(True, 1.0, [(0, 0, 0), (1.0, 0.5, 0)]) == [(0.0, 0.0, 0.0), (1.0, 0.5, 0.0)]


# --- habitat-lab cross-check ------------------------------------------------------------------------


def test_habitat_lab_overrides_carry_the_spec_and_vlnce_settings():
    cfg = apply_overrides(
        build_config(preset="paper"),
        {"sim.backend": "habitat-lab", "sim.gpu_device_id": "2", "sim.depth": "true", "sim.scene_dataset": "mp3d.json"},
    )
    overrides = habitat_lab_overrides(cfg.spec, cfg.sim)
    assert len(overrides) == len({o.split("=")[0] for o in overrides})  # each key once
    values = dict(o.split("=", 1) for o in overrides)
    sensors = "habitat.simulator.agents.main_agent.sim_sensors"
    assert values["habitat.environment.iterator_options.shuffle"] == "False"
    assert values["habitat.task.measurements.success.success_distance"] == "3.0"
    assert values["habitat.simulator.forward_step_size"] == "0.25"
    assert values["habitat.simulator.turn_angle"] == "15"
    assert values["habitat.simulator.habitat_sim_v0.gpu_device_id"] == "2"
    assert values["habitat.simulator.habitat_sim_v0.allow_sliding"] == "True"
    assert values["habitat.simulator.default_agent_navmesh"] == "False"
    assert values["habitat.simulator.scene_dataset"] == "mp3d.json"
    assert values["habitat.simulator.agents.main_agent.height"] == "1.5"
    assert values["habitat.simulator.agents.main_agent.radius"] == "0.1"
    for sensor in ("rgb_sensor", "depth_sensor"):
        assert values[f"{sensors}.{sensor}.width"] == "256"
        assert values[f"{sensors}.{sensor}.height"] == "256"
        assert values[f"{sensors}.{sensor}.hfov"] == "120"
        assert values[f"{sensors}.{sensor}.position"] == "[0.0,1.25,0.0]"
    assert values[f"{sensors}.depth_sensor.normalize_depth"] == "False"


def test_habitat_lab_renders_no_depth_unless_asked():
    overrides = habitat_lab_overrides(AgentSpec(), SimConfig(backend="habitat-lab"))
    sensors = "habitat.simulator.agents.main_agent.sim_sensors"
    assert f"~{sensors}.depth_sensor" in overrides  # deleted from the benchmark's rgbd_agent
    assert not [o for o in overrides if o.startswith(f"{sensors}.depth_sensor")]
    assert f"{sensors}.rgb_sensor.width=256" in overrides
    assert "habitat.simulator.scene_dataset=default" in overrides


def test_habitat_lab_success_distance_is_configurable():
    cfg = SimConfig(backend="habitat-lab", habitat_lab_success_distance=0.2)
    assert "habitat.task.measurements.success.success_distance=0.2" in habitat_lab_overrides(AgentSpec(), cfg)


def test_habitat_lab_rejects_fractional_degrees():
    with pytest.raises(ConfigError, match=r"spec\.turn_deg.*whole degrees"):
        habitat_lab_overrides(AgentSpec(turn_deg=12.5), SimConfig())
    with pytest.raises(ConfigError, match=r"spec\.hfov_deg"):
        habitat_lab_overrides(AgentSpec(hfov_deg=79.5), SimConfig())


def test_lab_episode_fields_keep_habitat_lab_conventions():
    episode = _episode("42", "mp3d/abc/abc.glb", yaw=math.pi / 2)
    fields = lab_episode_fields(episode, "/data/mp3d/abc/abc.glb", "mp3d.scene_dataset_config.json")
    assert fields["episode_id"] == "42"
    assert fields["scene_id"] == "/data/mp3d/abc/abc.glb"
    assert fields["scene_dataset_config"] == "mp3d.scene_dataset_config.json"  # Env takes it over the config's
    assert fields["start_rotation"] == pytest.approx([0.0, math.sqrt(0.5), 0.0, math.sqrt(0.5)])  # x, y, z, w
    assert fields["start_position"] == [1.0, 0.1, -2.0]
    assert fields["goals"] == [{"position": [4.0, 0.1, -6.0], "radius": 3.0}]
    assert fields["reference_path"] == [[1.0, 0.1, -2.0], [4.0, 0.1, -6.0]]
    assert fields["instruction"] == {
        "instruction_text": "Walk past the sofa and stop at the door.",
        "instruction_tokens": [5, 9, 2],
    }
    assert (fields["trajectory_id"], fields["info"]) == (77, {"geodesic_distance": 5.2})


# --- without habitat-sim ----------------------------------------------------------------------------

needs_no_habitat = pytest.mark.skipif(
    importlib.util.find_spec("habitat_sim") is not None, reason="habitat-sim is installed here"
)


@needs_no_habitat
@pytest.mark.parametrize("backend", ["habitat", "habitat-lab"])
def test_missing_habitat_sim_fails_at_construction_with_the_conda_command(backend):
    from plugnav.sim.factory import make_simulator

    with pytest.raises(MissingDependency) as info:
        make_simulator(SimConfig(backend=backend), AgentSpec())
    message = str(info.value)
    assert "habitat_sim" in message
    assert "conda install habitat-sim headless -c conda-forge -c aihabitat" in message


@needs_no_habitat
def test_the_factory_reports_the_missing_install_too():
    from plugnav.sim.factory import make_simulator

    with pytest.raises(MissingDependency, match="conda install habitat-sim"):
        make_simulator(SimConfig(backend="habitat"), AgentSpec())
