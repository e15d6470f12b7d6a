"""PARAM 0x2: the parameter TOC (V2), read, write (echoed with the value in effect), set-by-name,
value-updated pushes and default values.

A parameter with an ``on_set`` acts on the drone when written (the controller's gains, the
supervisor's stop switch, the estimator reset, ...); the others are stored and read back.
"""

from __future__ import annotations

import errno
import math
import struct
from typing import TYPE_CHECKING, Callable

from cflib.crazyflie.param import (
    MISC_CHANNEL,
    MISC_GET_DEFAULT_VALUE,
    MISC_GET_DEFAULT_VALUE_V2,
    MISC_GET_EXTENDED_TYPE,
    MISC_SETBYNAME,
    MISC_VALUE_UPDATED,
    READ_CHANNEL,
    TOC_CHANNEL,
    WRITE_CHANNEL,
)
from cflib.crazyflie.toc import CMD_TOC_INFO_V2, CMD_TOC_ITEM_V2
from cflib.crtp.crtpstack import CRTPPort

from scaffold_agents.sim import controller as C
from scaffold_agents.sim.toc import Parameter, coerce

if TYPE_CHECKING:
    from scaffold_agents.sim.firmware.crazyflie import Crazyflie

# Parameter TOC type codes.
U8, U16, U32, F, RO = 0x08, 0x09, 0x0A, 0x06, 0x40

OnSet = Callable[[float], None]
Row = tuple[str, str, int, float, OnSet | None]


# ------------------------------------------------------------------ the TOC
def parameters(fw: Crazyflie) -> list[Parameter]:
    """The parameter TOC of ``fw``, in the order of its ids (the order is part of the TOC's CRC)."""
    rows = _mode_rows(fw) + _estimator_rows(fw) + _position_pid_rows(fw) + _other_rows(fw)
    return [Parameter(k, group, name, code, default, on_set)
            for k, (group, name, code, default, on_set) in enumerate(rows)]


def _stored(group: str, code: int, **defaults: float) -> list[Row]:
    """Parameters that are only stored and read back, in the order given."""
    return [(group, name, code, default, None) for name, default in defaults.items()]


def _mode_rows(fw: Crazyflie) -> list[Row]:
    def stop(value: float) -> None:
        fw.supervisor.emergency_stop_parameter = bool(value)

    return [
        ("stabilizer", "estimator", U8, 0, None),
        ("stabilizer", "controller", U8, 0, None),
        ("stabilizer", "stop", U8, 0, stop),
        ("commander", "enHighLevel", U8, 1, None),
        *_stored("flightmode", U8, stabModeRoll=1, stabModePitch=1, stabModeYaw=0, posSet=0, althold=0, poshold=0,
                 yawMode=1),
    ]


def _estimator_rows(fw: Crazyflie) -> list[Row]:
    start = fw.drones.truth.position[fw.index]

    def reset_estimation(value: float) -> None:
        if value:
            fw.drones.estimator.reset(fw.index, fw.initial_position())
            fw.param_values[fw.param_toc.by_name["kalman.resetEstimation"].ident] = 0

    def set_group_mask(value: float) -> None:
        fw.hl_group_mask = int(value) & 0xFF

    return [
        ("kalman", "resetEstimation", U8, 0, reset_estimation),
        # Set to where the drone sits at boot, as a lab operator (or Crazyswarm) would.
        ("kalman", "initialX", F, float(start[0]), None),
        ("kalman", "initialY", F, float(start[1]), None),
        ("kalman", "initialZ", F, float(start[2]), None),
        ("kalman", "initialYaw", F, 0.0, None),
        ("locSrv", "extPosStdDev", F, 0.01, None),
        ("locSrv", "extQuatStdDev", F, 4.5e-3, None),
        ("hlCommander", "vtoff", F, 0.5, None),
        ("hlCommander", "vland", F, 0.5, None),
        ("hlCommander", "groupmask", U8, 0, set_group_mask),
        ("supervisor", "tmblChckEn", U8, 1, None),
    ]


def _position_pid_rows(fw: Crazyflie) -> list[Row]:
    i, d = fw.index, fw.drones

    def gain(column: int) -> OnSet:
        def apply(value: float) -> None:
            d.controller.gains[i, column] = value
        return apply

    return [
        ("posCtlPid", "xKp", F, 2.0, gain(C.KP_POS_X)),
        ("posCtlPid", "yKp", F, 2.0, gain(C.KP_POS_Y)),
        ("posCtlPid", "zKp", F, 2.0, gain(C.KP_POS_Z)),
        ("posCtlPid", "vxKp", F, 25.0, gain(C.KP_VEL_X)),
        ("posCtlPid", "vyKp", F, 25.0, gain(C.KP_VEL_Y)),
        ("posCtlPid", "vzKp", F, 25.0, gain(C.KP_VEL_Z)),
        ("posCtlPid", "vxKi", F, 1.0, gain(C.KI_VEL_X)),
        ("posCtlPid", "vyKi", F, 1.0, gain(C.KI_VEL_Y)),
        ("posCtlPid", "vzKi", F, 15.0, gain(C.KI_VEL_Z)),
        ("posCtlPid", "thrustBase", U16, float(round(d.params.hover_pwm[i])), gain(C.THRUST_BASE)),
        ("posCtlPid", "thrustMin", U16, 20000, gain(C.THRUST_MIN)),
        ("posCtlPid", "rLimit", F, 20.0, gain(C.ROLL_LIMIT_DEG)),
        ("posCtlPid", "pLimit", F, 20.0, gain(C.PITCH_LIMIT_DEG)),
        ("posCtlPid", "xyVelMax", F, 1.0, gain(C.XY_VEL_MAX)),
        ("posCtlPid", "zVelMax", F, 1.0, gain(C.Z_VEL_MAX)),
    ]


def _other_rows(fw: Crazyflie) -> list[Row]:
    i, d = fw.index, fw.drones

    def low_voltage(value: float) -> None:
        fw.battery.low_voltage = value

    return [
        # The Mellinger controller's: stored and read back; the emulation flies the PID controller.
        *_stored("ctrlMel", F, kp_xy=0.4, kd_xy=0.2, ki_xy=0.05, kp_z=1.25, kd_z=0.4, ki_z=0.05,
                 mass=float(d.params.mass_kg[i]), massThrust=float(d.params.pwm_per_newton[i])),
        ("pm", "lowVoltage", F, 3.2, low_voltage),
        ("pm", "criticalLowVoltage", F, 3.0, None),
        ("firmware", "revision0", U32 | RO, 0x5CAFF01D, None),
        ("firmware", "revision1", U16 | RO, 0, None),
        ("firmware", "modified", U8 | RO, 1, None),
        ("cpu", "flash", U16 | RO, 1024, None),
        ("system", "selftestPassed", U8 | RO, 1, None),
    ]


def apply_all(fw: Crazyflie) -> None:
    """Run every parameter's ``on_set`` with its value (at boot), but the estimator reset."""
    for p in fw.param_toc.items:
        if p.on_set is not None and p.name not in ("resetEstimation",):
            p.on_set(fw.param_values[p.ident])


def set_value(fw: Crazyflie, p: Parameter, value: float) -> None:
    fw.param_values[p.ident] = value
    if p.on_set is not None:
        p.on_set(value)


def _packed_value(fw: Crazyflie, p: Parameter) -> bytes:
    return struct.pack("<" + p.fmt, coerce(fw.param_values[p.ident], p.fmt))


def _packed_default(p: Parameter) -> bytes:
    return struct.pack("<" + p.fmt, coerce(p.default, p.fmt))


# -------------------------------------------------------------- the service
def handle(fw: Crazyflie, channel: int, data: bytes, t: float) -> list[bytes] | None:
    if channel == TOC_CHANNEL:
        return _toc(fw, data)
    if channel == READ_CHANNEL:
        return _read(fw, data)
    if channel == WRITE_CHANNEL:
        return _write(fw, data)
    if channel == MISC_CHANNEL and data:
        if data[0] == MISC_SETBYNAME:
            return _set_by_name(fw, data)
        return _misc_by_id(fw, data)
    return None


def _toc(fw: Crazyflie, data: bytes) -> list[bytes] | None:
    toc = fw.param_toc
    if data == bytes((CMD_TOC_INFO_V2,)):
        fw.toc_info_requests += 1
        return fw.reply(CRTPPort.PARAM, TOC_CHANNEL, struct.pack("<BHI", CMD_TOC_INFO_V2, len(toc), toc.crc))
    if len(data) == 3 and data[0] == CMD_TOC_ITEM_V2:
        fw.toc_item_requests += 1
        item = toc.item_reply(data[1] | data[2] << 8)
        return None if item is None else fw.reply(CRTPPort.PARAM, TOC_CHANNEL, item)
    return None


def _read(fw: Crazyflie, data: bytes) -> list[bytes] | None:
    if len(data) != 2:
        return None
    ident = data[0] | data[1] << 8
    if ident >= len(fw.param_toc):
        return fw.refuse(CRTPPort.PARAM, READ_CHANNEL, data + bytes((errno.ENOENT,)))
    return fw.reply(CRTPPort.PARAM, READ_CHANNEL, data + b"\x00" + _packed_value(fw, fw.param_toc.items[ident]))


def _write(fw: Crazyflie, data: bytes) -> list[bytes] | None:
    if len(data) < 2:
        return None
    ident = data[0] | data[1] << 8
    if ident >= len(fw.param_toc):
        return fw.refuse(CRTPPort.PARAM, WRITE_CHANNEL, data[:2] + bytes((errno.ENOENT,)))
    p = fw.param_toc.items[ident]
    if len(data) != 2 + p.size:
        return None
    if p.read_only:
        return []  # the firmware does not answer writes to read-only parameters
    value = struct.unpack("<" + p.fmt, data[2:])[0]
    if isinstance(value, float) and not math.isfinite(value):
        # Refuse, but answer with the value in effect so cflib's cache stays true.
        return fw.refuse(CRTPPort.PARAM, WRITE_CHANNEL, data[:2] + _packed_value(fw, p))
    set_value(fw, p, value)
    return fw.reply(CRTPPort.PARAM, WRITE_CHANNEL, data[:2] + _packed_value(fw, p))


def _set_by_name(fw: Crazyflie, data: bytes) -> list[bytes] | None:
    """[MISC_SETBYNAME, group\\0, name\\0, type, value]: answered [0, group\\0, name\\0, errno],
    then, if it was set, pushed as MISC_VALUE_UPDATED [1, id u16, value]."""
    first = data.find(b"\0", 1)
    second = data.find(b"\0", first + 1) if first >= 0 else -1
    if first < 0 or second < 0 or len(data) < second + 2:
        return None
    try:
        full_name = data[1:first].decode("ascii") + "." + data[first + 1 : second].decode("ascii")
    except UnicodeDecodeError:
        return None
    p = fw.param_toc.by_name.get(full_name)
    err = _set_by_name_error(fw, p, data[second + 1], data[second + 2 :])
    answer = bytes((MISC_SETBYNAME,)) + data[1 : second + 1] + bytes((err,))
    if err or p is None:
        return fw.refuse(CRTPPort.PARAM, MISC_CHANNEL, answer)
    update = struct.pack("<BH", MISC_VALUE_UPDATED, p.ident) + _packed_value(fw, p)
    return fw.reply(CRTPPort.PARAM, MISC_CHANNEL, answer) + fw.reply(CRTPPort.PARAM, MISC_CHANNEL, update)


def _set_by_name_error(fw: Crazyflie, p: Parameter | None, type_code: int, raw: bytes) -> int:
    """Set ``p`` from ``raw``; the errno of the answer (0: set)."""
    if p is None:
        return errno.ENOENT
    if p.read_only:
        return errno.EACCES
    if type_code != (p.type_code & 0x0F) or len(raw) != p.size:
        return errno.EINVAL
    value = struct.unpack("<" + p.fmt, raw)[0]
    if isinstance(value, float) and not math.isfinite(value):
        return errno.EINVAL
    set_value(fw, p, value)
    return 0


def _misc_by_id(fw: Crazyflie, data: bytes) -> list[bytes] | None:
    """[command, id u16]: the default value (V1 and V2); persistent storage and extended types
    (which no parameter here has) are answered ENOENT."""
    command = data[0]
    if not MISC_GET_EXTENDED_TYPE <= command <= MISC_GET_DEFAULT_VALUE_V2:
        return None
    if len(data) != 3:
        return None
    ident = data[1] | data[2] << 8
    if ident >= len(fw.param_toc):
        return fw.refuse(CRTPPort.PARAM, MISC_CHANNEL, data + bytes((errno.ENOENT,)))
    p = fw.param_toc.items[ident]
    if command == MISC_GET_DEFAULT_VALUE_V2:
        return fw.reply(CRTPPort.PARAM, MISC_CHANNEL, data + b"\x00" + _packed_default(p))
    if command == MISC_GET_DEFAULT_VALUE:
        return fw.reply(CRTPPort.PARAM, MISC_CHANNEL, data + _packed_default(p))
    return fw.refuse(CRTPPort.PARAM, MISC_CHANNEL, data + bytes((errno.ENOENT,)))
