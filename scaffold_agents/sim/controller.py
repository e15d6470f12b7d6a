"""The onboard controller of every emulated Crazyflie: cascaded PID, as in the firmware.

Position loop (100 Hz, firmware ``position_controller_pid.c``), per drone and axis:

    v_ref = v_ff + kp_pos (p_ref - p)          (only v_ff in VELOCITY mode)
    v_ref clipped to +-1.1 xy_vel_max / +-1.1 z_vel_max
    tilt  = kp_vel (v_ref - v) + ki_vel integral(v_ref - v) + atan(a_ff / g)
            clipped to +-1.1 tilt_limit                             (x, y)
    T_pwm = thrust_base + 1000 (kp_vz e_vz + ki_vz integral e_vz) + m a_ff,z pwm_per_newton
            clipped to [thrust_min, pwm_max]                        (z)

with the firmware's gains and units (``posCtlPid.*``: kp_pos in 1/s,
kp_vel in degrees per m/s, the z velocity gains in thousands of thrust
units per m/s) and thrust_base the hover thrust of the robot type's mass.
x maps to pitch and y to minus roll (physics convention). Integrators reset
while an axis is not position-controlled and are clamped (anti-windup).

Attitude loop (every physics step, :func:`attitude_command`): the attitude
command is the position loop's tilt when x-y is controlled, else the
setpoint's angles (ABS) or the integral of its rates (VELOCITY), else
level; the thrust is the position loop's when z is controlled, else the
setpoint's raw thrust. The physics lags the attitude behind this command.

The loops are numba kernels over the fleet (tiny arrays make numpy's
per-call overhead dominate; the kernels cost microseconds).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from scaffold_agents.sim.physics import GRAVITY, QuadParams
from scaffold_agents.sim.setpoint import SetpointTable

THRUST_SCALE = 1000.0
# The firmware lets the velocity and tilt limits be exceeded by 10 % (velMaxOverhead, rpLimitOverhead).
LIMIT_OVERHEAD = 1.1
XY_INTEGRAL_LIMIT_DEG = 5.0
Z_INTEGRAL_LIMIT_PWM = 15000.0

# Columns of PositionController.gains.
KP_POS_X, KP_POS_Y, KP_POS_Z = 0, 1, 2
KP_VEL_X, KP_VEL_Y, KP_VEL_Z = 3, 4, 5
KI_VEL_X, KI_VEL_Y, KI_VEL_Z = 6, 7, 8
THRUST_BASE, THRUST_MIN = 9, 10
ROLL_LIMIT_DEG, PITCH_LIMIT_DEG = 11, 12
XY_VEL_MAX, Z_VEL_MAX = 13, 14
N_GAINS = 15

_ABS = 1
_VELOCITY = 2


@njit(cache=True)
def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else (hi if x > hi else x)


@njit(cache=True)
def _position_loop(
    mode_xy, mode_z, sp_pos, sp_vel, sp_acc, est_pos, est_vel, gains, mass, pwm_per_newton, pwm_max,
    integral, v_ref, attitude_desired, thrust_desired, dt,
):  # pragma: no cover - compiled
    n = mode_xy.shape[0]
    for i in range(n):
        for axis in range(3):
            controlled_mode = mode_xy[i] if axis < 2 else mode_z[i]
            v = sp_vel[i, axis]
            if controlled_mode == _ABS:
                v += gains[i, KP_POS_X + axis] * (sp_pos[i, axis] - est_pos[i, axis])
            limit = LIMIT_OVERHEAD * (gains[i, XY_VEL_MAX] if axis < 2 else gains[i, Z_VEL_MAX])
            v = _clip(v, -limit, limit)
            v_ref[i, axis] = v
            error = v - est_vel[i, axis]
            if controlled_mode == 0:
                integral[i, axis] = 0.0
            else:
                ki = max(gains[i, KI_VEL_X + axis], 1e-9)
                bound = (XY_INTEGRAL_LIMIT_DEG if axis < 2 else Z_INTEGRAL_LIMIT_PWM / THRUST_SCALE) / ki
                integral[i, axis] = _clip(integral[i, axis] + error * dt, -bound, bound)
            if axis < 2:
                tilt = (
                    gains[i, KP_VEL_X + axis] * error
                    + gains[i, KI_VEL_X + axis] * integral[i, axis]
                    + math.degrees(math.atan(sp_acc[i, axis] / GRAVITY))
                )
                tilt_limit = LIMIT_OVERHEAD * (gains[i, PITCH_LIMIT_DEG] if axis == 0 else gains[i, ROLL_LIMIT_DEG])
                tilt = math.radians(_clip(tilt, -tilt_limit, tilt_limit))
                if axis == 0:
                    attitude_desired[i, 1] = tilt
                else:
                    attitude_desired[i, 0] = -tilt
            else:
                thrust = (
                    gains[i, THRUST_BASE]
                    + THRUST_SCALE * (gains[i, KP_VEL_Z] * error + gains[i, KI_VEL_Z] * integral[i, 2])
                    + sp_acc[i, 2] * mass[i] * pwm_per_newton[i]
                )
                thrust_desired[i] = _clip(thrust, gains[i, THRUST_MIN], pwm_max[i])


@njit(cache=True)
def attitude_command(
    i, mode_xy, mode_z, mode_attitude, sp_attitude, sp_rate, sp_thrust, attitude_desired, thrust_desired,
    rate_attitude, dt, out,
):  # pragma: no cover - compiled
    """Fill out[0:2] with drone i's [roll, pitch] command; return its thrust (pwm)."""
    if mode_attitude[i] == _VELOCITY:
        rate_attitude[i, 0] += sp_rate[i, 0] * dt
        rate_attitude[i, 1] += sp_rate[i, 1] * dt
    else:
        rate_attitude[i, 0] = 0.0
        rate_attitude[i, 1] = 0.0
    if mode_xy[i] != 0:
        out[0] = attitude_desired[i, 0]
        out[1] = attitude_desired[i, 1]
    elif mode_attitude[i] == _ABS:
        out[0] = sp_attitude[i, 0]
        out[1] = sp_attitude[i, 1]
    elif mode_attitude[i] == _VELOCITY:
        out[0] = rate_attitude[i, 0]
        out[1] = rate_attitude[i, 1]
    else:
        out[0] = 0.0
        out[1] = 0.0
    if mode_z[i] != 0:
        return thrust_desired[i]
    return sp_thrust[i]


class PositionController:
    """Gains and loop state of every drone's controller."""

    def __init__(self, params: QuadParams) -> None:
        n = params.mass_kg.shape[0]
        self.params = params
        gains = np.zeros((n, N_GAINS))
        gains[:, [KP_POS_X, KP_POS_Y, KP_POS_Z]] = 2.0
        gains[:, [KP_VEL_X, KP_VEL_Y, KP_VEL_Z]] = 25.0
        gains[:, [KI_VEL_X, KI_VEL_Y]] = 1.0
        gains[:, KI_VEL_Z] = 15.0
        gains[:, THRUST_BASE] = params.hover_pwm
        gains[:, THRUST_MIN] = 20000.0
        gains[:, [ROLL_LIMIT_DEG, PITCH_LIMIT_DEG]] = 20.0
        gains[:, [XY_VEL_MAX, Z_VEL_MAX]] = 1.0
        self.gains = gains
        self.integral = np.zeros((n, 3))
        self.rate_attitude = np.zeros((n, 2))
        self.attitude_desired = np.zeros((n, 2))
        self.thrust_desired = np.zeros(n)
        self.velocity_reference = np.zeros((n, 3))

    def reset(self, i: int) -> None:
        self.integral[i] = 0.0
        self.rate_attitude[i] = 0.0

    def update(self, sp: SetpointTable, position: np.ndarray, velocity: np.ndarray, dt: float) -> None:
        """One position-loop step for every drone, from the estimated state."""
        p = self.params
        _position_loop(
            sp.mode_xy, sp.mode_z, sp.position, sp.velocity, sp.acceleration, position, velocity,
            self.gains, p.mass_kg, p.pwm_per_newton, p.pwm_max,
            self.integral, self.velocity_reference, self.attitude_desired, self.thrust_desired, dt,
        )
