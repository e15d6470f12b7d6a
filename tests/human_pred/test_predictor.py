"""The per-human predictor: what it learns, what it predicts, and what it refuses."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scaffold_agents.human_pred.calibration import score
from scaffold_agents.human_pred.predictor import (
    HumanPredictor,
    InvalidObservation,
    NoObservation,
    ObservationOutsideArena,
    PredictionError,
)

RATE_HZ = 100.0


def feed(predictor, positions, t0=0.0, rng=None, jitter=0.002):
    """Observe positions (T, 2) at ~100 Hz with jittered stamps; returns the last stamp."""
    rng = rng or np.random.default_rng(0)
    t = t0
    for xy in positions:
        t += 1.0 / RATE_HZ + rng.uniform(-jitter, jitter)
        predictor.observe(t, xy)
    return t


def straight(start, goal, speed, duration):
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    n = int(duration * RATE_HZ)
    unit = (goal - start) / np.linalg.norm(goal - start)
    return start + unit * speed * np.arange(1, n + 1)[:, None] / RATE_HZ


def check_prediction(prediction, model):
    occ = prediction.occupancy
    assert np.isfinite(occ).all() and (occ >= 0).all()
    assert np.allclose(occ.sum(axis=(1, 2)) + prediction.leaked, 1.0, atol=1e-5)
    assert (np.diff(prediction.leaked) >= -1e-12).all()
    # Never inside an obstacle or off the arena.
    size = occ.shape[1]
    i0 = round((prediction.origin[0] - model.grid.origin[0]) / model.grid.resolution)
    j0 = round((prediction.origin[1] - model.grid.origin[1]) / model.grid.resolution)
    gi = i0 + np.arange(size)
    gj = j0 + np.arange(size)
    inside = (gi[:, None] >= 0) & (gi[:, None] < model.grid.shape[0]) & (gj[None] >= 0) & (gj[None] < model.grid.shape[1])
    free = np.zeros((size, size), bool)
    free[inside] = model.grid.free[np.clip(gi, 0, model.grid.shape[0] - 1)[:, None].repeat(size, 1)[inside],
                                   np.clip(gj, 0, model.grid.shape[1] - 1)[None].repeat(size, 0)[inside]]
    assert occ[:, ~free].max(initial=0.0) < 1e-6
    assert np.allclose(np.diff(prediction.times), model.time_step)


def test_straight_walker_gets_the_true_goal_and_a_high_beta(room):
    p = HumanPredictor(room, "walker")
    t = feed(p, straight((1.0, 6.5), (11.5, 6.5), 1.4, 5.0))
    pred = p.predict(t)
    check_prediction(pred, room)
    assert pred.most_likely_goal == (11.5, 6.5)
    assert pred.goal_probabilities[0] > 0.9
    assert pred.beta_probabilities[-1] > 0.8, pred.beta_probabilities
    assert pred.expected_beta > 7.0
    # The mass heads east: the 2 s grid's mean is ~2.8 m ahead (the model's speed).
    occ = pred.occupancy[20]
    xs = pred.origin[0] + (np.arange(occ.shape[0]) + 0.5) * pred.resolution
    mean_x = (occ.sum(axis=1) * xs).sum() / occ.sum()
    assert mean_x - pred.position[0] == pytest.approx(2.8, abs=0.6)


def test_beta_falls_when_the_walk_becomes_erratic(room):
    p = HumanPredictor(room)
    t = feed(p, straight((1.0, 4.0), (4.0, 4.0), 1.4, 2.0))
    confident = p.predict(t).expected_beta
    rng = np.random.default_rng(3)
    pos = np.array([4.0, 4.0])
    path = []
    heading = 0.0
    for _ in range(400):  # 4 s of turning at random every 0.1 s
        if len(path) % 10 == 0:
            heading = rng.uniform(0, 2 * np.pi)
        pos = np.clip(pos + 1.2 / RATE_HZ * np.array([np.cos(heading), np.sin(heading)]), [2.5, 1.0], [4.5, 7.0])
        path.append(pos.copy())
    t = feed(p, np.array(path), t)
    erratic = p.predict(t)
    check_prediction(erratic, room)
    assert erratic.expected_beta < 2.0 < confident


def test_belief_recovers_when_the_human_changes_goal(room):
    p = HumanPredictor(room)
    t = feed(p, straight((3.0, 4.0), (0.5, 7.5), 1.2, 2.0))
    assert p.predict(t).most_likely_goal == (0.5, 7.5)
    here = p.predict(t).position
    t = feed(p, straight(here, (6.0, 0.5), 1.2, 3.0), t)
    assert p.predict(t).most_likely_goal == (6.0, 0.5)


def test_a_turnaround_at_a_door_is_followed_at_once_and_stays_confident(room):
    """Someone who reaches a door and walks straight back: the evidence window restarts at
    the turn, so the old goal is dropped within a second and beta stays high (without the
    restart, the old goal held 0.98 at +0.75 s, then E[beta] fell to 1.4, unexplained 0.59)."""
    p = HumanPredictor(room)
    t_turn = feed(p, straight((5.0, 6.5), (11.2, 6.5), 1.4, 6.2 / 1.4))
    back = straight(p.predict(t_turn).position, (0.5, 7.5), 1.4, 3.0)
    t, seen = t_turn, []
    for k in range(0, len(back), 5):
        t = feed(p, back[k:k + 5], t)
        seen.append((t - t_turn, p.predict(t)))
    at = {round(dt, 1): pred for dt, pred in seen}
    assert at[0.8].goal_probabilities[0] < 0.2, at[0.8].goal_probabilities
    assert at[0.8].most_likely_goal == (0.5, 7.5)
    assert at[2.0].expected_beta > 7.0, at[2.0].expected_beta
    assert max(pred.unexplained_probability for _, pred in seen) < 0.2
    check_prediction(seen[-1][1], room)


def test_standing_still_is_a_confident_tight_prediction(room):
    """A person standing away from every goal is explained by the standing class: high beta, a small set.

    The old model had no standing hypothesis: standing lowered beta (0.76 here) and the
    1 s / 2 s sets spread to 2.3 / 4.6 m^2.
    """
    p = HumanPredictor(room)
    here = np.array([3.0, 2.0])
    t = feed(p, np.tile(here, (300, 1)))
    pred = p.predict(t)
    check_prediction(pred, room)
    assert p.n_updates > 20
    assert pred.expected_beta > 7.0
    for step, max_area in ((10, 1.5), (20, 3.5)):
        inside, area = score(pred, step, here)
        assert inside and area < max_area, (step, area)
    assert pred.standing_probability > 0.8 and pred.expected_speed_mps < 0.2
    # Most of the 2 s mass is within half a metre of where they stand.
    occ = pred.occupancy[20].astype(float)
    xs = pred.origin[0] + (np.arange(occ.shape[0]) + 0.5) * pred.resolution
    ys = pred.origin[1] + (np.arange(occ.shape[1]) + 0.5) * pred.resolution
    near = np.hypot(xs[:, None] - here[0], ys[None, :] - here[1]) < 0.5
    assert occ[near].sum() > 0.75


def test_a_stander_who_walks_off_is_followed(room):
    p = HumanPredictor(room)
    t = feed(p, np.tile([[3.0, 6.5]], (300, 1)))
    assert p.predict(t).standing_probability > 0.8
    t = feed(p, straight((3.0, 6.5), (11.5, 6.5), 1.4, 1.5), t)
    # While the evidence window holds both standing and walking, no chain fits it.
    assert p.predict(t).unexplained_probability > 0.05
    t = feed(p, straight(p.predict(t).position, (11.5, 6.5), 1.4, 3.5), t)
    pred = p.predict(t)
    assert pred.standing_probability < 0.1 and pred.most_likely_goal == (11.5, 6.5)
    assert pred.expected_beta > 7.0 and pred.unexplained_probability < 0.1


def test_repeats_gaps_and_teleports_keep_the_prediction_sane(room):
    p = HumanPredictor(room)
    rng = np.random.default_rng(7)
    t = feed(p, straight((1.0, 1.0), (4.0, 1.0), 1.2, 1.0))
    for _ in range(50):  # the same position and stamp again and again
        p.observe(t, (4.0, 1.0))
    t += 0.5  # a gap, then a jump across the room
    p.observe(t, (10.0, 7.0))
    t += 3.0  # a longer gap
    p.observe(t, (10.2, 7.0))
    for xy in rng.uniform([0, 0], [12, 8], size=(40, 2)):  # teleporting around at 100 Hz
        t += 0.01
        try:
            p.observe(t, xy)
        except ObservationOutsideArena:
            pass
    pred = p.predict(t)
    check_prediction(pred, room)
    assert np.isfinite(p.belief).all() and p.belief.sum() + p.unexplained == pytest.approx(1.0)
    assert p.n_track_restarts >= 2


@pytest.mark.parametrize(
    "t, xy, error",
    [
        (1.0, (float("nan"), 1.0), InvalidObservation),
        (float("inf"), (1.0, 1.0), InvalidObservation),
        (1.0, (1.0, float("-inf")), InvalidObservation),
        (1.0, (-0.01, 4.0), ObservationOutsideArena),
        (1.0, (5.0, 8.5), ObservationOutsideArena),
        (1.0, (1.0, 2.0, 3.0), InvalidObservation),
        (1.0, "ab", InvalidObservation),
        (1.0, None, InvalidObservation),
        (0.5, (2.0, 2.0), InvalidObservation),  # older than the previous observation
    ],
)
def test_bad_observations_raise_a_value_error_and_change_nothing(room, t, xy, error):
    p = HumanPredictor(room)
    last = feed(p, straight((1.0, 4.0), (3.0, 4.0), 1.2, 0.9), t0=0.0)
    before = (p.belief.copy(), p.n_observations, p.n_updates)
    reference = p.predict(last)
    with pytest.raises(error) as info:
        p.observe(t, xy)
    assert isinstance(info.value, ValueError)
    assert np.array_equal(p.belief, before[0]) and (p.n_observations, p.n_updates) == before[1:]
    after = p.predict(last)
    assert np.array_equal(after.occupancy, reference.occupancy)
    assert after.times[0] == reference.times[0]


def test_predict_needs_an_observation_and_a_finite_time(room):
    p = HumanPredictor(room)
    with pytest.raises(NoObservation):
        p.predict(0.0)
    p.observe(0.0, (2.0, 2.0))
    with pytest.raises(PredictionError):
        p.predict(float("nan"))


def test_prediction_covers_the_horizon_from_now_even_when_the_observation_is_old(room):
    p = HumanPredictor(room)
    t = feed(p, straight((1.0, 4.0), (3.0, 4.0), 1.2, 1.0))
    fresh = p.predict(t)
    assert fresh.times[0] == t and fresh.times[-1] == pytest.approx(t + room.horizon, abs=1e-6)
    stale = p.predict(t + 0.35)
    assert stale.times[0] == t
    assert stale.times[-1] >= t + 0.35 + room.horizon - 1e-9
    check_prediction(stale, room)


def test_the_prediction_walks_around_the_pillar(room):
    p = HumanPredictor(room)
    t = feed(p, straight((1.0, 4.0), (4.3, 4.0), 1.2, 2.7))
    pred = p.predict(t)
    check_prediction(pred, room)
    assert pred.most_likely_goal == (11.5, 6.5)


def test_status_summary(room):
    p = HumanPredictor(room, "h1")
    t = feed(p, straight((1.0, 4.0), (3.0, 4.0), 1.2, 1.0))
    status = p.predict(t).status()
    assert status["human"] == "h1"
    assert set(status) >= {"expected_beta", "most_likely_goal", "goal_probability", "observed_at", "position"}
    assert all(math.isfinite(v) for v in (status["expected_beta"], status["goal_probability"]))


@settings(max_examples=25, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.floats(0.0, 0.6),  # time step (0 = repeated stamp)
            st.floats(-1.0, 13.0),
            st.floats(-1.0, 9.0),
        ),
        min_size=1,
        max_size=60,
    )
)
def test_any_observation_sequence_gives_a_valid_prediction(room, steps):
    p = HumanPredictor(room)
    t = 0.0
    for dt, x, y in steps:
        t += dt
        try:
            p.observe(t, (x, y))
        except ObservationOutsideArena:
            pass
    if p.n_observations == 0:
        return
    allowed = room.prior > 0  # the standing class below the top beta has no prior mass
    assert np.isfinite(p.belief).all() and (p.belief[allowed] > 0).all() and 0.0 < p.unexplained < 1.0
    assert p.belief.sum() + p.unexplained == pytest.approx(1.0)
    check_prediction(p.predict(t + 0.05), room)


def test_paper_fleet_human_walks_past_the_fountain_and_no_mass_enters_it(paper, paper_fleet):
    p = HumanPredictor(paper, "h1")
    # Toward (24.5, 8) just south of the fountain (11..14 x 8.5..11.5).
    t = feed(p, straight((6.0, 8.0), (10.8, 8.2), 1.2, 3.0))
    pred = p.predict(t)
    check_prediction(pred, paper)
    fountain = next(o for o in paper_fleet.obstacles if o.name == "fountain")
    xs = pred.origin[0] + (np.arange(pred.occupancy.shape[1]) + 0.5) * pred.resolution
    ys = pred.origin[1] + (np.arange(pred.occupancy.shape[2]) + 0.5) * pred.resolution
    inside = ((xs >= fountain.min[0]) & (xs <= fountain.max[0]))[:, None] & ((ys >= fountain.min[1]) & (ys <= fountain.max[1]))[None, :]
    assert inside.any()
    assert pred.occupancy[:, inside].max() == 0.0


@pytest.fixture(scope="module")
def hall():
    """A 40 x 12 m open hall with exits at both ends and one side: room to run."""
    from scaffold_agents.human_pred.predictor import PredictionModel

    return PredictionModel((0.0, 0.0), (40.0, 12.0), [], [(39.5, 6.0), (0.5, 6.0), (20.0, 11.5)],
                           betas=[0.05, 0.3, 1.0, 3.0, 10.0])


def _run_east(model, speed, seconds=3.0):
    """Observe a person moving east at ``speed`` along y = 6 from x = 1; their prediction and truth function."""
    p = HumanPredictor(model)
    t = 0.0
    for k in range(1, int(seconds * RATE_HZ) + 1):
        t = k / RATE_HZ
        p.observe(t, (1.0 + speed * t, 6.0))
    return p.predict(t), lambda step: np.array([1.0 + speed * (t + step * model.time_step), 6.0])


def test_a_runner_faster_than_a_jog_is_covered_and_confident(hall):
    """3 m/s is past the old fastest class (2.19 m/s): the old model missed it at 1 s and 2 s."""
    pred, truth = _run_east(hall, 3.0)
    check_prediction(pred, hall)
    for step in (10, 20):
        inside, _ = score(pred, step, truth(step))
        assert inside, step
    assert pred.expected_beta > 7.0 and pred.unexplained_probability < 0.05
    assert pred.expected_speed_mps > 2.5


def test_motion_no_hypothesis_explains_lowers_the_confidence_and_grows_the_set(hall):
    """4 m/s is past every speed class: the unexplained state takes the mass, beta falls, the set grows.

    The old model kept beta at 7.4 and a 5 m^2 set 2.2 m behind the person at 1 s.
    """
    runner, _ = _run_east(hall, 3.0)
    pred, truth = _run_east(hall, 4.0)
    check_prediction(pred, hall)
    assert pred.expected_beta < 2.0 < 7.0 < runner.expected_beta
    inside, area = score(pred, 10, truth(10))
    _, runner_area = score(runner, 10, truth(10))
    assert inside and area > 3 * runner_area
    assert pred.reach_speed_mps >= 4.0 * 1.25 - 1e-9
    assert pred.unexplained_probability > 0.5
