"""Collision probability: O(1) box queries agree with brute force; conservative off the grid and in time."""

from __future__ import annotations

import numpy as np
import pytest

from scaffold_agents.human_pred.predictor import HumanPredictor
from scaffold_agents.human_pred.risk import CollisionRisk


def _predict(model, start, goal, seconds=1.5, t0=0.0):
    p = HumanPredictor(model)
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    unit = (goal - start) / np.linalg.norm(goal - start)
    t = t0
    for k in range(int(seconds * 100)):
        t = t0 + 0.01 * (k + 1)
        p.observe(t, start + unit * 1.2 * 0.01 * (k + 1))
    return p.predict(t)


@pytest.fixture(scope="module")
def two(room):
    return [_predict(room, (1.0, 6.5), (11.5, 6.5)), _predict(room, (8.0, 1.0), (6.0, 0.5), t0=0.03)]


def brute_force(prediction, k, x0, x1, y0, y1):
    """Mass of every cell overlapping [x0, x1] x [y0, y1], plus the leaked mass if the box leaves the window."""
    occ = prediction.occupancy[k].astype(np.float64)
    h = prediction.resolution
    n = occ.shape[0]
    lo_x = prediction.origin[0] + h * np.arange(n)
    lo_y = prediction.origin[1] + h * np.arange(n)
    # Cell [lo, lo + h) overlaps [x0, x1] when lo <= x1 and lo + h > x0.
    ix = (lo_x <= x1) & (lo_x + h > x0)
    iy = (lo_y <= y1) & (lo_y + h > y0)
    mass = occ[np.ix_(ix, iy)].sum()
    window_hi_x = prediction.origin[0] + h * n
    window_hi_y = prediction.origin[1] + h * n
    if x0 < prediction.origin[0] or y0 < prediction.origin[1] or x1 >= window_hi_x or y1 >= window_hi_y:
        mass += prediction.leaked[k]
    return min(max(mass, 0.0), 1.0)


def test_box_queries_at_step_times_agree_with_brute_force(two):
    risk = CollisionRisk(two)
    rng = np.random.default_rng(0)
    n = 3000
    xy = rng.uniform([-1.0, -1.0], [13.0, 9.0], size=(n, 2))
    hw = rng.uniform(0.05, 1.5, size=(n, 2))
    for h, prediction in enumerate(two):
        k = rng.integers(0, len(prediction.times), size=n)
        t = prediction.times[k]
        got = risk.per_human(xy, t, hw)[h]
        expected = np.array(
            [brute_force(prediction, k[q], *(xy[q, 0] - hw[q, 0], xy[q, 0] + hw[q, 0]), *(xy[q, 1] - hw[q, 1], xy[q, 1] + hw[q, 1]))
             for q in range(n)]
        )
        assert np.abs(got - expected).max() < 1e-6
        assert (got > 0.01).sum() > 50  # the test boxes do hit the predictions


def test_between_steps_is_the_larger_of_two_time_dilated_bounds(two):
    risk = CollisionRisk(two)
    prediction = two[0]
    reach = prediction.reach_speed_mps
    rng = np.random.default_rng(1)
    for _ in range(300):
        k = int(rng.integers(0, len(prediction.times) - 1))
        f = rng.uniform(0.01, 0.99)
        t = prediction.times[k] + f * prediction.time_step
        x, y = rng.uniform([1.0, 4.0], [6.0, 9.0])
        w = rng.uniform(0.1, 0.8)
        r0 = reach * f * prediction.time_step
        r1 = reach * (1 - f) * prediction.time_step
        expected = max(
            brute_force(prediction, k, x - w - r0, x + w + r0, y - w - r0, y + w + r0),
            brute_force(prediction, k + 1, x - w - r1, x + w + r1, y - w - r1, y + w + r1),
        )
        got = risk.per_human(np.array([[x, y]]), np.array([t]), np.array([w, w]))[0, 0]
        assert got == pytest.approx(expected, abs=1e-6)


def test_past_the_horizon_the_risk_grows_and_is_never_silently_zero(two):
    risk = CollisionRisk([two[0]])
    prediction = two[0]
    end = prediction.times[-1]
    occ = prediction.occupancy[-1]
    a, b = np.unravel_index(np.argmax(occ), occ.shape)
    peak = np.array([[prediction.origin[0] + (a + 0.5) * 0.25, prediction.origin[1] + (b + 0.5) * 0.25]])
    hw = np.array([0.3, 0.3])
    values = [risk.probability(peak, np.array([end + dt]), hw)[0] for dt in (0.0, 0.5, 1.0, 3.0, 10.0)]
    assert values[0] > 0.05
    assert all(later >= earlier - 1e-12 for earlier, later in zip(values, values[1:]))
    assert values[-1] > 0.99  # long after the horizon, the human could be anywhere near
    # Also well before the prediction starts: conservative the same way.
    before = risk.probability(peak, np.array([prediction.times[0] - 5.0]), hw)[0]
    assert before > 0.9


def test_off_the_window_only_the_leaked_mass_counts(two):
    prediction = two[0]
    risk = CollisionRisk([prediction])
    far = np.array([[prediction.origin[0] - 5.0, prediction.origin[1] - 5.0]])
    t = np.array([prediction.times[5]])
    assert risk.probability(far, t, np.array([0.5, 0.5]))[0] == pytest.approx(prediction.leaked[5])
    # A box reaching into the window from outside sees the window's mass and the leak.
    inside = np.array([[prediction.position[0], prediction.position[1]]])
    huge = np.array([50.0, 50.0])
    assert risk.probability(inside, t, huge)[0] == pytest.approx(1.0, abs=1e-5)


def test_humans_combine_as_noisy_or(two):
    risk = CollisionRisk(two)
    rng = np.random.default_rng(2)
    xy = rng.uniform([0, 0], [12, 8], size=(500, 2))
    t = rng.uniform(0.0, 3.0, size=500)
    per = risk.per_human(xy, t, np.array([1.0, 1.0]))
    assert np.allclose(risk.probability(xy, t, np.array([1.0, 1.0])), 1 - np.prod(1 - per, axis=0))
    assert np.allclose(risk.probability(xy, t, np.tile([1.0, 1.0], (500, 1))), risk.probability(xy, t, np.array([1.0, 1.0])))


def test_no_humans_means_no_risk_and_bad_queries_are_refused(two):
    empty = CollisionRisk([])
    assert np.array_equal(empty.probability(np.zeros((3, 2)), np.zeros(3), np.array([0.5, 0.5])), np.zeros(3))
    risk = CollisionRisk(two)
    with pytest.raises(ValueError):
        risk.probability(np.array([[np.nan, 1.0]]), np.array([1.0]), np.array([0.5, 0.5]))
    with pytest.raises(ValueError):
        risk.probability(np.zeros((2, 2)), np.zeros(3), np.array([0.5, 0.5]))
    with pytest.raises(ValueError):
        risk.probability(np.zeros((2, 2)), np.zeros(2), np.array([-0.5, 0.5]))
    with pytest.raises(ValueError):
        risk.probability(np.zeros((2, 3)), np.zeros(2), np.array([0.5, 0.5]))
