"""A body's velocity from its recent positions: a short least-squares line per axis.

For the samples (t_i, p_i) of the last ``window_s`` seconds, the slope that
minimizes sum_i |p_i - a - v (t_i - t_mean)|^2 is

    v = sum_i (t_i - t_mean)(p_i - p_mean) / sum_i (t_i - t_mean)^2.

It uses each sample's own time, so dropped frames (uneven spacing) are exact,
and it averages noise instead of amplifying it: with position noise sigma and
N samples h apart, var(v) = 12 sigma^2 / (h^2 N (N^2 - 1)), i.e. for N = 6 at
100 Hz and sigma = 1 mm a standard deviation of 0.024 m/s, where the two-point
difference gives sqrt(2) sigma / h = 0.14 m/s. The price is lag: the slope is
the mean velocity over the window, about window_s / 2 old (a bias of
a * window_s / 2 under acceleration a).

History is cut where it would lie:

- a gap longer than ``reset_gap_s`` (the body was occluded, the stream
  stalled): the old samples describe another motion;
- a jump faster than ``max_speed_mps`` between consecutive samples (a mocap
  flip or a label swap): a velocity across it is meaningless;
- time not increasing (a clock step or a repeated frame).

After a cut there is one sample and no velocity: the estimate is zero until
the next sample arrives (one frame later).
"""

from __future__ import annotations

import math
from collections import deque

Vector = tuple[float, float, float]
ZERO: Vector = (0.0, 0.0, 0.0)


class VelocityEstimator:
    """Least-squares velocity of one body over a sliding time window.

    Plain Python floats on purpose: for the handful of samples in a window, numpy's
    per-call overhead costs more than the arithmetic (this runs per body per frame).
    """

    def __init__(self, window_s: float = 0.05, max_samples: int = 32, reset_gap_s: float = 0.25,
                 max_speed_mps: float = 10.0) -> None:
        if not (window_s > 0 and reset_gap_s > 0 and max_speed_mps > 0 and max_samples >= 2):
            raise ValueError("window_s, reset_gap_s and max_speed_mps must be positive, max_samples >= 2")
        self.window_s = window_s
        self.reset_gap_s = reset_gap_s
        self.max_speed_mps = max_speed_mps
        self._samples: deque[tuple[float, float, float, float]] = deque(maxlen=max_samples)
        self.resets = 0  # cuts for gaps, jumps or time going backwards (not the first sample)

    def reset(self) -> None:
        self._samples.clear()

    def update(self, t: float, position: Vector) -> Vector:
        """Add the sample at time ``t`` (seconds, any monotonic clock); return the velocity."""
        samples = self._samples
        x, y, z = position
        if samples:
            t_last, x_last, y_last, z_last = samples[-1]
            dt = t - t_last
            if dt <= 0 or dt > self.reset_gap_s or (
                math.sqrt((x - x_last) ** 2 + (y - y_last) ** 2 + (z - z_last) ** 2) > self.max_speed_mps * dt
            ):
                self.resets += 1
                samples.clear()
        samples.append((t, x, y, z))
        n = len(samples)
        if n < 2:
            return ZERO
        # The window, but never fewer than the two newest samples (one dropped frame in a
        # short window must not blank the estimate). Times relative to the newest keep the
        # sums well conditioned whatever the clock's epoch.
        cutoff = -self.window_s - 1e-9
        window: list[tuple[float, float, float, float]] = []
        for i in range(n - 1, -1, -1):
            ti, xi, yi, zi = samples[i]
            tau = ti - t
            if tau < cutoff and len(window) >= 2:
                break
            window.append((tau, xi, yi, zi))
        m = len(window)
        st = sx = sy = sz = 0.0
        for tau, xi, yi, zi in window:
            st += tau
            sx += xi
            sy += yi
            sz += zi
        tau_mean, x_mean, y_mean, z_mean = st / m, sx / m, sy / m, sz / m
        stt = sxt = syt = szt = 0.0
        for tau, xi, yi, zi in window:
            d = tau - tau_mean
            stt += d * d
            sxt += d * (xi - x_mean)
            syt += d * (yi - y_mean)
            szt += d * (zi - z_mean)
        return (sxt / stt, syt / stt, szt / stt)
