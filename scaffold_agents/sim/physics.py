"""Near-hover quadcopter physics for every drone of the lab at once, plus wind gusts.

The model is the one the FaSTrack controller is designed for (docs/design.md section 1),
per drone, with world frame x, y, z (z up) and yaw held at 0:

    x'  = vx + dvx            vx' = g tan(pitch) + dax
    y'  = vy + dvy            vy' = -g tan(roll) + day
    z'  = vz + dvz            vz' = T / m - g + daz

with T = clip(thrust_pwm, 0, pwm_max) / pwm_per_newton, and an attitude that
follows its command with a first-order lag of time constant tau:

    roll' = (roll_cmd - roll) / tau,   pitch' = (pitch_cmd - pitch) / tau

``pitch`` is the rotation about +y (nose down), so a positive pitch
accelerates toward +x; ``roll`` is the rotation about +x, so a positive roll
accelerates toward -y. These are the angles the robot process passes to
``cf.commander.send_setpoint`` (cflib negates pitch on the wire; the firmware
emulation undoes that).

The disturbances d_v (added to the position rate) and d_a (added to the
acceleration) are wind gusts bounded per axis by the robot type's
``disturbance_velocity_mps`` and ``disturbance_accel_mps2`` times
``Sim.disturbance_scale``: with a scale of 1 the true system stays inside the
model the tracking error bound was computed for; above 1 it does not.

Ground contact: the floor (the arena's lowest z) holds a drone whose net
vertical acceleration is not upward; a drone resting there does not slide and
the wind does not move it. Landing on the floor stops the vertical motion; the step's recorded
acceleration is then the true velocity change over the step (the floor's
impulse), so the IMU feels the impact and, at rest, the floor's support
(specific force +g up), as a real accelerometer does.
Tilt is clamped at 60 degrees so that tan() stays finite whatever a client
commands.

Nothing here reads a clock: every function takes the time step (and gusts
take the time) as arguments, so a harness can run it faster than real time.
The step is a numba kernel called per drone by ``drones.run_physics_steps``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numba import njit

from scaffold_agents.runtime.config import Fleet, Robot

GRAVITY = 9.81
PHYSICAL_TILT_LIMIT_RAD = math.radians(60.0)


@dataclass(frozen=True)
class QuadParams:
    """Per-drone physical constants, arrays of shape (N,)."""

    mass_kg: np.ndarray
    pwm_per_newton: np.ndarray
    pwm_max: np.ndarray
    attitude_tau_s: np.ndarray
    disturbance_velocity_mps: np.ndarray  # bound after Sim.disturbance_scale
    disturbance_accel_mps2: np.ndarray
    floor_z: float = 0.0

    @property
    def max_thrust_n(self) -> np.ndarray:
        return self.pwm_max / self.pwm_per_newton

    @cached_property
    def hover_pwm(self) -> np.ndarray:
        return self.mass_kg * GRAVITY * self.pwm_per_newton

    @classmethod
    def from_fleet(cls, fleet: Fleet, robots: list[Robot] | None = None) -> "QuadParams":
        robots = list(fleet.robots) if robots is None else robots
        types = [fleet.robot_types[robot.type] for robot in robots]
        scale = fleet.sim.disturbance_scale

        def column(attr: str) -> np.ndarray:
            return np.array([float(getattr(t, attr)) for t in types])

        return cls(
            mass_kg=column("mass_kg"),
            pwm_per_newton=column("pwm_per_newton"),
            pwm_max=column("pwm_max"),
            attitude_tau_s=column("attitude_time_constant_s"),
            disturbance_velocity_mps=column("disturbance_velocity_mps") * scale,
            disturbance_accel_mps2=column("disturbance_accel_mps2") * scale,
            floor_z=float(fleet.arena.min[2]),
        )


class QuadState:
    """The true state of N drones; arrays are updated in place by :func:`step`."""

    def __init__(self, positions: np.ndarray) -> None:
        positions = np.asarray(positions, dtype=float)
        n = positions.shape[0]
        self.position = positions.copy()  # (N, 3) m
        self.velocity = np.zeros((n, 3))  # (N, 3) m/s, the body's own velocity (without d_v)
        self.acceleration = np.zeros((n, 3))  # (N, 3) m/s^2 of the last step: what an IMU feels
        self.attitude = np.zeros((n, 2))  # (N, 2) [roll, pitch] rad
        self.attitude_rate = np.zeros((n, 2))  # (N, 2) rad/s
        self.thrust_n = np.zeros(n)  # (N,) applied total thrust
        self.on_ground = np.zeros(n, dtype=bool)
        self.position_rate = np.zeros((n, 3))  # (N, 3) velocity + d_v: what mocap differentiates

    @property
    def n(self) -> int:
        return self.position.shape[0]


def lag_gain(tau_s: np.ndarray, dt: float) -> np.ndarray:
    """Exact discrete gain 1 - exp(-dt/tau) of a first-order lag held for dt (1 for tau = 0)."""
    tau = np.asarray(tau_s, dtype=float)
    with np.errstate(divide="ignore"):
        return np.where(tau > 0, -np.expm1(-dt / np.where(tau > 0, tau, 1.0)), 1.0)


@njit(cache=True)
def step_drone(
    i, position, velocity, acceleration, attitude, attitude_rate, position_rate, thrust_n, on_ground,
    roll_command, pitch_command, thrust_pwm, mass, pwm_per_newton, pwm_max, gain, d_v, d_a, floor_z, dt,
):  # pragma: no cover - compiled
    """Advance drone i by dt under held commands; semi-implicit Euler (velocity, then position)."""
    limit = PHYSICAL_TILT_LIMIT_RAD
    roll_command = min(max(roll_command, -limit), limit)
    pitch_command = min(max(pitch_command, -limit), limit)
    roll0, pitch0 = attitude[i, 0], attitude[i, 1]
    roll = roll0 + gain[i] * (roll_command - roll0)
    pitch = pitch0 + gain[i] * (pitch_command - pitch0)
    attitude[i, 0] = roll
    attitude[i, 1] = pitch
    attitude_rate[i, 0] = (roll - roll0) / dt
    attitude_rate[i, 1] = (pitch - pitch0) / dt

    thrust = min(max(thrust_pwm, 0.0), pwm_max[i]) / pwm_per_newton[i]
    thrust_n[i] = thrust
    ax = GRAVITY * math.tan(pitch) + d_a[i, 0]
    ay = -GRAVITY * math.tan(roll) + d_a[i, 1]
    az = thrust / mass[i] - GRAVITY + d_a[i, 2]
    resting = position[i, 2] <= floor_z and az <= 0.0
    v0x, v0y, v0z = velocity[i, 0], velocity[i, 1], velocity[i, 2]
    if resting:
        ax = ay = az = 0.0
        velocity[i, 0] = velocity[i, 1] = velocity[i, 2] = 0.0
    acceleration[i, 0] = ax
    acceleration[i, 1] = ay
    acceleration[i, 2] = az
    for axis in range(3):
        velocity[i, axis] += acceleration[i, axis] * dt
        rate = 0.0 if resting else velocity[i, axis] + d_v[i, axis]
        position_rate[i, axis] = rate
        position[i, axis] += rate * dt
    below = position[i, 2] < floor_z
    if below:
        position[i, 2] = floor_z
        velocity[i, 2] = max(velocity[i, 2], 0.0)
        position_rate[i, 2] = max(position_rate[i, 2], 0.0)
    on_ground[i] = resting or below
    if resting or below:
        # The floor changed the velocity (the impact's impulse, the stop of a sliding
        # drone): record the step's true mean acceleration, or the IMU sum the estimator
        # integrates misses it and the estimate keeps falling through the floor.
        acceleration[i, 0] = (velocity[i, 0] - v0x) / dt
        acceleration[i, 1] = (velocity[i, 1] - v0y) / dt
        acceleration[i, 2] = (velocity[i, 2] - v0z) / dt


def quaternions(attitude: np.ndarray) -> np.ndarray:
    """(N, 4) unit quaternions [qx, qy, qz, qw] for (N, 2) [roll, pitch] at yaw 0 (ZYX Euler)."""
    half = 0.5 * np.asarray(attitude, dtype=float)
    cr, sr = np.cos(half[:, 0]), np.sin(half[:, 0])
    cp, sp = np.cos(half[:, 1]), np.sin(half[:, 1])
    return np.stack([sr * cp, cr * sp, -sr * sp, cr * cp], axis=1)


def specific_force_body(attitude: np.ndarray, acceleration: np.ndarray) -> np.ndarray:
    """What an accelerometer reads, in the body frame and in m/s^2: R^T (a + g z)."""
    roll, pitch = attitude[:, 0], attitude[:, 1]
    f = acceleration + np.array([0.0, 0.0, GRAVITY])
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    # R = R_y(pitch) R_x(roll) at yaw 0; body = R^T world.
    bx = cp * f[:, 0] - sp * f[:, 2]
    by = sr * sp * f[:, 0] + cr * f[:, 1] + sr * cp * f[:, 2]
    bz = cr * sp * f[:, 0] - sr * f[:, 1] + cr * cp * f[:, 2]
    return np.stack([bx, by, bz], axis=1)


class Gusts:
    """Smooth random wind gusts, bounded per axis, for N drones.

    Each drone and axis has knots every ``period_s`` (with a random phase per
    drone); a knot value u is drawn in [-1, 1], biased toward the edges
    (u = sign(r) sqrt(|r|), r uniform) so the bound is actually exercised, and
    the gust between knots is the cosine blend of its two knots, a convex
    combination, so |d| never exceeds the bound. d_v = u_v * bound_v and
    d_a = u_a * bound_a with independent knots.
    """

    def __init__(
        self,
        bound_velocity: np.ndarray,
        bound_accel: np.ndarray,
        period_s: float,
        rng: np.random.Generator,
        t0: float,
    ) -> None:
        self.bound_velocity = np.asarray(bound_velocity, dtype=float)[:, None]
        self.bound_accel = np.asarray(bound_accel, dtype=float)[:, None]
        self.period_s = float(period_s)
        self._rng = rng
        n = self.bound_velocity.shape[0]
        self._phase = t0 - rng.uniform(0.0, self.period_s, size=n)
        self._knot = np.zeros(n, dtype=np.int64)
        self._u0 = self._draw(n)
        self._u1 = self._draw(n)

    def _draw(self, count: int) -> np.ndarray:
        r = self._rng.uniform(-1.0, 1.0, size=(count, 6))
        return np.sign(r) * np.sqrt(np.abs(r))

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(d_v, d_a), each (N, 3), at time ``t`` (non-decreasing between calls)."""
        s = (t - self._phase) / self.period_s
        knot = np.floor(s).astype(np.int64)
        moved = knot > self._knot
        if moved.any():
            jumped = moved & (knot > self._knot + 1)
            idx = np.flatnonzero(moved)
            self._u0[idx] = self._u1[idx]
            self._u1[idx] = self._draw(idx.size)
            if jumped.any():
                jdx = np.flatnonzero(jumped)
                self._u0[jdx] = self._draw(jdx.size)
            self._knot[idx] = knot[idx]
        frac = np.clip(s - self._knot, 0.0, 1.0)
        w = (0.5 - 0.5 * np.cos(np.pi * frac))[:, None]
        u = self._u0 + w * (self._u1 - self._u0)
        return u[:, :3] * self.bound_velocity, u[:, 3:] * self.bound_accel
