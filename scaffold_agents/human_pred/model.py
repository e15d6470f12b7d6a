"""The noisily-rational walker: actions, Q-values and the Boltzmann action likelihood.

A human at ``x`` picks an action ``u`` every time step ``dt``: stay, or walk one
step of length ``l = v dt`` along one of ``n`` evenly spaced headings. With
goal ``theta`` and the shortest walking distance ``d_theta`` around obstacles
(:mod:`shortest_path`), the Q-value counts the time to the goal in steps:

    Q(x, u; theta) = -1 - (d_theta(x + l e_u) - d_theta(x)) / l

(one step spent, plus the change in remaining steps). Walking straight along
the shortest path scores 0, standing still or walking sideways -1, walking
back -2; moves that end outside the arena or inside an obstacle are invalid
(Q = -inf). Because Q is in steps, ``beta`` is dimensionless: with 8 headings,
``beta = 10`` puts ~90 % of the mass on the best heading and the rest on its
two neighbours, ``beta = 0.05`` is close to a uniform random walk.

    P(u | x; beta, theta) = exp(beta Q(x, u; theta)) / sum_u' exp(beta Q(x, u'; theta))

Where the goal cannot be reached at all, every valid action scores -1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scaffold_agents.human_pred.grid import ArenaGrid
from scaffold_agents.human_pred.shortest_path import VisibilityGraph

STAY = 0


@dataclass(frozen=True)
class ActionSet:
    """Stay (index 0) plus ``n_headings`` unit headings, counter-clockwise from +x."""

    n_headings: int = 8

    def __post_init__(self) -> None:
        if self.n_headings < 8:
            raise ValueError(f"at least 8 headings are needed, got {self.n_headings}")

    @property
    def size(self) -> int:
        return self.n_headings + 1

    @property
    def directions(self) -> np.ndarray:
        """(A, 2) unit vectors; row 0 (stay) is zero."""
        angles = 2.0 * np.pi * np.arange(self.n_headings) / self.n_headings
        return np.vstack([np.zeros((1, 2)), np.column_stack([np.cos(angles), np.sin(angles)])])


def q_values(
    distance_here: np.ndarray,
    distance_next: np.ndarray,
    valid: np.ndarray,
    step_length: float,
) -> np.ndarray:
    """Q in steps (..., A) from d(x) (...,) and d(x + l e_u) (..., A); invalid -> -inf.

    Action 0 must be stay; it is always valid.
    """
    here = np.asarray(distance_here, dtype=np.float64)[..., None]
    nxt = np.asarray(distance_next, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        q = -1.0 - (nxt - here) / step_length
    q[..., STAY] = -1.0
    reachable = np.isfinite(here)
    # A goal that cannot be reached gives no preference: every valid action is "one step".
    q = np.where(reachable, q, -1.0)
    ok = np.asarray(valid, dtype=bool) & (np.isfinite(q))
    ok[..., STAY] = True
    return np.where(ok, q, -np.inf)


def boltzmann(q: np.ndarray, betas: np.ndarray) -> np.ndarray:
    """P(u | x; beta, theta) (B, ..., A) from Q (..., A); -inf actions get probability 0."""
    betas = np.asarray(betas, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    top = np.max(q, axis=-1, keepdims=True)  # finite: stay is always valid
    shaped = betas.reshape((-1,) + (1,) * q.ndim) * (q - top)[None]
    weights = np.exp(shaped)
    return weights / weights.sum(axis=-1, keepdims=True)


def destinations_valid(grid: ArenaGrid, points: np.ndarray) -> np.ndarray:
    """True where a walker may stand: inside the arena and outside every obstacle."""
    return grid.contains(points) & ~grid.point_in_obstacle(points)


def q_at_points(
    grid: ArenaGrid,
    graph: VisibilityGraph,
    goals: np.ndarray,
    actions: ActionSet,
    step_length: float,
    points: np.ndarray,
) -> np.ndarray:
    """Exact Q (P, G, A) at arbitrary points (P, 2), from exact walking distances."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    dest = points[:, None, :] + step_length * actions.directions[None, :, :]  # (P, A, 2)
    flat = np.vstack([points, dest.reshape(-1, 2)])
    dist = graph.distances(flat, goals)  # (G, P + P A)
    n = len(points)
    here = dist[:, :n].T  # (P, G)
    nxt = dist[:, n:].reshape(len(goals), n, actions.size).transpose(1, 0, 2)  # (P, G, A)
    valid = destinations_valid(grid, dest)[:, None, :]  # (P, 1, A)
    return q_values(here, nxt, np.broadcast_to(valid, nxt.shape), step_length)


def q_table(
    grid: ArenaGrid,
    graph: VisibilityGraph,
    goals: np.ndarray,
    actions: ActionSet,
    step_length: float,
) -> np.ndarray:
    """Q (nx, ny, G, A) at every cell centre; blocked cells keep only "stay"."""
    cx, cy = np.meshgrid(grid.cell_centres_x, grid.cell_centres_y, indexing="ij")
    centres = np.column_stack([cx.ravel(), cy.ravel()])
    q = q_at_points(grid, graph, goals, actions, step_length, centres)
    q = q.reshape(grid.shape + q.shape[1:])
    blocked = ~grid.free
    q[blocked] = -np.inf
    q[blocked, :, STAY] = -1.0
    return q
