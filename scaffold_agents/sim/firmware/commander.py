"""COMMANDER 0x3 (legacy RPYT, with the thrust lock) and COMMANDER_GENERIC 0x7 (stop, velocity,
z-distance, hover, full state, position, manual; notify-setpoint-stop), and the commander's
setpoint priorities and watchdog age (firmware ``commander.c``).
"""

from __future__ import annotations

import math
import struct
from typing import TYPE_CHECKING

from cflib.crazyflie.commander import (
    META_COMMAND_CHANNEL,
    SET_SETPOINT_CHANNEL,
    TYPE_FULL_STATE,
    TYPE_HOVER,
    TYPE_HOVER_LEGACY,
    TYPE_MANUAL,
    TYPE_META_COMMAND_NOTIFY_SETPOINT_STOP,
    TYPE_POSITION,
    TYPE_STOP,
    TYPE_VELOCITY_WORLD,
    TYPE_VELOCITY_WORLD_LEGACY,
    TYPE_ZDISTANCE,
    TYPE_ZDISTANCE_LEGACY,
)

from scaffold_agents.sim.setpoint import NULL_SETPOINT, Mode, Setpoint

if TYPE_CHECKING:
    from scaffold_agents.sim.firmware.crazyflie import Crazyflie

PRIORITY_DISABLE = 0
PRIORITY_HIGHLEVEL = 1
PRIORITY_CRTP = 2
# Past this age the streamed setpoint gives way to the high-level commander's.
PRIORITY_TIMEOUT_S = 0.5

RPYT_MIN_THRUST = 1000
RPYT_MAX_THRUST = 60000

_RPYT = struct.Struct("<fffH")
_F5 = struct.Struct("<Bffff")
_FULL_STATE = struct.Struct("<BhhhhhhhhhIhhh")
_MANUAL = struct.Struct("<BfffHB")
_NOTIFY_STOP_SIZE = 5  # [type, remain valid ms u32]

_VELOCITY = (TYPE_VELOCITY_WORLD, TYPE_VELOCITY_WORLD_LEGACY)
_ZDISTANCE = (TYPE_ZDISTANCE, TYPE_ZDISTANCE_LEGACY)
_HOVER = (TYPE_HOVER, TYPE_HOVER_LEGACY)


def finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


class Commander:
    """Setpoint priorities and the setpoint's age (firmware ``commander.c``)."""

    def __init__(self, t: float) -> None:
        self.setpoint: Setpoint = NULL_SETPOINT
        self.timestamp = t
        self.priority = PRIORITY_DISABLE

    def set(self, setpoint: Setpoint, priority: int, t: float) -> bool:
        if priority < self.priority:
            return False
        self.setpoint = setpoint
        self.timestamp = t
        self.priority = priority
        return True

    def relax_priority(self) -> None:
        self.priority = PRIORITY_HIGHLEVEL

    def age(self, t: float) -> float:
        age = t - self.timestamp
        if age > PRIORITY_TIMEOUT_S:
            self.priority = PRIORITY_DISABLE
        return age


def streaming_setpoint(fw: Crazyflie, setpoint: Setpoint, t: float) -> None:
    """A setpoint from the link: it overrides the high-level commander and takes effect at once."""
    if fw.commander.set(setpoint, PRIORITY_CRTP, t):
        fw.planner.disable()
        fw.write_effective_setpoint()


# ------------------------------------------------------------ COMMANDER (RPYT)
def handle_rpyt(fw: Crazyflie, channel: int, data: bytes, t: float) -> list[bytes] | None:
    if channel != SET_SETPOINT_CHANNEL or len(data) != _RPYT.size:
        return None
    roll, wire_pitch, _yaw_rate, thrust = _RPYT.unpack(data)
    if not finite(roll, wire_pitch):
        return None
    if fw.thrust_locked:  # the motors stay off until a zero thrust unlocks them
        if thrust == 0:
            fw.thrust_locked = False
        thrust = 0
    elif thrust < RPYT_MIN_THRUST:
        thrust = 0
    else:
        thrust = min(thrust, RPYT_MAX_THRUST)
    rate_roll = fw.param("flightmode.stabModeRoll") == 0
    rate_pitch = fw.param("flightmode.stabModePitch") == 0
    mode = Mode.VELOCITY if (rate_roll and rate_pitch) else Mode.ABS
    roll_rad = math.radians(roll)
    pitch_rad = -math.radians(wire_pitch)  # cflib negated it on the wire
    if mode == Mode.VELOCITY:
        setpoint = Setpoint(mode_attitude=mode, roll_rate=roll_rad, pitch_rate=pitch_rad, thrust_pwm=float(thrust))
    else:
        setpoint = Setpoint(mode_attitude=mode, roll=roll_rad, pitch=pitch_rad, thrust_pwm=float(thrust))
    streaming_setpoint(fw, setpoint, t)
    return []


# ----------------------------------------------------------- COMMANDER_GENERIC
def handle_generic(fw: Crazyflie, channel: int, data: bytes, t: float) -> list[bytes] | None:
    if not data:
        return None
    kind = data[0]
    if channel == META_COMMAND_CHANNEL:
        if kind == TYPE_META_COMMAND_NOTIFY_SETPOINT_STOP and len(data) == _NOTIFY_STOP_SIZE:
            fw.commander.relax_priority()
            return []
        return None
    if channel != SET_SETPOINT_CHANNEL:
        return None
    setpoint = decode_generic(kind, data)
    if setpoint is None:
        return None
    streaming_setpoint(fw, setpoint, t)
    return []


def decode_generic(kind: int, data: bytes) -> Setpoint | None:
    """The setpoint of a generic setpoint packet of type ``kind``; None if malformed or unknown."""
    if kind == TYPE_STOP:
        return NULL_SETPOINT if len(data) == 1 else None
    if kind in _VELOCITY + _ZDISTANCE + _HOVER + (TYPE_POSITION,):
        return _decode_four_floats(kind, data)
    if kind == TYPE_FULL_STATE:
        if len(data) != _FULL_STATE.size:
            return None
        values = _FULL_STATE.unpack(data)
        pos = tuple(v / 1000.0 for v in values[1:4])
        vel = tuple(v / 1000.0 for v in values[4:7])
        acc = tuple(v / 1000.0 for v in values[7:10])
        return Setpoint(mode_xy=Mode.ABS, mode_z=Mode.ABS, position=pos, velocity=vel, acceleration=acc)
    if kind == TYPE_MANUAL:
        if len(data) != _MANUAL.size:
            return None
        _, roll, wire_pitch, _yaw_rate, thrust, rate = _MANUAL.unpack(data)
        if not finite(roll, wire_pitch):
            return None
        r, p = math.radians(roll), -math.radians(wire_pitch)
        if rate:
            return Setpoint(mode_attitude=Mode.VELOCITY, roll_rate=r, pitch_rate=p, thrust_pwm=float(thrust))
        return Setpoint(mode_attitude=Mode.ABS, roll=r, pitch=p, thrust_pwm=float(thrust))
    return None


def _decode_four_floats(kind: int, data: bytes) -> Setpoint | None:
    if len(data) != _F5.size:
        return None
    _, a, b, c, e = _F5.unpack(data)
    if not finite(a, b, c, e):
        return None
    if kind in _VELOCITY:
        return Setpoint(mode_xy=Mode.VELOCITY, mode_z=Mode.VELOCITY, velocity=(a, b, c))
    if kind in _ZDISTANCE:
        # cflib does not negate pitch here; the firmware's legacy pitch sign applies.
        return Setpoint(mode_z=Mode.ABS, mode_attitude=Mode.ABS, position=(0.0, 0.0, e),
                        roll=math.radians(a), pitch=-math.radians(b))
    if kind in _HOVER:
        # Body-frame velocities; the body frame is the world frame at yaw 0.
        return Setpoint(mode_xy=Mode.VELOCITY, mode_z=Mode.ABS, velocity=(a, b, 0.0), position=(0.0, 0.0, e))
    return Setpoint(mode_xy=Mode.ABS, mode_z=Mode.ABS, position=(a, b, c), yaw=math.radians(e))
