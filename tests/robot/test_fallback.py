"""Waiting places and landing spots: where a robot goes when its goal cannot be had now."""

from __future__ import annotations

import numpy as np
import pytest

from scaffold_agents.human_pred.shortest_path import VisibilityGraph
from scaffold_agents.robot.planner.fallback import (
    WaitingMap,
    landing_candidates,
    landing_spot,
    near_any,
    pair_detours,
    people_traffic,
    waiting_place,
)

# Two 5 x 6 m rooms side by side, joined by a 1.2 m doorway in the wall at x = 5.
WALL = [((4.9, 0.0), (5.1, 2.4)), ((4.9, 3.6), (5.1, 6.0))]
DOORS = np.array([[0.5, 1.0], [0.5, 5.0], [9.5, 1.0], [9.5, 5.0]])


def _traffic(points: np.ndarray, detour_m: float = 1.0) -> np.ndarray:
    graph = VisibilityGraph((0.0, 0.0), (10.0, 6.0), WALL, 0.3)
    return people_traffic(graph.distances(points, DOORS), graph.distances(DOORS, DOORS), detour_m)


def test_the_doorway_between_two_rooms_carries_the_most_traffic_and_the_far_corners_little():
    doorway, corner_w, corner_e, mid_wall = (5.0, 3.0), (0.3, 3.0), (9.7, 3.0), (2.5, 5.8)
    traffic = _traffic(np.array([doorway, corner_w, corner_e, mid_wall]))
    # Every pair of doors in different rooms (4 of 6) passes the doorway.
    assert traffic[0] == pytest.approx(4 / 6)
    assert traffic[0] > traffic[1:].max()


def test_a_point_on_the_straight_way_between_two_doors_has_no_detour_and_one_aside_has_one():
    points = np.array([[2.5, 1.0], [2.5, 3.0]])
    graph = VisibilityGraph((0.0, 0.0), (10.0, 6.0), [], 0.3)
    doors = DOORS[[0, 1]]  # (0.5, 1) and (0.5, 5): their straight way is x = 0.5
    detour = pair_detours(graph.distances(points, doors), graph.distances(doors, doors))[0]
    assert detour[0] == pytest.approx(2.0 + np.hypot(2.0, 4.0) - 4.0)
    on_way = pair_detours(graph.distances(np.array([[0.5, 3.0]]), doors), graph.distances(doors, doors))[0]
    assert on_way[0] == pytest.approx(0.0, abs=1e-9)
    assert detour[1] == pytest.approx(2 * np.hypot(2.0, 2.0) - 4.0)


def test_no_pair_of_doors_means_no_traffic():
    assert people_traffic(np.zeros((1, 3)), np.zeros((1, 1)), 1.0).tolist() == [0.0, 0.0, 0.0]


def _map(traffic, free=None):
    points = np.array([[1.0, 0.0], [3.0, 0.0], [6.0, 0.0]])
    traffic = np.asarray(traffic, dtype=float)
    free = np.ones(3, dtype=bool) if free is None else np.asarray(free)
    return WaitingMap(points, free, traffic)


def test_a_waiting_place_trades_a_little_flight_for_much_less_traffic():
    waiting = _map([1.0, 0.0, 0.0])
    place = waiting_place(waiting, np.array([0.5, 0.0]), np.array([0.0, 0.0]), np.zeros(3, dtype=bool), reach_m=10.0)
    assert place.tolist() == [3.0, 0.0]  # not the nearest (a doorway), not the farthest quiet one


def test_a_waiting_place_is_near_the_robot_when_one_is_free_however_quiet_the_far_ones_are():
    waiting = _map([0.4, 0.0, 0.0])
    place = waiting_place(waiting, np.array([0.5, 0.0]), np.array([6.0, 0.0]), np.zeros(3, dtype=bool), reach_m=1.0)
    assert place.tolist() == [1.0, 0.0]
    crowded = np.array([True, False, False])  # nothing near is usable: the next ring
    place = waiting_place(waiting, np.array([0.5, 0.0]), np.array([6.0, 0.0]), crowded, reach_m=1.5)
    assert place.tolist() == [3.0, 0.0]


def test_a_waiting_place_is_never_where_most_people_must_pass_while_another_is_usable():
    waiting = _map([0.6, 0.45, 0.0])  # the nearest is a corridor: most door pairs pass through it
    place = waiting_place(waiting, np.array([0.9, 0.0]), np.array([6.0, 0.0]), np.zeros(3, dtype=bool), reach_m=1.0)
    assert place.tolist() == [3.0, 0.0]  # the next ring, not the corridor next to the robot
    only = waiting_place(waiting, np.array([0.9, 0.0]), np.zeros(2), np.array([False, True, True]))
    assert only.tolist() == [1.0, 0.0]  # nothing else usable: better the corridor than no place


def test_a_waiting_place_is_never_where_people_are_predicted_nor_in_an_obstacle():
    waiting = _map([0.0, 0.0, 0.0], free=[True, False, True])
    place = waiting_place(waiting, np.array([0.5, 0.0]), np.array([0.0, 0.0]), np.array([True, False, False]))
    assert place.tolist() == [6.0, 0.0]
    assert waiting_place(waiting, np.zeros(2), np.zeros(2), np.array([True, False, True])) is None


def test_landing_candidates_lie_within_the_radius_nearest_first_and_leave_out_the_pad():
    candidates = landing_candidates(np.array([2.0, 2.0]), 1.0, 0.25)
    dist = np.hypot(*(candidates - [2.0, 2.0]).T)
    assert dist.min() > 0 and dist.max() <= 1.0 + 1e-9
    assert np.all(np.diff(dist) >= -1e-12)
    assert landing_candidates(np.array([2.0, 2.0]), 0.0, 0.25).shape == (0, 2)


def test_a_landing_spot_is_free_uncrowded_and_clear_of_the_other_pads():
    candidates = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    free = np.array([False, True, True, True])
    crowded = np.array([False, True, False, False])
    other_pads = np.array([[-1.2, 0.0]])
    spot = landing_spot(candidates, free, crowded, other_pads, pad_clearance_m=0.5)
    assert spot.tolist() == [0.0, -1.0]
    assert landing_spot(candidates, free, np.ones(4, dtype=bool), other_pads, 0.5) is None


def test_points_near_a_peer_are_taken_so_robots_do_not_wait_next_to_each_other():
    points = np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0]])
    assert near_any(points, np.array([[0.5, 0.2]]), 0.8).tolist() == [True, True, False]
    assert near_any(points, np.zeros((0, 2)), 0.8).tolist() == [False, False, False]
