"""What the planner aims at this cycle: the goal, a waiting place, or a landing spot next to the pad.

Pure: time is an argument, no clock, no planner calls (the planning cycle asks
and acts). One small state machine:

    goal ──(no progress for stuck_after_s)──► wait (a place out of people's way)
      ▲                                         │
      └──(a retry reaches the goal cleanly)─────┤
      │                                         ▼
      └──(a retry reaches the goal cleanly)── land_near (the pad blocked by a person
                                                for land_near_after_s: a free spot
                                                within the landing radius)

Progress is ``|xy - goal_xy| + |z - goal_z|`` falling by ``progress_m`` below
its best so far: a robot that keeps "postponing its wait" (a plan that
reaches the goal only by assuming that the people near the way move on) makes
none, so it cannot postpone forever. While it waits or goes to land next to
the pad it retries the goal every ``retry_period_s``, and goes back to it as
soon as a plan reaches it with every constraint holding and nobody assumed
away.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

GOAL, WAIT, LAND_NEAR = "goal", "wait", "land_near"


@dataclass(frozen=True)
class TargetSettings:
    # No progress toward the goal for this long: go and wait out of people's way.
    stuck_after_s: float = 10.0
    # The pad blocked by a person this long: land on a free spot near it.
    land_near_after_s: float = 15.0
    # The pad counts as free again once nobody blocked it for this long: a person standing by it
    # whose prediction flickers at the edge of the robot's footprint keeps it blocked.
    pad_clear_after_s: float = 2.0
    # How far from the pad such a spot may be (fleet: planner.landing_radius_m).
    landing_radius_m: float = 1.5
    # Getting this much closer to the goal than ever before is progress.
    progress_m: float = 0.5
    # While waiting (or landing near the pad), the goal is tried this often.
    retry_period_s: float = 1.0
    # People pass a place on their way when it costs them less than this detour (see fallback).
    waiting_detour_m: float = 1.0
    # An urgent robot (boxed in by higher-priority tubes) that makes no progress gives it up after this.
    urgent_max_s: float = 20.0


class TargetKeeper:
    """Which target the planning cycle aims at, and when to change it."""

    def __init__(self, settings: TargetSettings = TargetSettings()) -> None:
        self.settings = settings
        self.kind = GOAL
        self.point: np.ndarray | None = None  # the waiting place or landing spot (x, y, z)
        self._goal: tuple[float, ...] | None = None
        self._best = math.inf
        self._progress_t = 0.0
        self._pad_blocked_since: float | None = None
        self._pad_seen_blocked = -math.inf  # the last cycle that saw the pad blocked
        self._last_retry = -math.inf
        self._gain_t = -math.inf  # the last real progress (not a fresh start)

    def observe(self, t: float, position: np.ndarray, goal: np.ndarray, pad_blocked: bool) -> None:
        """Advance the clocks for this cycle: progress toward the goal, and how long the pad has been blocked."""
        goal_key = tuple(float(v) for v in goal)
        if goal_key != self._goal:  # a new goal (an operator's goto or land): start afresh
            self._goal = goal_key
            self._reset(t)
        d = float(np.hypot(position[0] - goal[0], position[1] - goal[1]) + abs(position[2] - goal[2]))
        if d < self._best - self.settings.progress_m or self._best == math.inf:
            if self._best != math.inf:
                self._gain_t = t
            self._best = d
            self._progress_t = t
        if pad_blocked:
            self._pad_seen_blocked = t
            if self._pad_blocked_since is None:
                self._pad_blocked_since = t
        elif t - self._pad_seen_blocked >= self.settings.pad_clear_after_s:
            self._pad_blocked_since = None

    def stuck(self, t: float) -> bool:
        """Aiming at the goal but no progress for ``stuck_after_s``."""
        return self.kind == GOAL and t - self._progress_t >= self.settings.stuck_after_s

    def last_progress(self, t0: float) -> float:
        """When the robot last got ``progress_m`` closer to its goal, or ``t0`` if not since ``t0``."""
        return max(t0, self._gain_t)

    def may_land_near(self, t: float) -> bool:
        """The pad has been blocked by a person for ``land_near_after_s`` (gaps shorter than
        ``pad_clear_after_s`` do not count as clear)."""
        since = self._pad_blocked_since
        return since is not None and t - since >= self.settings.land_near_after_s

    def retry_due(self, t: float) -> bool:
        """Away from the goal and time to try it again (then the retry is counted as made)."""
        if self.kind == GOAL or t - self._last_retry < self.settings.retry_period_s:
            return False
        self._last_retry = t
        return True

    def go(self, kind: str, point: np.ndarray, t: float) -> None:
        """Aim at a waiting place (WAIT) or a landing spot (LAND_NEAR) from now on."""
        if kind not in (WAIT, LAND_NEAR):
            raise ValueError(f"kind must be {WAIT!r} or {LAND_NEAR!r}, not {kind!r}")
        self.kind = kind
        self.point = np.asarray(point, dtype=np.float64).copy()
        self._last_retry = t

    def back_to_goal(self, t: float) -> None:
        """A retry reached the goal cleanly: aim at it again, with fresh progress and blocked-pad clocks.

        That plan reached the pad with nobody assumed away, so the pad is not blocked now; keeping
        the old clock sent the robot back to a landing spot the next cycle the prediction wavered,
        and it swapped between the two every second or two (two_rooms seed 6, 32-44 s)."""
        self._reset(t)

    def _reset(self, t: float) -> None:
        """Aim at the goal with fresh progress and blocked-pad clocks (a new goal, or a clean retry)."""
        self.kind = GOAL
        self.point = None
        self._best = math.inf
        self._progress_t = t
        self._last_retry = -math.inf
        self._pad_blocked_since, self._pad_seen_blocked = None, -math.inf
