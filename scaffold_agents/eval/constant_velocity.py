"""A constant-velocity human predictor: the baseline without a model of people.

The human keeps walking at the velocity observed over the last ``window_s``
(least squares through the observed positions, zero with fewer than two or
over less than ``MIN_SPAN_S``):

    x(t_obs + k dt) = x_obs + v k dt

and each step's occupancy is that single point, split bilinearly over the
four nearest cell centres (no spread: the predictor is sure). It answers the
same questions as :class:`~scaffold_agents.human_pred.predictor.HumanPredictor`
(``observe``, ``predict`` returning a :class:`~scaffold_agents.human_pred.predictor.HumanPrediction`
on the same window as the model's), so the planner and the risk queries are
unchanged; only the belief is gone. Between steps and past the horizon the
risk queries still grow each footprint at the model's fastest walking speed
(:mod:`scaffold_agents.human_pred.risk`): that is how the query interpolates
in time, not part of the prediction.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from scaffold_agents.human_pred.predictor import (
    HumanPrediction,
    InvalidObservation,
    NoObservation,
    ObservationOutsideArena,
    PredictionError,
    PredictionModel,
)
from scaffold_agents.human_pred.propagation import summed_area_tables

WINDOW_S = 0.5
MIN_SPAN_S = 0.05


class ConstantVelocityPredictor:
    """One human, extrapolated in a straight line. Time is always an argument."""

    def __init__(self, model: PredictionModel, human_id: str | None = None, window_s: float = WINDOW_S) -> None:
        self.model = model
        self.human_id = human_id
        self.window_s = window_s
        self._track: deque[tuple[float, float, float]] = deque()

    def observe(self, t: float, xy) -> None:
        try:
            t, x, y = float(t), float(xy[0]), float(xy[1])
        except (TypeError, ValueError, IndexError) as exc:
            raise InvalidObservation(f"observation must be a time and (x, y) numbers: {exc}") from None
        if not (math.isfinite(t) and math.isfinite(x) and math.isfinite(y)):
            raise InvalidObservation(f"observation must be finite, got t={t}, xy=({x}, {y})")
        grid = self.model.grid
        if not (grid.origin[0] <= x <= grid.arena_max[0] and grid.origin[1] <= y <= grid.arena_max[1]):
            raise ObservationOutsideArena(f"position ({x:.3f}, {y:.3f}) is outside the arena")
        if self._track and t < self._track[-1][0]:
            raise InvalidObservation(f"observation at t={t:.6f} is older than the previous one")
        self._track.append((t, x, y))
        while self._track and self._track[0][0] < t - self.window_s:
            self._track.popleft()

    def velocity(self) -> np.ndarray:
        """The least-squares velocity over the window (m/s)."""
        if len(self._track) < 2:
            return np.zeros(2)
        track = np.asarray(self._track)
        t = track[:, 0] - track[:, 0].mean()
        if t.max() - t.min() < MIN_SPAN_S:
            return np.zeros(2)
        p = track[:, 1:] - track[:, 1:].mean(axis=0)
        return (t[:, None] * p).sum(axis=0) / float((t * t).sum())

    def predict(self, t_now: float) -> HumanPrediction:
        if not self._track:
            raise NoObservation(f"human {self.human_id!r}: predict() before any observation")
        if not math.isfinite(float(t_now)):
            raise PredictionError(f"t_now must be finite, got {t_now}")
        m = self.model
        grid = m.grid
        dt = m.time_step
        t_obs, x, y = self._track[-1]
        last = np.array([x, y])
        lag = max(0, min(m.n_steps, math.ceil((float(t_now) - t_obs) / dt - 1e-9)))
        n_steps = m.n_steps + lag
        v = self.velocity()
        centre = grid.free_cell_of(last)
        i0 = centre[0] - m.window_radius
        j0 = centre[1] - m.window_radius
        origin = np.asarray(grid.origin) + grid.resolution * np.array([i0, j0])
        size = m.window_size
        occupancy = np.zeros((n_steps + 1, size, size), dtype=np.float32)
        leaked = np.zeros(n_steps + 1)
        lo, hi = np.asarray(grid.origin, dtype=float), np.asarray(grid.arena_max, dtype=float)
        for k in range(n_steps + 1):
            p = np.clip(last + v * (k * dt), lo, hi)
            f = (p - origin) / grid.resolution - 0.5
            base = np.floor(f).astype(int)
            frac = f - base
            for di in (0, 1):
                for dj in (0, 1):
                    w = (frac[0] if di else 1 - frac[0]) * (frac[1] if dj else 1 - frac[1])
                    a, b = base[0] + di, base[1] + dj
                    if 0 <= a < size and 0 <= b < size:
                        occupancy[k, a, b] += w
                    else:
                        leaked[k] += w
        beta = float(m.betas.max())
        n_goals = len(m.goals)
        return HumanPrediction(
            human_id=self.human_id,
            times=t_obs + dt * np.arange(n_steps + 1),
            occupancy=occupancy,
            leaked=leaked,
            summed_area=summed_area_tables(occupancy),
            origin=(float(origin[0]), float(origin[1])),
            resolution=grid.resolution,
            time_step=dt,
            reach_speed_mps=m.reach_speed,
            position=(float(x), float(y)),
            observed_at=t_obs,
            # No belief: reported as the most rational beta, a straight-line walker's.
            expected_beta=beta,
            expected_speed_mps=float(np.hypot(*v)),
            beta_probabilities=np.where(m.betas == beta, 1.0, 0.0),
            goal_probabilities=np.full(n_goals, 1.0 / n_goals),
            most_likely_goal=(float(m.goals[0, 0]), float(m.goals[0, 1])),
            most_likely_goal_index=0,
            n_chains_propagated=0,
            unpropagated_mass=0.0,
        )
