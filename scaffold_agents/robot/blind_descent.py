"""The descent of a drone that lost its mocap, on its onboard estimator (docs/safety.md).

Blind, the estimate is the IMU's dead reckoning. The IMU feels accelerations,
never the wind's velocity term d_v, so the estimate drifts from the truth by up
to ``d_v`` per second and axis, upwards as well as down. A descent that stopped
its motors where the *estimate* reached the floor would drop a drone blown
upwards from as high as ``d_v * t_blind`` (0.73 m measured: 5 s blind at
d_v = 0.2 m/s). So the reference goes on down past the estimated floor,

    z_ref(t) = z_hold - v_descent * (t - t_descent),

until the drone is on the floor. There its estimate stops falling while the
reference goes on down, whichever way it drifted: once the descent has run
``settle_s`` (the position loop is on the ramp: a P loop lags a 0.25 m/s ramp
by a constant v / k_p, 0.13 m measured) and the estimate fell less than
``stall_m`` in the last ``window_s`` (the reference fell
``descent_mps * window_s``), it has touched down, and the motors stop.

Without the estimate (its log lost) the descent ends where no drift within the
bound can leave it in the air, z_ref <= -d_v * (t - t_blind); a drone blown up
at d_v descends at v_descent - d_v, so that floor is met only while
``descent_mps > drift_mps``, and is frozen where the reference passed 0
otherwise (the most a blind drone can then do).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field


@dataclass(frozen=True)
class BlindDescentSettings:
    descent_mps: float = 0.25
    drift_mps: float = 0.0  # the robot type's disturbance_velocity_mps: how fast the estimate may drift
    settle_s: float = 1.0
    window_s: float = 0.5
    stall_m: float = 0.04  # a third of what the reference falls in the window


@dataclass
class BlindDescent:
    """Where the held setpoint is while blind; ``step`` lowers it and says when to stop the motors."""

    settings: BlindDescentSettings
    x: float
    y: float
    z: float
    blind_since_s: float
    floor_z: float | None = None  # where the descent ends without touchdown; set once z_ref <= 0
    descent_since_s: float | None = None
    estimates: deque[tuple[float, float]] = field(default_factory=deque)  # (t, z) over the last window

    def step(self, now_s: float, dt_s: float, estimate_z: float | None) -> bool:
        """Lower the reference by one tick; True once the drone is on the floor.

        ``estimate_z``: the onboard estimate's height (None when its log is stale).
        """
        if self.descent_since_s is None:
            self.descent_since_s = now_s
        self.z -= self.settings.descent_mps * dt_s
        drift_floor = -self.settings.drift_mps * max(0.0, now_s - self.blind_since_s)
        if self.z <= 0.0 and (self.floor_z is None or self.settings.descent_mps > self.settings.drift_mps):
            self.floor_z = drift_floor
        if self._touched_down(now_s, estimate_z):
            return True
        return self.floor_z is not None and self.z <= self.floor_z

    def _touched_down(self, now_s: float, estimate_z: float | None) -> bool:
        """Whether the estimate stalled over the last window while the reference fell."""
        if estimate_z is None:
            self.estimates.clear()
            return False
        window = self.settings.window_s
        self.estimates.append((now_s, estimate_z))
        while len(self.estimates) > 1 and now_s - self.estimates[1][0] >= window:
            self.estimates.popleft()
        then_s, then_z = self.estimates[0]
        assert self.descent_since_s is not None  # set by step
        armed = now_s - self.descent_since_s >= self.settings.settle_s and now_s - then_s >= window
        return armed and then_z - estimate_z < self.settings.stall_m
