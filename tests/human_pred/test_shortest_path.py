"""Walking distances around boxes: exact values, no path through a wall."""

from __future__ import annotations

import numpy as np
import pytest

from scaffold_agents.human_pred.shortest_path import VisibilityGraph, segments_clear

BOX = ((11.0, 8.5), (14.0, 11.5))


def test_free_space_distance_is_euclidean():
    graph = VisibilityGraph((0, 0), (25, 20), [], clearance=0.3)
    points = np.array([[1.0, 1.0], [20.0, 3.0], [12.5, 19.0]])
    d = graph.distances(points, [(24.0, 19.0)])[0]
    assert np.allclose(d, np.linalg.norm(points - [24.0, 19.0], axis=1))


def test_detour_around_a_box_has_the_analytic_length():
    c = 0.3
    graph = VisibilityGraph((0, 0), (25, 20), [BOX], clearance=c)
    # Straight across the box's middle: around either side via two offset corners.
    start, goal = np.array([9.0, 10.0]), np.array([16.0, 10.0])
    corner_a = np.array([11.0 - c, 8.5 - c])
    corner_b = np.array([14.0 + c, 8.5 - c])
    expected = np.linalg.norm(corner_a - start) + np.linalg.norm(corner_b - corner_a) + np.linalg.norm(goal - corner_b)
    assert graph.distance(start[None], graph.routes_to(tuple(goal)))[0] == pytest.approx(expected, rel=1e-12)
    assert expected > np.linalg.norm(goal - start) + 1.0


def test_path_never_crosses_an_obstacle():
    boxes = [BOX, ((5.0, 5.0), (7.5, 6.0)), ((17.5, 14.0), (20.0, 15.0))]
    graph = VisibilityGraph((0, 0), (25, 20), boxes, clearance=0.3)
    rng = np.random.default_rng(0)
    for _ in range(30):
        start, goal = rng.uniform([0, 0], [25, 20], size=(2, 2))
        if any(np.all((p > np.array(lo)) & (p < np.array(hi))) for p in (start, goal) for lo, hi in boxes):
            continue
        path = graph.path(tuple(start), tuple(goal))
        assert np.allclose(path[0], start) and np.allclose(path[-1], goal)
        legs = segments_clear(np.ascontiguousarray(path[:-1]), np.ascontiguousarray(path[1:]), graph.boxes)
        assert np.diag(legs).all(), "a leg of the path goes through a box"
        length = np.linalg.norm(np.diff(path, axis=0), axis=1).sum()
        assert length == pytest.approx(graph.distance(start[None], graph.routes_to(tuple(goal)))[0])


def test_inside_an_obstacle_or_walled_off_is_infinite():
    # A wall across the whole arena cuts it in two.
    wall = ((4.0, -1.0), (5.0, 11.0))
    graph = VisibilityGraph((0, 0), (10, 10), [wall], clearance=0.3)
    d = graph.distances(np.array([[4.5, 5.0], [8.0, 5.0], [1.0, 5.0]]), [(1.0, 1.0)])[0]
    assert np.isinf(d[0]) and np.isinf(d[1]) and np.isfinite(d[2])


def test_distance_is_one_lipschitz_between_mutually_visible_points():
    graph = VisibilityGraph((0, 0), (25, 20), [BOX], clearance=0.3)
    rng = np.random.default_rng(1)
    p = rng.uniform([0, 0], [25, 20], size=(400, 2))
    q = p + rng.normal(0, 0.3, size=p.shape)
    d = graph.distances(np.vstack([p, q]), [(24.0, 2.0)])[0]
    dp, dq = d[:400], d[400:]
    ok = np.isfinite(dp) & np.isfinite(dq) & np.diag(segments_clear(p, q, graph.boxes))
    assert ok.sum() > 300
    assert np.all(np.abs(dp[ok] - dq[ok]) <= np.linalg.norm(p - q, axis=1)[ok] + 1e-9)
