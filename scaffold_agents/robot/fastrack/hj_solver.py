"""Time-dependent Hamilton-Jacobi solver on a 2D grid: first-order Godunov upwind, CFL step.

Solves, for tau >= 0 (time to go),

    dV/dtau = H(grad V),   V(., 0) = l,   then V <- max(l, V)   ("max" mode)
                                           or V <- min(l, V)   ("min" mode)

"max" mode gives V(x, tau) = the largest cost l met over the next tau seconds under optimal
play: the tracking game (cost = position error) whose sublevel sets are the tracking error
bounds. "min" mode gives the smallest cost met: a backward reachable tube (e.g. minimum time
to reach a target: the first tau at which V(x, tau) <= 0).

Discretisation (Osher & Shu 1991; Mitchell's level-set toolbox; hj_reachability):
one-sided differences D-V, D+V per axis, with ghost nodes extrapolated away from zero at the
edges (so an edge never looks like a valley the optimal play could use). For H separable and
piecewise linear in each component (dynamics.py), the Godunov numerical Hamiltonian is the sum
of the 1D ones:

    H_G(a, b) = max over p in [a, b] of h(p)   if a <= b,
                min over p in [b, a] of h(p)   if a >  b,

(extrema of a piecewise-linear h over an interval sit at its ends or its kink p = 0). This is
the Godunov flux of V_tau + (-H) = 0: monotone, so the scheme converges to the viscosity
solution, with forward Euler stable for

    dt * (max|dH/dp_r| / dr + max|dH/dp_v| / dv) <= 1.

With "max"/"min" applied after each step the scheme stays monotone.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Literal

import numpy as np

from scaffold_agents.robot.fastrack.dynamics import PiecewiseLinearHamiltonian, piecewise_linear
from scaffold_agents.robot.fastrack.grid import Grid2D


@dataclass(frozen=True)
class HJResult:
    values: np.ndarray
    horizon_s: float
    steps: int
    time_step_s: float


def upwind_differences(values: np.ndarray, axis: int, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """(D-V, D+V) along ``axis``; one ghost node per side, extrapolated away from zero."""
    n = values.shape[axis]
    first = np.take(values, [0], axis=axis)
    second = np.take(values, [1], axis=axis)
    last = np.take(values, [n - 1], axis=axis)
    before_last = np.take(values, [n - 2], axis=axis)
    padded = np.concatenate(
        [first + np.abs(first - second), values, last + np.abs(last - before_last)], axis=axis
    )
    diff = np.diff(padded, axis=axis) / spacing
    left = np.take(diff, np.arange(0, n), axis=axis)
    right = np.take(diff, np.arange(1, n + 1), axis=axis)
    return left, right


def godunov(left: np.ndarray, right: np.ndarray, s_plus, s_minus) -> np.ndarray:
    """Godunov numerical Hamiltonian of h(p) = s+ max(p,0) + s- min(p,0) for dV/dtau = h(dV/dx)."""
    h_left = piecewise_linear(left, s_plus, s_minus)
    h_right = piecewise_linear(right, s_plus, s_minus)
    straddles = (np.minimum(left, right) < 0.0) & (np.maximum(left, right) > 0.0)
    # The kink's value h(0) = 0 joins the ends as a candidate when [a, b] straddles 0.
    upper = np.maximum(h_left, h_right)
    lower = np.minimum(h_left, h_right)
    upper = np.where(straddles, np.maximum(upper, 0.0), upper)
    lower = np.where(straddles, np.minimum(lower, 0.0), lower)
    return np.where(left <= right, upper, lower)


def numerical_hamiltonian(values: np.ndarray, grid: Grid2D, hamiltonian: PiecewiseLinearHamiltonian) -> np.ndarray:
    r_left, r_right = upwind_differences(values, 0, grid.dr)
    v_left, v_right = upwind_differences(values, 1, grid.dv)
    return godunov(r_left, r_right, hamiltonian.r_plus, hamiltonian.r_minus) + godunov(
        v_left, v_right, hamiltonian.v_plus, hamiltonian.v_minus
    )


def cfl_time_step(grid: Grid2D, hamiltonian: PiecewiseLinearHamiltonian, cfl: float = 0.9) -> float:
    """Largest stable forward-Euler step, times ``cfl`` (< 1)."""
    speed_r, speed_v = hamiltonian.max_partials()
    rate = speed_r / grid.dr + speed_v / grid.dv
    if rate <= 0:
        raise ValueError("the Hamiltonian is identically zero: nothing moves")
    return cfl / rate


def solve(
    grid: Grid2D,
    hamiltonian: PiecewiseLinearHamiltonian,
    cost: np.ndarray,
    horizon_s: float,
    mode: Literal["max", "min"] = "max",
    cfl: float = 0.9,
    on_step: Callable[[float, np.ndarray], None] | None = None,
) -> HJResult:
    """Integrate from V = cost to time-to-go ``horizon_s`` (the last step is shortened to land on it)."""
    if not 0 < cfl < 1:
        raise ValueError("cfl must be in (0, 1)")
    if cost.shape != grid.shape:
        raise ValueError(f"cost has shape {cost.shape}, grid {grid.shape}")
    project = np.maximum if mode == "max" else np.minimum
    dt_max = cfl_time_step(grid, hamiltonian, cfl)
    values = np.array(cost, dtype=float)
    tau = 0.0
    steps = 0
    while tau < horizon_s - 1e-12:
        dt = min(dt_max, horizon_s - tau)
        values = project(cost, values + dt * numerical_hamiltonian(values, grid, hamiltonian))
        tau += dt
        steps += 1
        if on_step is not None:
            on_step(tau, values)
    return HJResult(values=values, horizon_s=tau, steps=steps, time_step_s=dt_max)


def gradient(values: np.ndarray, grid: Grid2D) -> tuple[np.ndarray, np.ndarray]:
    """Central-difference gradient (one-sided at the edges): for optimal inputs from a table."""
    return np.gradient(values, grid.dr, axis=0), np.gradient(values, grid.dv, axis=1)
