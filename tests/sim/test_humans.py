"""The crowd simulator on its own: the paper's humans cross the plaza, around furniture and each other."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from scaffold_agents.human_pred.shortest_path import segments_clear
from scaffold_agents.runtime.config import load_fleet
from scaffold_agents.sim.humans import Crowd, SimHuman

PAPER = Path(__file__).resolve().parents[2] / "deploy" / "paper.toml"
# Bodies may touch by at most this much (m); measured: they never do (min gap +0.03 m).
CONTACT_TOLERANCE_M = 0.01


def _box_gap(points, lo, hi):
    nearest = np.clip(points, np.asarray(lo)[:2], np.asarray(hi)[:2])
    return np.linalg.norm(points - nearest, axis=1)


def test_paper_humans_reach_their_goals_without_walking_through_obstacles_or_each_other():
    fleet = load_fleet(PAPER)
    crowd = Crowd.from_fleet(fleet)
    radii = crowd.radius
    starts = crowd.positions.copy()
    goals = np.array([h.goals[-1] for h in fleet.humans])
    robots = np.array([r.start for r in fleet.robots], dtype=float)
    min_gap_humans = np.inf
    min_gap_obstacles = np.inf
    trail = [crowd.positions.copy()]
    t = 0.0
    while t < 60.0 and not crowd.at_goal.all():
        crowd.step(0.02, robots)
        t += 0.02
        p = crowd.positions
        trail.append(p.copy())
        d = np.linalg.norm(p[:, None] - p[None], axis=2) - (radii[:, None] + radii[None])
        np.fill_diagonal(d, np.inf)
        min_gap_humans = min(min_gap_humans, d.min())
        for o in fleet.obstacles:
            min_gap_obstacles = min(min_gap_obstacles, (_box_gap(p, o.min, o.max) - radii).min())
        assert np.all(p - radii[:, None] >= np.array(fleet.arena.min[:2]) - 1e-9)
        assert np.all(p + radii[:, None] <= np.array(fleet.arena.max[:2]) + 1e-9)
    assert crowd.at_goal.all(), f"still walking after 60 s: {np.array(crowd.ids)[~crowd.at_goal]}"
    assert t < 45.0
    assert min_gap_humans > -CONTACT_TOLERANCE_M, f"humans overlapped by {-min_gap_humans:.3f} m"
    assert min_gap_obstacles > -CONTACT_TOLERANCE_M, f"a human entered an obstacle by {-min_gap_obstacles:.3f} m"
    assert np.all(crowd.goals_reached == 1)
    # They did cross the plaza, and every 20 ms move missed the furniture.
    trail = np.array(trail)
    assert np.all(np.linalg.norm(trail.max(axis=0) - trail.min(axis=0), axis=1) > 0.8 * np.linalg.norm(goals - starts, axis=1))
    boxes = np.array([[o.min[:2], o.max[:2]] for o in fleet.obstacles], dtype=float)
    for h in range(len(radii)):
        legs = segments_clear(np.ascontiguousarray(trail[:-1, h]), np.ascontiguousarray(trail[1:, h]), boxes)
        assert np.diag(legs).all()


def test_a_walker_routes_around_a_wall_instead_of_through_it():
    wall = ((4.0, 0.0), (5.0, 7.0))
    crowd = Crowd([SimHuman("a", (1.0, 2.0), ((8.0, 2.0),), 1.2)], ((0.0, 0.0), (10.0, 10.0)), [wall], seed=0)
    highest = 0.0
    for _ in range(3000):
        crowd.step(0.02)
        highest = max(highest, crowd.positions[0, 1])
        assert _box_gap(crowd.positions, *wall)[0] >= crowd.radius[0] - 1e-9
        if crowd.at_goal[0]:
            break
    assert crowd.at_goal[0]
    assert highest > 7.0  # over the top of the wall


def test_humans_keep_away_from_robots():
    def closest_approach(robot):
        crowd = Crowd([SimHuman("a", (1.0, 5.0), ((9.0, 5.0),), 1.2)], ((0.0, 0.0), (10.0, 10.0)), seed=1)
        closest = np.inf
        for _ in range(1000):
            crowd.step(0.02, robot)
            if robot is not None:
                closest = min(closest, np.linalg.norm(crowd.positions[0] - robot[0, :2]))
        return closest, crowd

    robot = np.array([[5.0, 5.0, 1.0]])
    closest, crowd = closest_approach(robot)
    assert closest > 0.7  # centre to centre; body radii 0.25 + 0.2
    assert crowd.at_goal[0]


def test_same_seed_same_crowd_and_loops_go_round():
    def run(seed):
        crowd = Crowd(
            [SimHuman("a", (1.0, 1.0), ((5.0, 1.0), (1.0, 1.0)), 1.3, after_last_goal="loop"),
             SimHuman("b", (5.0, 1.2), ((1.0, 1.2),), 1.0)],
            ((0.0, 0.0), (6.0, 3.0)),
            seed=seed,
        )
        for _ in range(1500):
            crowd.step(0.02)
        return crowd

    a, b = run(4), run(4)
    assert np.array_equal(a.positions, b.positions)
    assert a.goals_reached[0] >= 3 and not a.at_goal[0]  # loops: never done
    assert a.at_goal[1]


def test_bad_input_is_refused():
    with pytest.raises(ValueError):
        Crowd([SimHuman("a", (1.0, 1.0), ())], ((0.0, 0.0), (5.0, 5.0)))
    with pytest.raises(ValueError):
        Crowd([SimHuman("a", (1.0, 1.0), ((2.0, 2.0),), after_last_goal="dance")], ((0.0, 0.0), (5.0, 5.0)))
    crowd = Crowd([SimHuman("a", (1.0, 1.0), ((2.0, 2.0),))], ((0.0, 0.0), (5.0, 5.0)))
    with pytest.raises(ValueError):
        crowd.step(0.0)
