"""The blind descent: past the estimated floor by the drift the blind time allows, or to touchdown."""

import pytest

from scaffold_agents.robot.blind_descent import BlindDescent, BlindDescentSettings

DT = 0.01


def _descend(descent: BlindDescent, start_s: float, estimate=lambda z: z, limit_s: float = 60.0) -> float:
    """Step until the descent says the drone is down; the instant it did."""
    t = start_s
    while t < start_s + limit_s:
        t += DT
        if descent.step(t, DT, estimate(descent.z)):
            return t
    raise AssertionError("the descent never ended")


def test_without_drift_it_ends_where_the_estimate_reaches_the_floor():
    descent = BlindDescent(BlindDescentSettings(0.25, 0.0), 1.0, 2.0, 1.0, blind_since_s=0.0)
    ended = _descend(descent, 1.0)
    assert ended == pytest.approx(1.0 + 4.0, abs=2 * DT)
    assert descent.z == pytest.approx(0.0, abs=0.25 * 2 * DT)


def test_without_touchdown_it_goes_on_down_until_no_drift_within_the_bound_leaves_it_up():
    # Blind since 0, descending from 1 s at 0.25 m/s: z_ref = 1.25 - 0.25 t meets the drift
    # floor -0.2 t at 25 s (a drone blown up at 0.2 m/s came down at 0.05 m/s).
    descent = BlindDescent(BlindDescentSettings(0.25, 0.2), 0.0, 0.0, 1.0, blind_since_s=0.0)
    ended = _descend(descent, 1.0)
    assert ended == pytest.approx(25.0, abs=3 * DT)
    assert descent.z == pytest.approx(-5.0, abs=0.01)


def test_a_drift_bound_past_the_descent_rate_freezes_the_floor_where_the_reference_passed_zero():
    descent = BlindDescent(BlindDescentSettings(0.25, 0.3), 0.0, 0.0, 1.0, blind_since_s=0.0)
    ended = _descend(descent, 1.0, estimate=lambda z: None)
    assert descent.floor_z == pytest.approx(-0.3 * 5.0, abs=0.01)
    assert ended == pytest.approx(5.0 + 1.5 / 0.25, abs=3 * DT)


def test_a_drone_that_drifted_down_stops_at_touchdown():
    # The truth is 0.6 m below the estimate: the drone meets the floor with its estimate at 0.6 m,
    # and the estimate stays there while the reference goes on down.
    descent = BlindDescent(BlindDescentSettings(0.25, 0.2), 0.0, 0.0, 1.0, blind_since_s=0.0)
    # The reference passes 0.6 m at 2.6 s; the estimate has fallen less than 4 cm in the last
    # 0.5 s from 2.94 s on.
    ended = _descend(descent, 1.0, estimate=lambda z: max(z, 0.6))
    assert ended == pytest.approx(2.94, abs=3 * DT)
    assert descent.floor_z is None  # it never needed the drift allowance


def test_a_drone_already_on_the_floor_stops_once_the_loop_has_settled():
    descent = BlindDescent(BlindDescentSettings(0.25, 0.2), 0.0, 0.0, 0.4, blind_since_s=0.0)
    ended = _descend(descent, 1.0, estimate=lambda z: 0.0)
    assert ended == pytest.approx(2.0, abs=2 * DT)


def test_an_estimate_that_follows_the_reference_with_a_lag_is_not_a_touchdown():
    # The firmware's position loop lags a 0.25 m/s ramp by 0.13 m (measured): still descending.
    descent = BlindDescent(BlindDescentSettings(0.25, 0.2), 0.0, 0.0, 1.0, blind_since_s=0.0)
    ended = _descend(descent, 1.0, estimate=lambda z: z + 0.3)
    assert ended == pytest.approx(25.0, abs=3 * DT)


def test_a_stale_estimate_falls_back_on_the_drift_floor():
    descent = BlindDescent(BlindDescentSettings(0.25, 0.2), 0.0, 0.0, 1.0, blind_since_s=0.0)
    ended = _descend(descent, 1.0, estimate=lambda z: None)
    assert ended == pytest.approx(25.0, abs=3 * DT)
