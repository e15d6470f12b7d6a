"""The upwind HJ solver against value functions known in closed form."""

from __future__ import annotations

import numpy as np
import pytest

from scaffold_agents.robot.fastrack import hj_solver
from scaffold_agents.robot.fastrack.dynamics import PiecewiseLinearHamiltonian, RelativeDoubleIntegrator
from scaffold_agents.robot.fastrack.grid import Grid2D
from scaffold_agents.robot.fastrack.params import FastrackParams
from scaffold_agents.robot.fastrack.tracking_error_bound import continuous_game_bound

TARGET = 0.15  # half-width of the box target around the origin


def analytic_min_time_to_origin(x, v):
    """x'' = u, |u| <= 1: time to reach (0, 0) exactly (one switch on the curve x = -v|v|/2)."""
    above = x + 0.5 * v * np.abs(v) > 0
    return np.where(
        above, v + 2 * np.sqrt(np.maximum(0.5 * v * v + x, 0)), -v + 2 * np.sqrt(np.maximum(0.5 * v * v - x, 0))
    )


def min_time_to_box(x0: float, v0: float, half: float, horizon: float = 3.0, n_switch: int = 301, n_t: int = 1501) -> float:
    """Exact minimum time to the box |x|, |v| <= half, independently of any HJ machinery: the
    optimal control is bang-bang with at most one switch (Pontryagin: the costate of v is
    linear in time), so enumerate the switch time and the first sign."""
    t = np.linspace(0, horizon, n_t)[None, :]
    t1 = np.linspace(0, horizon, n_switch)[:, None]
    best = np.inf
    for s in (-1.0, 1.0):
        x1 = x0 + v0 * t1 + 0.5 * s * t1**2
        v1 = v0 + s * t1
        dt = np.maximum(t - t1, 0)
        x = np.where(t <= t1, x0 + v0 * t + 0.5 * s * t**2, x1 + v1 * dt - 0.5 * s * dt**2)
        v = np.where(t <= t1, v0 + s * t, v1 - s * dt)
        inside = (np.abs(x) <= half) & (np.abs(v) <= half)
        hits = np.where(inside.any(axis=1), t[0][np.argmax(inside, axis=1)], np.inf)
        best = min(best, float(hits.min()))
    return best


def numerical_min_time(n: int, half: float, points: np.ndarray) -> np.ndarray:
    grid = Grid2D.symmetric(1.5, 1.5, n)
    system = RelativeDoubleIntegrator(u_min=-1.0, u_max=1.0, beta_bar=0.0, delta_bar=0.0)
    x, v = grid.mesh()
    target = np.maximum(np.abs(x), np.abs(v)) - half
    arrival = np.full(grid.shape, np.inf)

    def record(tau, values):
        arrival[(values <= 0) & np.isinf(arrival)] = tau

    hj_solver.solve(grid, system.hamiltonian(grid), target, 3.0, mode="min", on_step=record)
    arrival[target <= 0] = 0.0
    return grid.interpolate(np.where(np.isinf(arrival), 10.0, arrival), points[:, 0], points[:, 1])


def test_reference_tends_to_the_classic_formula_as_the_target_shrinks():
    for x0, v0 in [(0.5, 0.0), (-0.3, 0.4), (0.2, -0.8), (-0.6, -0.2)]:
        to_origin = float(analytic_min_time_to_origin(x0, v0))
        gaps = [to_origin - min_time_to_box(x0, v0, half, n_switch=1201, n_t=3001) for half in (0.03, 0.003)]
        # A bigger target is reached sooner, and the gap closes about linearly with its size.
        assert all(gap > -0.003 for gap in gaps)
        assert gaps[1] < 0.015 and gaps[1] < gaps[0] / 4


def test_min_time_double_integrator_converges_to_the_exact_value():
    rng = np.random.default_rng(1)
    points = rng.uniform(-1, 1, (40, 2))
    exact = np.array([min_time_to_box(x, v, TARGET) for x, v in points])
    keep = exact < 2.5
    errors = {n: numerical_min_time(n, TARGET, points)[keep] - exact[keep] for n in (61, 121)}
    coarse, fine = (np.abs(errors[n]).mean() for n in (61, 121))
    # First-order scheme: halving the cell roughly halves the error; the scheme is diffusive, so
    # the computed time is late (never early by more than a cell's travel time).
    assert fine < 0.6 * coarse
    assert fine < 0.15
    assert np.abs(errors[121]).max() < 0.3
    assert errors[121].min() > -0.05


def tracking_game_value(r, v, beta, authority):
    """Infinite-horizon value of r' = v - b, v' = a - d (|b| <= beta, |a| - |d| >= authority):
    the largest |r| the worst planner can force: bounded below by beta^2 / A (one full
    worst-case oscillation), and by where the braking parabolas of either sign end."""
    smallest = beta * beta / authority
    right = np.where(v > -beta, r + (v + beta) ** 2 / (2 * authority), r)
    left = np.where(v < beta, r - (v - beta) ** 2 / (2 * authority), r)
    return np.maximum.reduce([np.full_like(r, smallest), np.abs(r), right, -left])


@pytest.fixture(scope="module")
def ideal_game():
    params = FastrackParams(
        planner_speed_mps=0.4,
        max_tilt_rad=0.2,
        thrust_min_mps2=7.81,
        thrust_max_mps2=11.81,
        disturbance_velocity_mps=0.2,
        disturbance_accel_mps2=0.1,
        attitude_time_constant_s=0.0,
        control_rate_hz=100.0,
        pose_latency_s=0.0,
    )
    return params.games()[0].ideal()


def test_tracking_game_value_matches_its_closed_form(ideal_game):
    beta = ideal_game.planner_speed + ideal_game.disturbance_velocity
    errors = {}
    for n in (61, 121):
        solved = continuous_game_bound(ideal_game, grid_points=n)
        r, v = solved.grid.mesh()
        exact = tracking_game_value(r, v, beta, ideal_game.authority)
        region = exact <= 1.3 * ideal_game.analytic_bound()
        errors[n] = (solved.values - exact)[region]
    assert np.abs(errors[121]).mean() < 0.6 * np.abs(errors[61]).mean()
    assert np.abs(errors[121]).mean() < 0.03
    # The dissipative scheme errs on the safe side: never below the exact value.
    assert errors[121].min() > -1e-3


def test_godunov_flux_on_a_kink_and_a_ridge():
    # dV/dtau = -|dV/dx| (erosion): a valley's bottom stays, a ridge's top drops at speed 1.
    grid = Grid2D.symmetric(1.0, 1.0, 41)
    x, _ = grid.mesh()
    h = PiecewiseLinearHamiltonian(np.asarray(-1.0), np.asarray(1.0), np.asarray(0.0), np.asarray(0.0))
    valley = hj_solver.solve(grid, h, np.abs(x), 0.2, mode="max").values
    ridge = hj_solver.solve(grid, h, -np.abs(x), 0.2, mode="min").values
    centre = grid.n_r // 2
    assert valley[centre, 0] == pytest.approx(0.0, abs=1e-12)
    assert ridge[centre, 0] == pytest.approx(-0.2, abs=1e-9)
    # Away from the kinks the solution is exact: max(|x| - tau, 0) and -|x| - tau.
    assert ridge[centre + 10, 0] == pytest.approx(-0.5 - 0.2, abs=1e-9)


def test_cfl_step_is_stable_and_bounded():
    grid = Grid2D.symmetric(1.0, 2.0, 51)
    system = RelativeDoubleIntegrator(u_min=-1.0, u_max=2.0, beta_bar=0.5, delta_bar=0.1)
    h = system.hamiltonian(grid)
    dt = hj_solver.cfl_time_step(grid, h, cfl=0.9)
    speed_r, speed_v = h.max_partials()
    # r: |zeta_v| + beta_bar; v: the tracker's optimal u, net of the disturbance (2 - 0.1).
    assert speed_r == pytest.approx(2.5) and speed_v == pytest.approx(1.9)
    assert dt * (speed_r / grid.dr + speed_v / grid.dv) == pytest.approx(0.9)
    with pytest.raises(ValueError):
        hj_solver.solve(grid, h, system.cost(grid), 1.0, cfl=1.5)
