"""Collision probability for the planner: box mass in O(1) from summed-area tables.

For human i and a robot box ``B = [x - hw_x, x + hw_x] x [y - hw_y, y + hw_y]`` at
time t, ``P_i`` is the predicted mass of the human's centre in B, and

    P(coll) = 1 - prod_i (1 - P_i).

Box mass. With the summed-area table ``S[k, a, b] = sum_{a' < a, b' < b} p_k[a', b']``
the mass of cells ``[a0, a1) x [b0, b1)`` is four look-ups. Every cell that
overlaps B counts whole (the centre may be anywhere in it), so the box is
rounded outward.

Off the window. Each prediction window contains every cell the propagated mass
can reach (the grid model moves mass at most R cells a step); whatever crossed
the window edge anyway is kept as ``leaked[k]`` and added in full to any box
that reaches outside the window. So a box off the window gets ``leaked[k]``,
which is 0 only because the model itself says the human cannot be there.

Between steps (conservative, "time-dilated"). A human walks at most ``reach``
m/s (the fastest speed class), so for ``t_k < t < t_{k+1}`` both

    P_k(B grown by reach (t - t_k))   and   P_{k+1}(B grown by reach (t_{k+1} - t))

bound P(x(t) in B); the larger of the two is returned (on the grid, mass can
move a little faster than a real walker, so neither bound alone is trusted).
At a step's own time (to within 1e-6 of a step) it is that step's value.

Before the first step and past the horizon: the same bound from the nearest
step, growing without limit: ``P_last(B grown by reach (t - t_last))``. It
rises toward the whole mass as t moves past the horizon, never to 0.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import numpy as np
from numba import njit

from scaffold_agents.human_pred.propagation import summed_area_tables  # noqa: F401  (re-exported)

if TYPE_CHECKING:
    from scaffold_agents.human_pred.predictor import HumanPrediction


@njit(cache=True, inline="always")
def _box_mass(table, leaked, h, k, x0, x1, y0, y1, ox, oy, res):
    n = table.shape[2] - 1
    m = table.shape[3] - 1
    # Far from this human's window (the common case): no table look-up at all.
    if x1 < ox or y1 < oy or x0 >= ox + n * res or y0 >= oy + m * res:
        return min(leaked[h, k], 1.0)
    a0 = int(np.floor((x0 - ox) / res))
    a1 = int(np.floor((x1 - ox) / res)) + 1
    b0 = int(np.floor((y0 - oy) / res))
    b1 = int(np.floor((y1 - oy) / res)) + 1
    outside = a0 < 0 or b0 < 0 or a1 > n or b1 > m
    a0 = min(max(a0, 0), n)
    a1 = min(max(a1, 0), n)
    b0 = min(max(b0, 0), m)
    b1 = min(max(b1, 0), m)
    mass = 0.0
    if a1 > a0 and b1 > b0:
        mass = table[h, k, a1, b1] - table[h, k, a0, b1] - table[h, k, a1, b0] + table[h, k, a0, b0]
    if outside:
        mass += leaked[h, k]
    return min(max(mass, 0.0), 1.0)


@njit(cache=True, inline="always")
def _one(tables, leaked, h, last, t0, dt, ox, oy, res, reach, x, y, hx, hy, tq):
    """P_i for one human and one query (see the module docstring for the time rules)."""
    u = (tq - t0) / dt
    k = int(np.floor(u + 0.5))
    if abs(u - k) < 1e-6 and 0 <= k <= last:
        # At a step's own time (up to rounding): that step's grid.
        return _box_mass(tables, leaked, h, k, x - hx, x + hx, y - hy, y + hy, ox, oy, res)
    if u <= 0.0:
        r = reach * (t0 - tq)
        return _box_mass(tables, leaked, h, 0, x - hx - r, x + hx + r, y - hy - r, y + hy + r, ox, oy, res)
    if u >= last:
        r = reach * (tq - (t0 + last * dt))
        return _box_mass(tables, leaked, h, last, x - hx - r, x + hx + r, y - hy - r, y + hy + r, ox, oy, res)
    k = int(np.floor(u))
    r0 = reach * (u - k) * dt
    r1 = reach * (k + 1 - u) * dt
    p0 = _box_mass(tables, leaked, h, k, x - hx - r0, x + hx + r0, y - hy - r0, y + hy + r0, ox, oy, res)
    p1 = _box_mass(tables, leaked, h, k + 1, x - hx - r1, x + hx + r1, y - hy - r1, y + hy + r1, ox, oy, res)
    return max(p0, p1)


@njit(cache=True)
def _human_probabilities(xy, t, half_width, tables, leaked, n_steps, t0, dt, origins, res, reach):
    n_humans = tables.shape[0]
    n = xy.shape[0]
    wide = half_width.shape[0] == n
    out = np.empty((n_humans, n), dtype=np.float64)
    for h in range(n_humans):
        for q in range(n):
            w = q if wide else 0
            out[h, q] = _one(tables, leaked, h, n_steps[h] - 1, t0[h], dt, origins[h, 0], origins[h, 1], res, reach[h],
                             xy[q, 0], xy[q, 1], half_width[w, 0], half_width[w, 1], t[q])
    return out


@njit(cache=True)
def _probability(xy, t, half_width, tables, leaked, n_steps, t0, dt, origins, res, reach):
    """1 - prod_i (1 - P_i) per query, with a cheap skip of humans whose window the box cannot reach."""
    n_humans = tables.shape[0]
    n = xy.shape[0]
    wide = half_width.shape[0] == n
    span = (tables.shape[2] - 1) * res
    out = np.empty(n, dtype=np.float64)
    for q in range(n):
        x = xy[q, 0]
        y = xy[q, 1]
        w = q if wide else 0
        hx = half_width[w, 0]
        hy = half_width[w, 1]
        tq = t[q]
        if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(tq) and np.isfinite(hx) and np.isfinite(hy)):
            raise ValueError("collision queries must be finite (no NaN or inf)")
        if hx < 0.0 or hy < 0.0:
            raise ValueError("half widths must be >= 0")
        free = 1.0
        for h in range(n_humans):
            last = n_steps[h] - 1
            # The farthest the box can be grown for this time (0 inside the steps).
            grow = reach[h] * max(t0[h] - tq, tq - (t0[h] + last * dt), dt)
            ox = origins[h, 0]
            oy = origins[h, 1]
            if x + hx + grow < ox or y + hy + grow < oy or x - hx - grow >= ox + span or y - hy - grow >= oy + span:
                p = min(leaked[h, last], 1.0)
            else:
                p = _one(tables, leaked, h, last, t0[h], dt, ox, oy, res, reach[h], x, y, hx, hy, tq)
            free *= 1.0 - p
        out[q] = 1.0 - free
    return out


class CollisionRisk:
    """Collision probability against every predicted human, for many queries at once.

    Build it once per planning cycle from the latest predictions (one per human,
    all from the same :class:`~scaffold_agents.human_pred.predictor.PredictionModel`),
    then call :meth:`probability` as often as needed.
    """

    def __init__(self, predictions: Sequence["HumanPrediction"]) -> None:
        self.n_humans = len(predictions)
        if not predictions:
            self._tables = np.zeros((0, 1, 2, 2))
            self._leaked = np.zeros((0, 1))
            self._n_steps = np.zeros(0, dtype=np.int64)
            self._t0 = np.zeros(0)
            self._origins = np.zeros((0, 2))
            self._reach = np.zeros(0)
            self._dt = 1.0
            self._res = 1.0
            return
        first = predictions[0]
        shape = first.summed_area.shape[1:]
        for p in predictions:
            if p.summed_area.shape[1:] != shape or p.resolution != first.resolution or p.time_step != first.time_step:
                raise ValueError("all predictions must come from one PredictionModel "
                                 "(same window, resolution, time step)")
        steps = max(p.summed_area.shape[0] for p in predictions)
        self._tables = np.empty((self.n_humans, steps) + shape, dtype=np.float64)
        self._leaked = np.empty((self.n_humans, steps), dtype=np.float64)
        for h, p in enumerate(predictions):
            s = p.summed_area.shape[0]
            self._tables[h, :s] = p.summed_area
            self._tables[h, s:] = p.summed_area[-1]
            self._leaked[h, :s] = p.leaked
            self._leaked[h, s:] = p.leaked[-1]
        self._n_steps = np.array([p.summed_area.shape[0] for p in predictions], dtype=np.int64)
        self._t0 = np.array([p.times[0] for p in predictions], dtype=np.float64)
        self._origins = np.array([p.origin for p in predictions], dtype=np.float64)
        self._reach = np.array([p.reach_speed_mps for p in predictions], dtype=np.float64)
        self._dt = float(first.time_step)
        self._res = float(first.resolution)

    @staticmethod
    def _queries(xy: np.ndarray, t: np.ndarray, half_width: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        xy = np.asarray(xy, dtype=np.float64)
        t = np.asarray(t, dtype=np.float64)
        hw = np.asarray(half_width, dtype=np.float64)
        if xy.ndim != 2 or xy.shape[1] != 2:
            raise ValueError(f"xy must have shape (N, 2), got {xy.shape}")
        n = xy.shape[0]
        if t.shape != (n,):
            raise ValueError(f"t must have shape ({n},), got {t.shape}")
        if hw.shape == (2,):
            hw = hw.reshape(1, 2)
        elif hw.shape != (n, 2):
            raise ValueError(f"half_width must have shape (2,) or ({n}, 2), got {hw.shape}")
        return xy, t, hw

    def per_human(self, xy: np.ndarray, t: np.ndarray, half_width: np.ndarray) -> np.ndarray:
        """(H, N) P_i for each human and query (no skipping: for inspection and tests)."""
        xy, t, hw = self._queries(xy, t, half_width)
        if not (np.isfinite(xy).all() and np.isfinite(t).all() and np.isfinite(hw).all()):
            raise ValueError("collision queries must be finite (no NaN or inf)")
        if (hw < 0).any():
            raise ValueError("half widths must be >= 0")
        return _human_probabilities(
            xy, t, hw, self._tables, self._leaked, self._n_steps, self._t0, self._dt, self._origins, self._res,
            self._reach
        )

    def probability(self, xy: np.ndarray, t: np.ndarray, half_width: np.ndarray) -> np.ndarray:
        """(N,) probability of colliding with at least one human: 1 - prod_i (1 - P_i).

        ``xy`` (N, 2) box centres, ``t`` (N,) absolute times, ``half_width`` (2,) or
        (N, 2). Raises ValueError for NaN/inf or negative half widths.
        """
        xy, t, hw = self._queries(xy, t, half_width)
        return _probability(
            xy, t, hw, self._tables, self._leaked, self._n_steps, self._t0, self._dt, self._origins, self._res,
            self._reach
        )
