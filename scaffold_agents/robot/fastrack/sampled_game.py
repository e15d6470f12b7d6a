"""The tracking game as the robot actually plays it: the control is held for one period.

The tracker picks u from a finite set U at each sample and holds it for ``hold_s`` (= 1 /
control rate); the disturbance acts continuously. Its value is the fixed point of the
dynamic-programming step (Ding & Tomlin's sampled-data reachability, the HJ equation solved
over one hold period):

    W_u(zeta)   = sup_(beta, delta)  max( max_(t in [0, hold]) l(zeta(t)),  V_k(zeta(hold)) )
    V_(k+1)(zeta) = min_(u in U) W_u(zeta)

With u held, the dynamics of dynamics.py are linear, so the HJ equation over one hold period
is solved exactly along characteristics (a semi-Lagrangian step): for constant (u, beta,
delta), zeta(t) = (zeta_r + (zeta_v - beta) t + (u - delta) t^2 / 2, zeta_v + (u - delta) t),
and the running max of l(zeta(t)) = |zeta_r(t) - lag zeta_v(t)|, a quadratic in t, is taken
in closed form.

The sup over disturbance signals: the successor set is, for a disturbance that may switch
inside the period, a convex set whose vertices are the constant extremes once beta_bar is
raised by delta_bar * hold / 4 (a switching delta moves zeta_r by at most delta_bar hold^2 / 4
more than a constant one with the same effect on zeta_v). The value has convex sublevel sets
(linear dynamics, convex cost, convex input bounds), so the max over that set sits at a
vertex: four constant extremes per control.

Compared with finite differences at the CFL step, one semi-Lagrangian step per hold period
adds far less numerical dissipation (which in a max-over-time problem acts like an extra
random disturbance and slowly inflates the bound) and costs a few sparse mat-vecs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse

from scaffold_agents.robot.fastrack.dynamics import RelativeDoubleIntegrator
from scaffold_agents.robot.fastrack.grid import Grid2D


@dataclass(frozen=True)
class SampledGameSolution:
    grid: Grid2D
    controls: np.ndarray  # (n_u,), ascending
    hold_values: np.ndarray  # (n_u, n_r, n_v): W_u, the worst value after holding u for one period
    values: np.ndarray  # (n_r, n_v): V = min_u W_u
    cost: np.ndarray  # (n_r, n_v): l
    value_cap: float  # values are min(V, cap): exact for every level below the cap
    iterations: int
    horizon_s: float
    min_value_history: np.ndarray  # min V after each iteration
    rise_per_period: np.ndarray  # largest rise on the level set over each period, / level
    converged: bool


def running_max_abs_quadratic(q0: np.ndarray, q1: np.ndarray, q2: np.ndarray, t_end: float) -> np.ndarray:
    """max over t in [0, t_end] of |q0 + q1 t + q2 t^2 / 2| (elementwise)."""
    end = np.abs(q0 + q1 * t_end + 0.5 * q2 * t_end * t_end)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_star = np.where(q2 != 0.0, -q1 / np.where(q2 != 0.0, q2, 1.0), 0.0)
    t_star = np.clip(t_star, 0.0, t_end)
    vertex = np.abs(q0 + q1 * t_star + 0.5 * q2 * t_star * t_star)
    return np.maximum(np.maximum(np.abs(q0), end), vertex)


def disturbance_vertices(system: RelativeDoubleIntegrator, hold_s: float) -> list[tuple[float, float]]:
    """The four constant (beta, delta) extremes that cover every disturbance signal over one hold."""
    beta_bar = system.beta_bar + system.delta_bar * hold_s / 4.0
    return [(beta, delta) for beta in (-beta_bar, beta_bar) for delta in (-system.delta_bar, system.delta_bar)]


def build_transitions(
    system: RelativeDoubleIntegrator, grid: Grid2D, hold_s: float, controls: np.ndarray, value_cap: float
) -> tuple[scipy.sparse.csr_matrix, np.ndarray]:
    """All (control, disturbance vertex) one-hold transitions stacked into one sparse matrix.

    Returns (M, floor) with M of shape (n_u * 4 * n, n) and floor of shape (n_u, 4, n) such that
    W_u = max over vertices of max(floor, M @ V). The floor is the running max of the cost over
    the hold; a successor off the grid gets an empty row and the cap as its floor (leaving the
    grid counts as the worst outcome).
    """
    zeta_r, zeta_v = grid.mesh()
    matrices = []
    floors = []
    for u in controls:
        for beta, delta in disturbance_vertices(system, hold_s):
            accel = u - delta
            next_r = zeta_r + (zeta_v - beta) * hold_s + 0.5 * accel * hold_s * hold_s
            next_v = zeta_v + accel * hold_s
            running = running_max_abs_quadratic(
                zeta_r - system.lag_s * zeta_v, zeta_v - beta - system.lag_s * accel, np.full_like(zeta_r, accel),
                hold_s
            ).ravel()
            matrix, outside_cells = grid.interpolation_matrix(next_r, next_v)
            outside = outside_cells > 0
            if outside.any():
                keep = scipy.sparse.diags((~outside).astype(float))
                matrix = (keep @ matrix).tocsr()
            matrices.append(matrix)
            floors.append(np.where(outside, value_cap, np.minimum(running, value_cap)))
    stacked = scipy.sparse.vstack(matrices, format="csr")
    return stacked, np.array(floors).reshape(len(controls), 4, -1)


@dataclass(frozen=True)
class Convergence:
    """When to stop iterating: every ``period_s`` of horizon, compare the values on the level
    set {V <= (1 + level_slack) min V} with one period earlier; stop once none rose by more
    than ``rise_tol`` times the level (and at least ``min_horizon_s`` has been iterated)."""

    period_s: float
    min_horizon_s: float
    max_horizon_s: float
    rise_tol: float = 0.005
    level_slack: float = 0.01


def solve_sampled_game(
    system: RelativeDoubleIntegrator,
    grid: Grid2D,
    hold_s: float,
    controls: np.ndarray,
    convergence: Convergence,
    value_cap: float,
) -> SampledGameSolution:
    """Iterate the held-control DP from V = l until ``convergence`` says stop.

    Values are kept as min(V, value_cap), and a node that reaches the cap is not updated again
    (values only grow). Max and min commute with the cap; a bilinear average can differ only in
    a cell with a corner above the cap, where every corner is within that cell's oscillation of
    it. So sublevel sets agree with the uncapped DP for every level below the cap minus one
    cell's oscillation (tracking_error_bound.py checks the level it reads is well below).
    """
    if hold_s <= 0:
        raise ValueError("hold_s must be > 0")
    controls = np.sort(np.asarray(controls, dtype=float))
    if controls[0] < system.u_min - 1e-12 or controls[-1] > system.u_max + 1e-12:
        raise ValueError("controls must lie inside [u_min, u_max]")
    cost = system.cost(grid)
    n = grid.n_r * grid.n_v
    n_u = len(controls)
    matrix, floor = build_transitions(system, grid, hold_s, controls, value_cap)
    # float32 halves the memory traffic of the mat-vec; values are O(0.1 m) with O(1e-5) steps.
    values = np.minimum(cost.ravel(), value_cap).astype(np.float32)
    per_period = max(1, int(round(convergence.period_s / hold_s)))
    min_iter = int(np.ceil(convergence.min_horizon_s / hold_s - 1e-9))
    max_iter = max(min_iter, int(np.ceil(convergence.max_horizon_s / hold_s - 1e-9)))
    history = []
    rises = []
    snapshot = values.copy()
    sub_matrix: np.ndarray | None = None
    sub_floor = np.empty(0, dtype=np.float32)  # set with sub_matrix, before its first use
    k = 0
    while k < max_iter:
        if sub_matrix is None or k % 64 == 0:
            active = np.nonzero(values < value_cap)[0]
            rows = (np.arange(n_u * 4)[:, None] * n + active[None, :]).ravel()
            sub_matrix = matrix[rows].astype(np.float32)
            sub_floor = floor[:, :, active].astype(np.float32)
        successor = (sub_matrix @ values).reshape(n_u, 4, -1)
        np.maximum(successor, sub_floor, out=successor)
        values[active] = successor.max(axis=1).min(axis=0)
        history.append(float(values.min()))
        k += 1
        if k % per_period == 0:
            level = (1.0 + convergence.level_slack) * history[-1]
            on_level_set = values <= level
            rises.append(float((values - snapshot)[on_level_set].max()) / level)
            snapshot = values.copy()
            if k >= min_iter and rises[-1] <= convergence.rise_tol:
                break
    # Final tables in full double precision: one more step over every node.
    successor = (matrix @ values.astype(float)).reshape(n_u, 4, n)
    hold_values = np.minimum(np.maximum(successor, floor).max(axis=1), value_cap)
    return SampledGameSolution(
        grid=grid,
        controls=controls,
        hold_values=hold_values.reshape((n_u, *grid.shape)),
        values=hold_values.min(axis=0).reshape(grid.shape),
        cost=cost,
        value_cap=value_cap,
        iterations=k + 1,
        horizon_s=(k + 1) * hold_s,
        min_value_history=np.array(history),
        rise_per_period=np.array(rises),
        converged=bool(rises and rises[-1] <= convergence.rise_tol),
    )
