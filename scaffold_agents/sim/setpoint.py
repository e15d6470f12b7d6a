"""Setpoints, as the firmware's commander passes them to the controller (``setpoint_t``).

Each axis group has a mode: DISABLE (not controlled from this setpoint),
ABS (hold the given value) or VELOCITY (track the given rate).

* ``mode_xy`` / ``mode_z``: position control of x-y / z. When x-y is
  controlled the controller computes roll and pitch itself.
* ``mode_attitude``: roll and pitch when x-y is not controlled: ABS angles
  or VELOCITY (rates, integrated on board).
* When z is not controlled, ``thrust_pwm`` goes straight to the motors.

Angles are radians in the physics convention (``physics`` module): positive
pitch accelerates toward +x, positive roll toward -y. The null setpoint
(everything disabled, thrust 0) stops the motors.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from enum import IntEnum

import numpy as np


class Mode(IntEnum):
    DISABLE = 0
    ABS = 1
    VELOCITY = 2


def _zeros() -> tuple[float, float, float]:
    return (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Setpoint:
    mode_xy: Mode = Mode.DISABLE
    mode_z: Mode = Mode.DISABLE
    mode_attitude: Mode = Mode.DISABLE
    position: tuple[float, float, float] = field(default_factory=_zeros)
    velocity: tuple[float, float, float] = field(default_factory=_zeros)
    acceleration: tuple[float, float, float] = field(default_factory=_zeros)
    roll: float = 0.0
    pitch: float = 0.0
    roll_rate: float = 0.0
    pitch_rate: float = 0.0
    yaw: float = 0.0  # rad, recorded for ctrltarget.yaw; the physics keeps yaw at 0
    thrust_pwm: float = 0.0

    @property
    def is_null(self) -> bool:
        return (
            self.mode_xy == Mode.DISABLE
            and self.mode_z == Mode.DISABLE
            and self.mode_attitude == Mode.DISABLE
            and self.thrust_pwm == 0.0
        )


NULL_SETPOINT = Setpoint()


def level_out(setpoint: Setpoint) -> Setpoint:
    """The watchdog's first stage: roll and pitch to 0, x-y released, z as it was."""
    return replace(
        setpoint,
        mode_xy=Mode.DISABLE,
        mode_attitude=Mode.ABS,
        roll=0.0,
        pitch=0.0,
        roll_rate=0.0,
        pitch_rate=0.0,
    )


class SetpointTable:
    """The effective setpoint of every drone as arrays, the controller's input."""

    def __init__(self, n: int) -> None:
        self.mode_xy = np.zeros(n, dtype=np.int8)
        self.mode_z = np.zeros(n, dtype=np.int8)
        self.mode_attitude = np.zeros(n, dtype=np.int8)
        self.position = np.zeros((n, 3))
        self.velocity = np.zeros((n, 3))
        self.acceleration = np.zeros((n, 3))
        self.attitude = np.zeros((n, 2))  # [roll, pitch]
        self.attitude_rate = np.zeros((n, 2))
        self.yaw = np.zeros(n)
        self.thrust_pwm = np.zeros(n)
        self.current: list[Setpoint] = [NULL_SETPOINT] * n
        # Set when a drone enters position control between two position-loop steps.
        self.position_loop_stale = False

    def write(self, i: int, sp: Setpoint) -> None:
        old = self.current[i]
        if old is sp:
            return
        if (old.mode_xy == Mode.DISABLE and sp.mode_xy != Mode.DISABLE) or (
            old.mode_z == Mode.DISABLE and sp.mode_z != Mode.DISABLE
        ):
            self.position_loop_stale = True
        self.current[i] = sp
        self.mode_xy[i] = sp.mode_xy
        self.mode_z[i] = sp.mode_z
        self.mode_attitude[i] = sp.mode_attitude
        self.position[i] = sp.position
        self.velocity[i] = sp.velocity
        self.acceleration[i] = sp.acceleration
        self.attitude[i, 0] = sp.roll
        self.attitude[i, 1] = sp.pitch
        self.attitude_rate[i, 0] = sp.roll_rate
        self.attitude_rate[i, 1] = sp.pitch_rate
        self.yaw[i] = sp.yaw
        self.thrust_pwm[i] = sp.thrust_pwm
