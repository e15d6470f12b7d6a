"""The Boltzmann walker: Q from walking distance, probabilities, obstacles."""

from __future__ import annotations

import numpy as np
import pytest

from scaffold_agents.human_pred.model import STAY, ActionSet, boltzmann, q_at_points
from tests.human_pred.conftest import PILLAR


def test_q_scores_the_shortest_path_heading_zero_stay_minus_one(room):
    # Open floor, goal (11.5, 6.5) straight along +x.
    q = q_at_points(room.grid, room.graph, room.goals, room.actions, room.step_length, np.array([[9.0, 6.5]]))[0, 0]
    directions = room.actions.directions
    best = int(np.argmax(q))
    assert np.allclose(directions[best], [1.0, 0.0])
    assert q[best] == pytest.approx(0.0, abs=1e-9)
    assert q[STAY] == -1.0
    backwards = int(np.argmin(np.where(np.isfinite(q), q, np.inf)))
    assert np.allclose(directions[backwards], [-1.0, 0.0])
    assert q[backwards] == pytest.approx(-2.0, abs=1e-9)


def test_moves_into_an_obstacle_or_out_of_the_arena_are_invalid(room):
    (x0, y0), _ = PILLAR
    against_pillar = np.array([[x0 - 0.05, 4.0]])
    q = q_at_points(room.grid, room.graph, room.goals, room.actions, room.step_length, against_pillar)[0, 0]
    east = int(np.flatnonzero(np.all(np.isclose(room.actions.directions, [1.0, 0.0]), axis=1))[0])
    assert q[east] == -np.inf
    corner = np.array([[0.05, 0.05]])
    q = q_at_points(room.grid, room.graph, room.goals, room.actions, room.step_length, corner)[0, 0]
    south_west = int(np.flatnonzero(np.all(np.isclose(room.actions.directions, [-np.sqrt(0.5), -np.sqrt(0.5)]), axis=1))[0])
    assert q[south_west] == -np.inf
    assert q[STAY] == -1.0


def test_the_preferred_heading_goes_around_the_pillar_not_through_it(room):
    # West of the pillar, goal east-north-east behind it: straight east is not the best move.
    q = q_at_points(room.grid, room.graph, room.goals, room.actions, room.step_length, np.array([[4.0, 4.0]]))[0, 0]
    best = room.actions.directions[int(np.argmax(q))]
    assert abs(best[1]) > 0.5, f"best heading {best} walks into the pillar"


def test_boltzmann_probabilities_sum_to_one_and_sharpen_with_beta(room):
    q = q_at_points(room.grid, room.graph, room.goals, room.actions, room.step_length, np.array([[9.0, 6.5]]))[0, 0]
    p = boltzmann(q, np.array([0.05, 1.0, 10.0]))
    assert np.allclose(p.sum(axis=-1), 1.0)
    assert (p >= 0).all() and np.isfinite(p).all()
    assert p[2].max() > 0.85  # near-rational
    assert p[0].max() - p[0][np.isfinite(q)].min() < 0.02  # near-random
    assert np.all(p[:, ~np.isfinite(q)] == 0.0)


def test_action_set_needs_eight_headings():
    assert ActionSet(8).size == 9
    with pytest.raises(ValueError):
        ActionSet(6)
