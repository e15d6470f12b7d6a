"""The per-axis relative game as a double integrator, and its Hamiltonian.

In the coordinates the controller works in (see tracking_error_bound.py for how latency and
attitude lag are folded into them) one axis of the tracking game is

    zeta_r' = zeta_v - beta,        |beta|  <= beta_bar   (planner + disturbances)
    zeta_v' = u - delta,            |delta| <= delta_bar  (acceleration disturbance)

with the tracker's u in [u_min, u_max]. The tracker minimises, the disturbance maximises, the
running cost is the physical position error l = |zeta_r - lag * zeta_v| (= |r| without lag).

For a value function V(zeta, tau) (tau = time to go) the Hamiltonian is

    H(p) = min_u max_(beta, delta) p . f
         = p_r zeta_v + beta_bar |p_r| + min(p_v u_min, p_v u_max) + delta_bar |p_v|,

which is piecewise linear in each of p_r and p_v with its kink at 0. ``PiecewiseLinearHamiltonian``
stores the two slopes per component; the solver (hj_solver.py) needs nothing else.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scaffold_agents.robot.fastrack.grid import Grid2D
from scaffold_agents.robot.fastrack.params import AxisGame


@dataclass(frozen=True)
class PiecewiseLinearHamiltonian:
    """H(p_r, p_v) = h(p_r; r_plus, r_minus) + h(p_v; v_plus, v_minus),
    h(p; s+, s-) = s+ max(p, 0) + s- min(p, 0). Slopes broadcast against the grid shape."""

    r_plus: np.ndarray
    r_minus: np.ndarray
    v_plus: np.ndarray
    v_minus: np.ndarray

    def max_partials(self) -> tuple[float, float]:
        """max |dH/dp_r| and max |dH/dp_v| over the grid (the characteristic speeds, for the CFL bound)."""
        r = max(np.max(np.abs(self.r_plus)), np.max(np.abs(self.r_minus)))
        v = max(np.max(np.abs(self.v_plus)), np.max(np.abs(self.v_minus)))
        return float(r), float(v)

    def __call__(self, p_r: np.ndarray, p_v: np.ndarray) -> np.ndarray:
        return piecewise_linear(p_r, self.r_plus, self.r_minus) + piecewise_linear(p_v, self.v_plus, self.v_minus)


def piecewise_linear(p: np.ndarray, s_plus, s_minus) -> np.ndarray:
    return s_plus * np.maximum(p, 0.0) + s_minus * np.minimum(p, 0.0)


@dataclass(frozen=True)
class RelativeDoubleIntegrator:
    """zeta_r' = zeta_v - beta, zeta_v' = u - delta (see the module docstring)."""

    u_min: float
    u_max: float
    beta_bar: float
    delta_bar: float
    lag_s: float = 0.0

    @classmethod
    def from_game(cls, game: AxisGame) -> "RelativeDoubleIntegrator":
        return cls(
            u_min=game.accel_min,
            u_max=game.accel_max,
            beta_bar=game.relative_speed_bound,
            delta_bar=game.disturbance_accel,
            lag_s=game.lag_s,
        )

    def hamiltonian(self, grid: Grid2D) -> PiecewiseLinearHamiltonian:
        _, zeta_v = grid.mesh()
        # Tracker: p_v > 0 -> u_min, p_v < 0 -> u_max. Disturbance: always against p.
        return PiecewiseLinearHamiltonian(
            r_plus=zeta_v + self.beta_bar,
            r_minus=zeta_v - self.beta_bar,
            v_plus=np.asarray(self.u_min + self.delta_bar),
            v_minus=np.asarray(self.u_max - self.delta_bar),
        )

    def cost(self, grid: Grid2D) -> np.ndarray:
        """Physical position error as a function of (zeta_r, zeta_v): |zeta_r - lag zeta_v|."""
        zeta_r, zeta_v = grid.mesh()
        return np.abs(zeta_r - self.lag_s * zeta_v)

    def optimal_control(self, dv_dzeta_v: np.ndarray) -> np.ndarray:
        """Bang-bang on the sign of dV/dzeta_v (continuous-time optimum)."""
        return np.where(dv_dzeta_v > 0, self.u_min, self.u_max)

    def optimal_disturbance(self, dv_dzeta_r: np.ndarray, dv_dzeta_v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(beta, delta) that increase V fastest."""
        return -self.beta_bar * np.sign(dv_dzeta_r), -self.delta_bar * np.sign(dv_dzeta_v)
