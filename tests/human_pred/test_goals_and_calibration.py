"""Goals from track ends; credible sets."""

from __future__ import annotations

import numpy as np
import pytest

from scaffold_agents.human_pred.calibration import CoverageTally, credible_set
from scaffold_agents.human_pred.goals import infer_goals


def test_goals_are_found_at_the_far_edge_of_each_exit():
    rng = np.random.default_rng(0)
    exits = np.array([[0.0, 5.0], [10.0, 5.0], [5.0, 0.0]])
    tracks = []
    for _ in range(60):
        a, b = rng.choice(3, size=2, replace=False)
        start = exits[a] + rng.normal(0, 0.3, 2)
        end = exits[b] + rng.normal(0, 0.3, 2)
        tracks.append(np.linspace(start, end, 30))
    tracks.append(np.tile([[5.0, 5.0]], (30, 1)))  # someone standing: not a goal
    goals = infer_goals(tracks)
    assert len(goals) == 3
    for exit_ in exits:
        assert np.min(np.linalg.norm(goals - exit_, axis=1)) < 1.2
    centre = exits.mean(axis=0)
    # Pushed outward: farther from the centre than the exit areas' middles.
    nearest = np.array([goals[np.argmin(np.linalg.norm(goals - e, axis=1))] for e in exits])
    assert np.all(np.linalg.norm(nearest - centre, axis=1) > np.linalg.norm(exits - centre, axis=1))


def test_no_crossing_tracks_is_an_error():
    with pytest.raises(ValueError):
        infer_goals([np.zeros((10, 2))])


def test_credible_set_is_the_smallest_holding_the_mass():
    rng = np.random.default_rng(1)
    occ = rng.dirichlet(np.ones(100) * 0.3).reshape(10, 10)
    mask = credible_set(occ, 0.95)
    assert occ[mask].sum() >= 0.95 - 1e-12
    smallest_inside = occ[mask].min()
    assert occ[mask].sum() - smallest_inside < 0.95
    assert occ[~mask].max(initial=0.0) <= smallest_inside


def test_credible_set_when_mass_leaked_takes_every_cell_with_mass():
    occ = np.zeros((4, 4))
    occ[0, 0], occ[1, 1] = 0.5, 0.3  # 0.2 leaked
    mask = credible_set(occ, 0.95)
    assert mask.sum() == 2


def test_tally_summary_keys():
    tally = CoverageTally((1.0, 2.0))
    assert tally.summary()["coverage_2s"] is None
