"""Body names -> fleet ids, and the mocap frame -> the fleet's world frame."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scaffold_agents.errors import UserError
from scaffold_agents.mocap.geometry import FrameTransform, quat_multiply, quat_to_matrix
from scaffold_agents.mocap.naming import BodyMap, parse_map
from tests.mocap.fleets import fleet_text
from scaffold_agents.runtime.config import parse_fleet

FLEET = parse_fleet(fleet_text())


def test_default_map_is_every_robot_and_human_by_name():
    body_map = BodyMap.from_fleet(FLEET)
    assert body_map.ids_by_name == {"cf1": "cf1", "cf2": "cf2", "h1": "h1"}
    assert body_map.kinds == {"cf1": "robot", "cf2": "robot", "h1": "human"}
    assert body_map.id_for("wand") is None


def test_explicit_map_replaces_the_name_match():
    body_map = BodyMap.from_fleet(FLEET, parse_map(["Drone01=cf1, Helmet A=h1", "cf1=cf2"]))
    assert body_map.id_for("Drone01") == "cf1"
    assert body_map.id_for("Helmet A") == "h1"
    assert body_map.id_for("cf1") == "cf2"  # the body named cf1 now feeds cf2 ...
    assert body_map.id_for("cf2") is None  # ... and nothing named cf2 does
    assert body_map.id_for("h1") is None


@pytest.mark.parametrize("specs, message", [
    (["cf1"], "expected MOCAP_NAME=ID"),
    (["a=cf1,a=cf2"], "mapped twice"),
    (["a=cf1,b=cf1"], "both map to 'cf1'"),
    (["a=cf9"], "not a robot or human"),
])
def test_bad_maps_are_user_errors(specs, message):
    with pytest.raises(UserError, match=message):
        BodyMap.from_fleet(FLEET, parse_map(specs))


unit = st.floats(-1, 1)


@given(q=st.tuples(unit, unit, unit, unit), yaw=st.floats(-4, 4), up=st.sampled_from(["z", "y"]),
       p=st.tuples(*[st.floats(-10, 10)] * 3), o=st.tuples(*[st.floats(-10, 10)] * 3))
@settings(max_examples=100, deadline=None)
def test_orientation_and_position_transform_consistently(q, yaw, up, p, o):
    norm = math.sqrt(sum(c * c for c in q))
    if norm < 0.1:
        return
    q = tuple(c / norm for c in q)
    transform = FrameTransform(o, yaw, up)
    # A point fixed on the body, seen in the mocap frame and in the world frame, must agree.
    offset_body = np.array([0.1, -0.2, 0.3])
    body_rot_mocap = quat_to_matrix(q)
    point_mocap = np.array(p) + body_rot_mocap @ (
        offset_body if up == "z" else quat_to_matrix((math.sqrt(0.5), math.sqrt(0.5), 0, 0)).T @ offset_body)
    x, y, z, w = transform.orientation(q)
    assert math.isclose(x * x + y * y + z * z + w * w, 1.0, rel_tol=1e-9)
    world_point = np.array(transform.position(p)) + quat_to_matrix((w, x, y, z)) @ offset_body
    assert np.allclose(world_point, transform.position(tuple(point_mocap)), atol=1e-9)


def test_y_up_stream_maps_up_to_z():
    t = FrameTransform(up="y")
    assert np.allclose(t.position((1.0, 2.0, 3.0)), (1.0, -3.0, 2.0))
    # A body lying level in a y-up system is level in ours.
    assert np.allclose(t.orientation((1.0, 0.0, 0.0, 0.0)), (0.0, 0.0, 0.0, 1.0))


def test_yaw_and_origin():
    t = FrameTransform((4.0, 3.0, 0.0), math.pi / 2)
    assert np.allclose(t.position((1.0, 0.0, 0.5)), (4.0, 4.0, 0.5))
    qx, qy, qz, qw = t.orientation((1.0, 0.0, 0.0, 0.0))
    assert np.allclose(quat_to_matrix((qw, qx, qy, qz)) @ [1, 0, 0], [0, 1, 0])


def test_quaternion_product_matches_matrices():
    a = (math.cos(0.3), math.sin(0.3), 0.0, 0.0)
    b = (math.cos(0.2), 0.0, 0.0, math.sin(0.2))
    assert np.allclose(quat_to_matrix(quat_multiply(a, b)), quat_to_matrix(a) @ quat_to_matrix(b))
