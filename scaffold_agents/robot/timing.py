"""Loop timing statistics: tick periods and rates over a sliding window (time is an argument)."""

from __future__ import annotations

import math
from collections import deque

import numpy as np


class PeriodStats:
    """Periods between consecutive ticks, over the last ``window`` ticks."""

    def __init__(self, nominal_s: float, window: int = 1000) -> None:
        self.nominal_s = nominal_s
        self._periods: deque[float] = deque(maxlen=window)
        self._last: float | None = None
        self.ticks = 0

    def tick(self, now: float) -> None:
        if self._last is not None:
            self._periods.append(now - self._last)
        self._last = now
        self.ticks += 1

    def p99_ms(self) -> float:
        if not self._periods:
            return 0.0
        return float(np.percentile(np.fromiter(self._periods, float), 99) * 1e3)

    def max_ms(self) -> float:
        return max(self._periods) * 1e3 if self._periods else 0.0

    def summary_ms(self) -> dict[str, float]:
        if not self._periods:
            return {"nominal": self.nominal_s * 1e3}
        periods = np.fromiter(self._periods, float) * 1e3
        return {
            "nominal": self.nominal_s * 1e3,
            "p50": float(np.percentile(periods, 50)),
            "p99": float(np.percentile(periods, 99)),
            "max": float(periods.max()),
        }


class RateMeter:
    """Events per second over the last ``window_s`` seconds."""

    def __init__(self, window_s: float = 2.0) -> None:
        self.window_s = window_s
        self._times: deque[float] = deque()

    def tick(self, now: float) -> None:
        self._times.append(now)
        self._trim(now)

    def _trim(self, now: float) -> None:
        while self._times and now - self._times[0] > self.window_s:
            self._times.popleft()

    def rate(self, now: float) -> float:
        self._trim(now)
        if len(self._times) < 2:
            return 0.0
        span = self._times[-1] - self._times[0]
        return (len(self._times) - 1) / span if span > 0 else math.inf
