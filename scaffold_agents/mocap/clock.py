"""When may a frame's arrival time stand for its capture time?

The ``motioncapture`` Python package (1.1) hands over a frame without the
system's own timestamp, so the bridge stamps each frame with the moment
``waitForNextFrame()`` returned, minus the system's declared latency
(camera exposure to network). That is exact only while frames arrive live,
one per frame period. After any hiccup (the network stalled, this process was
descheduled, the library buffered frames) the first frames to arrive may be
old ones delivered late, and stamping them "now" would publish stale poses as
fresh. So the clock watches the rhythm of arrivals:

- It learns the frame period P (median of the arrival intervals) from the first
  ``learn_frames`` intervals of every connection, publishing nothing meanwhile.
- A gap (interval > ``gap_factor`` P) or a burst (interval < ``burst_factor`` P)
  breaks the rhythm: frames are held (not published) until ``resync_frames``
  consecutive intervals look live again (>= ``live_factor`` P). Held frames
  still tell which bodies are in view; only their times are distrusted.
- A resync that lasts longer than ``relearn_after_s`` means the rate itself
  changed (the operator changed it on the mocap system): learn P again.

Bound: a published frame arrived no later than (gap_factor - 1) P after it
would have arrived live, e.g. 15 ms at 100 Hz with the default 2.5; a slower
delay is a gap and its frames are held. Dropped frames are estimated from the
intervals (an interval of k P means k - 1 frames were lost), since the package
does not expose frame numbers.
"""

from __future__ import annotations

from collections import deque
from enum import Enum
from typing import Literal


class Verdict(Enum):
    PUBLISH = "publish"  # live: stamp it with its arrival time
    WARMUP = "warmup"  # the interval looks live, but the rhythm is not yet re-established
    HOLD = "hold"  # arrival time not trustworthy (first frame, gap, burst, learning)


class FrameClock:
    """Classifies each frame of one stream by its arrival time (monotonic seconds)."""

    def __init__(self, *, learn_frames: int = 8, gap_factor: float = 2.5, burst_factor: float = 0.3,
                 live_factor: float = 0.5, resync_frames: int = 3, relearn_after_s: float = 2.0,
                 history: int = 64) -> None:
        if not (0 < burst_factor < live_factor < 1 < gap_factor) or learn_frames < 3 or resync_frames < 1:
            raise ValueError("need 0 < burst_factor < live_factor < 1 < gap_factor, learn_frames >= 3, "
                             "resync_frames >= 1")
        self.learn_frames = learn_frames
        self.gap_factor = gap_factor
        self.burst_factor = burst_factor
        self.live_factor = live_factor
        self.resync_frames = resync_frames
        self.relearn_after_s = relearn_after_s
        self._intervals: deque[float] = deque(maxlen=history)
        self.frames = 0
        self.dropped = 0  # frames the system sent (by the rhythm) that never reached us
        self.gaps = 0
        self.bursts = 0
        self.held = 0
        self.restart()

    def restart(self) -> None:
        """A new connection: forget the rhythm (not the counters)."""
        self._last: float | None = None
        self._period: float | None = None
        self._learning: list[float] = []
        self._good_in_a_row = 0
        self._resync_since: float | None = None

    @property
    def period_s(self) -> float | None:
        """The learned frame period (None while learning)."""
        return self._period

    @property
    def state(self) -> Literal["learning", "resyncing", "live"]:
        if self._period is None:
            return "learning"
        return "resyncing" if self._resync_since is not None else "live"

    def on_frame(self, arrival: float) -> Verdict:
        self.frames += 1
        last, self._last = self._last, arrival
        if last is None:
            return self._hold()
        interval = arrival - last
        if self._period is None:
            self._learning.append(interval)
            if len(self._learning) < self.learn_frames:
                return self._hold()
            period = _median(self._learning)
            if period <= 0:
                self._learning.clear()
                return self._hold()
            self._period = period
            self._intervals.clear()
            self._intervals.extend(self._learning)
            self._learning.clear()
            self._start_resync(arrival)
            return self._hold()
        period = self._period
        if interval > 1.5 * period:
            self.dropped += max(0, round(interval / period) - 1)
        if interval > self.gap_factor * period or interval < self.burst_factor * period:
            if interval > self.gap_factor * period:
                self.gaps += 1
            else:
                self.bursts += 1
            if self._resync_since is None:
                self._start_resync(arrival)
            else:
                self._good_in_a_row = 0
                self._maybe_relearn(arrival)
            return self._hold()
        if self._resync_since is None:
            self._remember(interval)
            return Verdict.PUBLISH
        if interval >= self.live_factor * period:
            self._good_in_a_row += 1
            if self._good_in_a_row >= self.resync_frames:
                self._resync_since = None
                self._remember(interval)
                return Verdict.PUBLISH
            return Verdict.WARMUP
        self._good_in_a_row = 0
        self._maybe_relearn(arrival)
        return self._hold()

    def _remember(self, interval: float) -> None:
        # Only live intervals update the period, so a backlog cannot teach it a false one.
        self._intervals.append(interval)
        if len(self._intervals) >= self.learn_frames:
            self._period = _median(self._intervals)

    def _start_resync(self, arrival: float) -> None:
        self._resync_since = arrival
        self._good_in_a_row = 0

    def _maybe_relearn(self, arrival: float) -> None:
        if self._resync_since is not None and arrival - self._resync_since > self.relearn_after_s:
            self._period = None
            self._resync_since = None
            self._learning = []

    def _hold(self) -> Verdict:
        self.held += 1
        return Verdict.HOLD


def _median(values) -> float:
    ordered = sorted(values)
    n = len(ordered)
    mid = n // 2
    return ordered[mid] if n % 2 else 0.5 * (ordered[mid - 1] + ordered[mid])
