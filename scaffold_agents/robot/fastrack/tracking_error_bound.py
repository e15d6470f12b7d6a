"""From the robot's parameters to the tracking error bound (TEB) box the planner must use.

Why the bound holds in a real loop (latency L, hold period D, attitude lag tau)
---------------------------------------------------------------------------
Per axis: p' = v + d_v, v' = alpha + d_a, alpha' = (u - alpha) / tau (alpha = u on z); the
planner point moves with |w| <= v_p; r = p - p_planner.

1. *Latency, as disturbance.* At time t the controller has the pose of time t - L and knows every
   command it sent since, so it predicts the present state with d_v = d_a = 0: p_hat, v_hat
   (and alpha_hat, which is exact: alpha depends on the commands only). The prediction error is
   |p - p_hat| <= d_v L + d_a L^2 / 2 (a margin, term 3 below), and the predicted state obeys
       (p_hat - p_planner)' = v_hat - w + d_v(t - L) + L d_a(t - L),  v_hat' = alpha + d_a(t - L)
   (differentiate the prediction integral): the same dynamics, with the velocity disturbance
   grown by L d_a.
2. *Attitude lag, folded into the state.* zeta_r = (p_hat - p_planner) + tau v_hat and
   zeta_v = v_hat + tau alpha_hat give exactly (with tau alpha' = u - alpha)
       zeta_r' = zeta_v - beta,  zeta_v' = u - delta,  beta = w - d_v - (L + tau) d_a, delta = -d_a,
       |beta| <= v_p + d_v + (L + tau) d_a = beta_bar,  |delta| <= d_a,
   a double integrator driven by the command itself (dynamics.py). The physical error is
   r = (zeta_r - tau zeta_v) + tau^2 alpha_hat + (p - p_hat): the game's running cost is
   l = |zeta_r - tau zeta_v|, and |tau^2 alpha_hat| <= tau^2 a_max is term 2.
3. *Sampling, in the game itself.* The tracker holds u for D; sampled_game.py solves exactly
   that game (the disturbance acts continuously inside the period, and l is maximised over
   the whole period, not just at the samples).

The bound per axis is then
    TEB = c + e_interp + tau^2 a_max + (d_v L + d_a L^2 / 2) + margin,
with c the invariant level the controller keeps (smallest value of the sampled game plus a
little slack, so the smooth controller has room) and e_interp the largest change of the value
inside one grid cell around that level (what a bilinear table lookup can be off by).

How long to iterate: value iteration from V = l rises towards the infinite-horizon value, and a
sublevel set of a value that has not converged is not invariant (measured: stopping after 2-5
worst-case periods, ``AxisGame.worst_case_period``, the closed-loop Monte Carlo still pushed
states a few millimetres past the level). But the iteration never quite stops: the
interpolation in each step is a little numerical dissipation, which in a max-over-time problem
acts like a small random disturbance and makes the value creep up without end (slower on finer
grids). So every period we compare the values on the level set with one period earlier and
stop once none rose by more than ``rise_tol`` (0.5 %) of the level - after at least
``min_periods`` and at most ``max_periods`` periods. The creep only makes the bound conservative.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np

from scaffold_agents.robot.fastrack import hj_solver
from scaffold_agents.robot.fastrack.dynamics import RelativeDoubleIntegrator
from scaffold_agents.robot.fastrack.grid import Grid2D
from scaffold_agents.robot.fastrack.params import AxisGame, FastrackParams
from scaffold_agents.robot.fastrack.sampled_game import Convergence, solve_sampled_game

AXES = ("x", "y", "z")
AXIS_GROUP = (0, 0, 1)  # x and y share the "xy" game, z has its own
GROUPS = ("xy", "z")


@dataclass(frozen=True)
class SolverSettings:
    """Numerical settings (part of the cache key)."""

    grid_points: int = 161
    # Iterate at least min, at most max worst-case periods; stop when no value on the level
    # set rose by more than rise_tol (fraction of the level) over the last period.
    min_periods: float = 8.0
    max_periods: float = 30.0
    rise_tol: float = 0.005
    # Slack above the smallest value for the level the controller keeps (fraction of it).
    level_slack: float = 0.01
    # The tracker's held controls: u_min, u_max and, if set, hover (u = 0).
    include_hover: bool = True
    # Values are capped at this multiple of the rough bound estimate (only levels below matter).
    cap_factor: float = 1.35

    def as_dict(self) -> dict:
        return asdict(self)


def rough_bound(game: AxisGame) -> float:
    """A quick estimate of the TEB, used only to size the grid: the continuous game's
    B^2 / A plus the overshoot of switching (hold + lag) late, 2 B (D + tau)."""
    beta = game.relative_speed_bound + game.disturbance_accel * game.hold_s / 4.0
    return beta * beta / game.authority + 2.0 * beta * (game.hold_s + game.lag_s)


def axis_grid(game: AxisGame, settings: SolverSettings, cap: float) -> Grid2D:
    """A grid that holds every state whose value is below ``cap``, plus one hold of travel.

    Value below c needs |zeta_r - lag zeta_v| <= c, and from the worst-case parabolas
    r + (v + B)^2 / (2A) <= c and r >= -c: |v| <= 2 sqrt(A c) - B.
    """
    beta = game.relative_speed_bound + game.disturbance_accel * game.hold_s / 4.0
    a_max = max(-game.accel_min, game.accel_max)
    a_strong = max(-game.accel_min, game.accel_max) - game.disturbance_accel
    v_half = 1.1 * max(2.0 * np.sqrt(a_strong * cap) - beta, beta) + a_max * (game.lag_s + game.hold_s)
    r_half = 1.05 * cap + game.lag_s * v_half + (v_half + beta) * game.hold_s
    return Grid2D.symmetric(r_half, v_half, settings.grid_points)


def held_controls(game: AxisGame, settings: SolverSettings) -> np.ndarray:
    controls = [game.accel_min, game.accel_max]
    if settings.include_hover:
        controls.append(0.0)
    return np.array(sorted(controls))


@dataclass(frozen=True)
class AxisSolution:
    """The solved game for one group of axes, and how its bound is made up."""

    game: AxisGame
    grid: Grid2D
    controls: np.ndarray
    hold_values: np.ndarray  # (n_u, n_r, n_v)
    level: float  # the value the controller keeps the state at or below
    value_cap: float  # table values are min(V, cap)
    bound_terms: dict  # name -> metres; their sum is bound_m
    horizon_s: float
    last_period_rise_m: float  # the largest rise on the level set over the last period (m)
    converged: bool = True  # False: stopped at max_periods with values still rising

    @property
    def values(self) -> np.ndarray:
        return self.hold_values.min(axis=0)

    @property
    def bound_m(self) -> float:
        return float(sum(self.bound_terms.values()))


def level_and_interpolation_margin(grid: Grid2D, values: np.ndarray, level_slack: float) -> tuple[float, float]:
    smallest = float(values.min())
    level = smallest * (1.0 + level_slack)
    oscillation = grid.cell_oscillation(values)
    corners_min = np.minimum.reduce([values[:-1, :-1], values[1:, :-1], values[:-1, 1:], values[1:, 1:]])
    touching = corners_min <= level
    return level, float(oscillation[touching].max())


def solve_axis(game: AxisGame, settings: SolverSettings) -> AxisSolution:
    system = RelativeDoubleIntegrator.from_game(game)
    period = game.worst_case_period()
    convergence = Convergence(
        period_s=period,
        min_horizon_s=settings.min_periods * period,
        max_horizon_s=settings.max_periods * period,
        rise_tol=settings.rise_tol,
        level_slack=settings.level_slack,
    )
    cap = settings.cap_factor * rough_bound(game)
    for _ in range(4):
        grid = axis_grid(game, settings, cap)
        solution = solve_sampled_game(system, grid, game.hold_s, held_controls(game, settings), convergence, cap)
        level, interpolation = level_and_interpolation_margin(grid, solution.values, settings.level_slack)
        # The level must sit well below the cap (sampled_game.py): else widen and redo.
        if level + 4.0 * interpolation < 0.9 * cap:
            break
        cap *= 1.5
    else:
        raise RuntimeError(f"{game.name}: no tracking error bound below {cap:.3f} m; is the game winnable?")
    a_max = max(-game.accel_min, game.accel_max)
    terms = {
        "invariant_level": level,
        "interpolation": interpolation,
        "attitude_lag": game.lag_s**2 * a_max,
        "pose_latency": game.disturbance_velocity * game.latency_s + 0.5 * game.disturbance_accel * game.latency_s**2,
    }
    last_rise = float(solution.rise_per_period[-1] * level) if len(solution.rise_per_period) else float("nan")
    return AxisSolution(
        game=game,
        grid=grid,
        controls=solution.controls,
        hold_values=solution.hold_values,
        level=level,
        value_cap=cap,
        bound_terms=terms,
        horizon_s=solution.horizon_s,
        last_period_rise_m=last_rise,
        converged=solution.converged,
    )


@dataclass(frozen=True)
class ContinuousGameBound:
    bound_m: float  # smallest value of the continuous-time game: its TEB
    grid: Grid2D
    values: np.ndarray
    horizon_s: float
    steps: int


def continuous_game_bound(game: AxisGame, grid_points: int = 121, horizon_periods: float = 2.0) -> ContinuousGameBound:
    """The continuous-time game (control applied continuously, no hold) solved with the upwind
    HJ PDE solver; its smallest value is the TEB of that game. With ``game.ideal()`` this is the
    analytic case (v_p + d_v)^2 / (a_max - d_a), which the numerical bound approaches from above
    as the grid is refined."""
    system = RelativeDoubleIntegrator.from_game(game)
    cap = 1.6 * rough_bound(game)
    grid = axis_grid(game, SolverSettings(grid_points=grid_points), cap)
    result = hj_solver.solve(
        grid, system.hamiltonian(grid), system.cost(grid), horizon_periods * game.worst_case_period(), mode="max"
    )
    return ContinuousGameBound(
        bound_m=float(result.values.min()), grid=grid, values=result.values, horizon_s=result.horizon_s,
        steps=result.steps
    )


@dataclass(frozen=True)
class FastrackSolution:
    """Everything the robot needs: the box, the tables the controller reads, and provenance."""

    params: FastrackParams
    settings: SolverSettings
    axes: tuple[AxisSolution, AxisSolution]  # ("xy", "z")
    margin_m: float = 0.0
    compute_s: float = 0.0
    cache_path: str | None = None
    loaded_from_cache: bool = False
    extra: dict = field(default_factory=dict)

    @property
    def tracking_error_bound_m(self) -> np.ndarray:
        """TEB half-widths (x, y, z) in metres: sampling, latency, lag and the margin included."""
        return np.array([self.axes[g].bound_m + self.margin_m for g in AXIS_GROUP])

    @property
    def analytic_bound_m(self) -> np.ndarray:
        """(v_p + d_v)^2 / (a_max - d_a) per axis: the continuous game without sampling or latency."""
        return np.array([self.axes[g].game.analytic_bound() for g in AXIS_GROUP])

    def axis(self, index: int) -> AxisSolution:
        return self.axes[AXIS_GROUP[index]]

    def value(self, axis: int, zeta_r: np.ndarray, zeta_v: np.ndarray) -> np.ndarray:
        """The sampled game's value at (zeta_r, zeta_v) for one axis (bilinear, clamped)."""
        ax = self.axis(axis)
        return ax.grid.interpolate(ax.values, zeta_r, zeta_v)

    def summary(self) -> dict:
        return {
            "teb_m": [round(float(x), 5) for x in self.tracking_error_bound_m],
            "analytic_m": [round(float(x), 5) for x in self.analytic_bound_m],
            "compute_s": round(self.compute_s, 3),
            "cache_path": self.cache_path,
            "loaded_from_cache": self.loaded_from_cache,
            "terms_m": {GROUPS[g]: {k: round(v, 5) for k, v in self.axes[g].bound_terms.items()} for g in range(2)},
        }


def compute_solution(params: FastrackParams, settings: SolverSettings | None = None,
                     margin_m: float = 0.0) -> FastrackSolution:
    settings = settings or SolverSettings()
    start = time.perf_counter()
    xy, z = (solve_axis(game, settings) for game in params.games())
    axes = (xy, z)
    return FastrackSolution(
        params=params, settings=settings, axes=axes, margin_m=margin_m, compute_s=time.perf_counter() - start
    )
