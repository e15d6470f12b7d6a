"""The tracking error bound: against the analytic bound, under refinement, and as the game gets harder."""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest

from scaffold_agents.robot.fastrack.params import GRAVITY_MPS2, FastrackParams
from scaffold_agents.robot.fastrack.tracking_error_bound import (
    SolverSettings,
    compute_solution,
    continuous_game_bound,
)
from scaffold_agents.runtime.config import RobotType

COARSE = SolverSettings(grid_points=81)  # monotonicity needs no fine grid


def test_params_from_robot_type_take_exactly_the_table_fields():
    robot_type = RobotType(planner_speed_mps=0.3, pose_latency_s=0.02, mass_kg=0.036, teb_margin_m=0.03)
    params = FastrackParams.from_robot_type(robot_type)
    assert params.planner_speed_mps == 0.3 and params.pose_latency_s == 0.02
    names = {f.name for f in dataclasses.fields(FastrackParams)}
    # Mass, thrust map and margin change the controller's output or the final box, not the tables.
    assert not names & {"mass_kg", "pwm_per_newton", "pwm_max", "teb_margin_m"}
    assert FastrackParams.from_robot_type(robot_type.model_copy(update={"mass_kg": 0.03, "pwm_max": 65000})) == params


def test_key_changes_with_every_parameter(paper_params):
    keys = {paper_params.key()}
    for f in dataclasses.fields(FastrackParams):
        keys.add(dataclasses.replace(paper_params, **{f.name: getattr(paper_params, f.name) * 1.01 + 1e-3}).key())
    keys.add(paper_params.key({"settings": COARSE.as_dict()}))
    assert len(keys) == len(dataclasses.fields(FastrackParams)) + 2


def test_games_per_axis(paper_params):
    xy, z = paper_params.games()
    assert xy.accel_max == pytest.approx(GRAVITY_MPS2 * math.tan(0.2))
    assert (z.accel_min, z.accel_max) == pytest.approx((7.81 - GRAVITY_MPS2, 11.81 - GRAVITY_MPS2))
    assert xy.lag_s == 0.02 and z.lag_s == 0.0  # attitude lag on roll/pitch; thrust acts at once
    assert xy.analytic_bound() == pytest.approx(0.6**2 / (GRAVITY_MPS2 * math.tan(0.2) - 0.1))
    assert z.analytic_bound() == pytest.approx(0.6**2 / (2.0 - 0.1))


def test_paper_bound_is_above_the_analytic_one_and_within_half_again(paper_solution):
    teb = paper_solution.tracking_error_bound_m
    analytic = paper_solution.analytic_bound_m
    assert teb.shape == (3,) and teb[0] == teb[1]
    assert np.all(teb >= analytic)
    assert np.all(teb <= 1.5 * analytic)
    for axis in paper_solution.axes:
        terms = axis.bound_terms
        assert set(terms) == {"invariant_level", "interpolation", "attitude_lag", "pose_latency"}
        assert all(v >= 0 for v in terms.values())
        assert terms["pose_latency"] == pytest.approx(0.2 * 0.01 + 0.5 * 0.1 * 0.01**2)
        # The level the controller keeps is the (sampled) game's smallest value plus 1 %.
        assert axis.level == pytest.approx(1.01 * axis.values.min())
        assert axis.level < 0.9 * axis.value_cap
    assert paper_solution.axes[0].bound_terms["attitude_lag"] == pytest.approx(0.02**2 * GRAVITY_MPS2 * math.tan(0.2))


def test_numerical_bound_converges_to_the_analytic_one_from_above(paper_params):
    for game in paper_params.games():
        ideal = game.ideal()
        analytic = ideal.analytic_bound()
        bounds = [continuous_game_bound(ideal, grid_points=n).bound_m for n in (31, 61, 121)]
        errors = [b - analytic for b in bounds]
        assert all(e > 0 for e in errors), bounds
        # First order: each halving of the cell at least shrinks the error by a third.
        assert errors[1] < 0.67 * errors[0] and errors[2] < 0.67 * errors[1], bounds
        assert errors[2] < 0.15 * analytic


@functools.lru_cache(maxsize=None)
def solve(params: FastrackParams, settings: SolverSettings = COARSE) -> np.ndarray:
    return compute_solution(params, settings).tracking_error_bound_m


@pytest.mark.parametrize(
    "field, values",
    [
        ("disturbance_velocity_mps", (0.1, 0.2, 0.3)),
        ("disturbance_accel_mps2", (0.0, 0.1, 0.3)),
        ("planner_speed_mps", (0.2, 0.4, 0.6)),
    ],
)
def test_bound_grows_with_disturbance_and_planner_speed(paper_params, field, values):
    bounds = [solve(dataclasses.replace(paper_params, **{field: value})) for value in values]
    for smaller, larger in zip(bounds, bounds[1:]):
        assert np.all(larger > smaller), (field, bounds)


@pytest.mark.parametrize(
    "field, values",
    [
        ("pose_latency_s", (0.0, 0.01, 0.03)),
        ("attitude_time_constant_s", (0.0, 0.02, 0.05)),
    ],
)
def test_latency_and_lag_make_the_bound_larger(paper_params, field, values):
    bounds = [solve(dataclasses.replace(paper_params, **{field: value})) for value in values]
    for smaller, larger in zip(bounds, bounds[1:]):
        assert np.all(larger[:2] > smaller[:2]), (field, bounds)
        if field == "pose_latency_s":
            assert larger[2] > smaller[2]
        else:  # the attitude lag acts on roll and pitch only
            assert larger[2] == smaller[2]


def test_slower_control_makes_the_bound_larger(paper_params):
    # Each decision is one DP step with its own interpolation dissipation, so on a coarse grid
    # the dissipation of twice the steps can hide the sampling term; 101 points resolve it.
    finer = SolverSettings(grid_points=101)
    assert np.all(solve(dataclasses.replace(paper_params, control_rate_hz=50.0), finer) > solve(paper_params, finer))


def test_fast_loops_repeat_decisions_every_5_ms(paper_params):
    for rate, calls in [(100.0, 1), (200.0, 1), (250.0, 2), (400.0, 2), (1000.0, 5)]:
        params = dataclasses.replace(paper_params, control_rate_hz=rate)
        assert params.calls_per_decision == calls
        assert params.hold_s == pytest.approx(calls / rate)


def test_unwinnable_game_is_refused(paper_params):
    with pytest.raises(ValueError, match="authority"):
        dataclasses.replace(paper_params, disturbance_accel_mps2=2.5)
