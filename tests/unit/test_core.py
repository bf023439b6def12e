import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from plugnav.core import Action
from plugnav.geometry import forward_vector, quaternion_to_yaw, wrap_angle, yaw_to_quaternion


def test_actions_have_habitat_names_and_ids():
    assert [(a.value, a.habitat_id) for a in Action] == [
        ("stop", 0),
        ("move_forward", 1),
        ("turn_left", 2),
        ("turn_right", 3),
    ]
    assert all(Action.from_habitat_id(a.habitat_id) is a for a in Action)
    with pytest.raises(ValueError, match="expected 0, 1, 2 or 3"):
        Action.from_habitat_id(4)


def test_yaw_zero_is_identity_and_looks_along_minus_z():
    assert yaw_to_quaternion(0.0) == (0.0, 0.0, 0.0, 1.0)
    assert forward_vector(0.0) == pytest.approx((0.0, 0.0, -1.0))


def test_left_turn_of_90_degrees_faces_minus_x():
    q = yaw_to_quaternion(math.pi / 2)
    assert q == pytest.approx((0.0, math.sqrt(0.5), 0.0, math.sqrt(0.5)))
    assert forward_vector(quaternion_to_yaw(q)) == pytest.approx((-1.0, 0.0, 0.0), abs=1e-12)


def test_example_episode_rotation_reads_as_small_yaw():
    # start_rotation of the given r2r_vlnce_example.json: a rotation of ~0.0016 rad about +y
    yaw = quaternion_to_yaw([0.0, 0.0007963267107332633, 0.0, 0.9999996829318346])
    assert yaw == pytest.approx(2 * math.asin(0.0007963267107332633))


@given(st.floats(min_value=-math.pi + 1e-9, max_value=math.pi))
def test_yaw_quaternion_round_trip(yaw):
    q = yaw_to_quaternion(yaw)
    assert sum(v * v for v in q) == pytest.approx(1.0)
    assert quaternion_to_yaw(q) == pytest.approx(yaw, abs=1e-9)


@given(st.floats(min_value=-math.pi, max_value=math.pi))
def test_negated_quaternion_is_the_same_rotation(yaw):
    q = yaw_to_quaternion(yaw)
    assert wrap_angle(quaternion_to_yaw(tuple(-v for v in q)) - yaw) == pytest.approx(0.0, abs=1e-9)


@given(st.floats(min_value=-50.0, max_value=50.0))
def test_wrap_angle_range_and_equivalence(angle):
    wrapped = wrap_angle(angle)
    assert -math.pi < wrapped <= math.pi
    assert math.cos(wrapped) == pytest.approx(math.cos(angle), abs=1e-9)
    assert math.sin(wrapped) == pytest.approx(math.sin(angle), abs=1e-9)
