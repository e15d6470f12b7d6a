"""Plain data describing one FaSTrack problem: what the tables depend on, and nothing else.

The near-hover quadcopter, per world axis i (yaw held at 0):

    p_i' = v_i + d_v,i          |d_v,i| <= d_v   (velocity disturbance / velocity-estimate error)
    v_i' = alpha_i + d_a,i      |d_a,i| <= d_a   (acceleration disturbance)
    alpha_x = g tan(pitch),  alpha_y = -g tan(roll),  alpha_z = thrust / mass - g

with |pitch|, |roll| <= max_tilt and thrust / mass in [thrust_min, thrust_max]. The commanded
acceleration u_i reaches alpha_i through a first-order lag (time constant ``attitude_time_constant_s``
on x and y; thrust acts at once on z). The planner is a 3D point with |w_i| <= v_p. The controller
runs at control_rate_hz, holds each decision for ``hold_s`` (one period, up to 200 Hz) and acts
on a pose that is up to pose_latency_s old.

x and y are the same game (same authority, bounds and lag), so there are two games: "xy" and "z".
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass

GRAVITY_MPS2 = 9.81
# The controller re-decides at most this often; a faster loop repeats each decision
# (see FastrackParams.calls_per_decision).
MAX_DECISION_RATE_HZ = 200.0


@dataclass(frozen=True)
class FastrackParams:
    """Every robot parameter the value tables depend on (SI units, names say which)."""

    planner_speed_mps: float
    max_tilt_rad: float
    thrust_min_mps2: float
    thrust_max_mps2: float
    disturbance_velocity_mps: float
    disturbance_accel_mps2: float
    attitude_time_constant_s: float
    control_rate_hz: float
    pose_latency_s: float

    @classmethod
    def from_robot_type(cls, robot_type) -> "FastrackParams":
        """From a ``scaffold_agents.runtime.config.RobotType`` (or anything with those fields)."""
        return cls(**{f.name: float(getattr(robot_type, f.name)) for f in dataclasses.fields(cls)})

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"{f.name} must be finite and >= 0, got {value}")
        if self.control_rate_hz <= 0 or self.planner_speed_mps <= 0 or self.max_tilt_rad <= 0:
            raise ValueError("control_rate_hz, planner_speed_mps and max_tilt_rad must be > 0")
        if not self.thrust_min_mps2 < GRAVITY_MPS2 < self.thrust_max_mps2:
            raise ValueError(f"thrust range [{self.thrust_min_mps2}, {self.thrust_max_mps2}] must contain g")
        for game in self.games():
            if min(-game.accel_min, game.accel_max) <= game.disturbance_accel:
                raise ValueError(f"{game.name}: control authority must exceed the acceleration disturbance")

    @property
    def calls_per_decision(self) -> int:
        """Control calls per decision: 1 up to 200 Hz, then enough to keep decisions >= 5 ms apart.

        Holding a decision for less than ~5 ms buys a few millimetres of bound, while every
        extra decision per second adds a dynamic-programming step whose interpolation
        dissipation inflates the computed bound (and its compute time) more than that.
        """
        return max(1, math.ceil(self.control_rate_hz / MAX_DECISION_RATE_HZ - 1e-9))

    @property
    def hold_s(self) -> float:
        """How long each decision is held: ``calls_per_decision`` control periods."""
        return self.calls_per_decision / self.control_rate_hz

    def games(self) -> tuple["AxisGame", "AxisGame"]:
        """The two per-axis games: ("xy", "z")."""
        a_xy = GRAVITY_MPS2 * math.tan(self.max_tilt_rad)
        common = dict(
            planner_speed=self.planner_speed_mps,
            disturbance_velocity=self.disturbance_velocity_mps,
            disturbance_accel=self.disturbance_accel_mps2,
            latency_s=self.pose_latency_s,
            hold_s=self.hold_s,
        )
        xy = AxisGame(name="xy", accel_min=-a_xy, accel_max=a_xy, lag_s=self.attitude_time_constant_s, **common)
        z = AxisGame(
            name="z",
            accel_min=self.thrust_min_mps2 - GRAVITY_MPS2,
            accel_max=self.thrust_max_mps2 - GRAVITY_MPS2,
            lag_s=0.0,
            **common,
        )
        return xy, z

    def key(self, extra: dict | None = None) -> str:
        """Hash of every field (plus ``extra``, e.g. solver settings): the cache key."""
        payload = json.dumps({"params": dataclasses.asdict(self), "extra": extra or {}}, sort_keys=True)
        return hashlib.sha256(payload.encode()).hexdigest()[:20]


@dataclass(frozen=True)
class AxisGame:
    """One axis of the relative game between the quadcopter and the planner.

    Physical state: position error r = p - p_planner, velocity v, actual acceleration alpha.
    The controller sees the pose ``latency_s`` late, holds its command for ``hold_s``, and
    the command u reaches alpha through a first-order lag of time constant ``lag_s``.
    """

    name: str
    accel_min: float
    accel_max: float
    planner_speed: float
    disturbance_velocity: float
    disturbance_accel: float
    lag_s: float
    latency_s: float
    hold_s: float

    @property
    def relative_speed_bound(self) -> float:
        """beta_bar: bound on what moves the (predicted, lag-shifted) error besides the robot.

        The planner (v_p) and the velocity disturbance (d_v), plus the acceleration disturbance
        integrated over the prediction horizon and the lag: (latency + lag) * d_a. See
        tracking_error_bound.py for the derivation.
        """
        return self.planner_speed + self.disturbance_velocity + (self.latency_s + self.lag_s) * self.disturbance_accel

    @property
    def authority(self) -> float:
        """The weaker direction's acceleration authority net of the disturbance (m/s^2)."""
        return min(-self.accel_min, self.accel_max) - self.disturbance_accel

    def analytic_bound(self) -> float:
        """(v_p + d_v)^2 / (a_max - d_a): the continuous-time game's exact TEB (no sampling, latency or lag)."""
        return (self.planner_speed + self.disturbance_velocity) ** 2 / self.authority

    def ideal(self) -> "AxisGame":
        """The same game in continuous time with a fresh pose and no lag (the analytic case)."""
        return dataclasses.replace(self, lag_s=0.0, latency_s=0.0, hold_s=0.0)

    def worst_case_period(self) -> float:
        """Period of the worst-case oscillation: the planner reversing whenever it hurts most.

        Swinging the velocity from +B to -B and back takes 2B/A_down + 2B/A_up.
        """
        beta = self.relative_speed_bound
        down = -self.accel_min - self.disturbance_accel
        up = self.accel_max - self.disturbance_accel
        return 2.0 * beta * (1.0 / down + 1.0 / up)
