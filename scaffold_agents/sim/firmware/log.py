"""LOG 0x5: the log TOC (V2), log blocks (create/append/start/stop/delete/reset) and their periodic data.

Blocks run on the 10 ms control grid; the 24-bit timestamp of a data packet is the block's due
time in ms since boot. Values are converted to the fetch type the client asked for (saturating).
"""

from __future__ import annotations

import errno
import math
import struct
from dataclasses import dataclass, field
from functools import partial
from typing import TYPE_CHECKING, Callable

import numpy as np
from cflib.crazyflie.log import (
    CHAN_LOGDATA,
    CHAN_SETTINGS,
    CHAN_TOC,
    CMD_APPEND_BLOCK,
    CMD_APPEND_BLOCK_V2,
    CMD_CREATE_BLOCK,
    CMD_CREATE_BLOCK_V2,
    CMD_DELETE_BLOCK,
    CMD_GET_INFO_V2,
    CMD_GET_ITEM_V2,
    CMD_RESET_LOGGING,
    CMD_START_LOGGING,
    CMD_STOP_LOGGING,
)
from cflib.crtp.crtpstack import CRTPPort

from scaffold_agents.sim import crtp
from scaffold_agents.sim.physics import GRAVITY, quaternions, specific_force_body
from scaffold_agents.sim.toc import LOG_FORMATS, LogVariable, coerce

if TYPE_CHECKING:
    from scaffold_agents.sim.firmware.crazyflie import Crazyflie

LOG_MAX_BLOCKS = 16
LOG_MAX_OPS = 128
LOG_MAX_PAYLOAD = 26
CMD_START_LOGGING_V2 = 8  # period in ms (u16); not named in cflib 0.1.34
PERIOD_UNIT_S = 0.010  # of CMD_START_LOGGING's period byte
MIN_PERIOD_S = 0.010  # one control tick: blocks are sampled on the control loop's ticks

# Log TOC type codes.
F, U8, U16, I8 = 7, 1, 2, 4

Row = tuple[str, str, int, Callable[[], float]]


@dataclass
class LogBlock:
    ident: int
    variables: list[tuple[LogVariable, str]] = field(default_factory=list)
    period_s: float = 0.0
    running: bool = False
    next_due: float = math.inf
    _struct: struct.Struct | None = None

    @property
    def payload_size(self) -> int:
        return sum(struct.calcsize("<" + fmt) for _, fmt in self.variables)

    def pack(self, timestamp_ms: int) -> bytes:
        if self._struct is None:
            self._struct = struct.Struct("<B3s" + "".join(fmt for _, fmt in self.variables))
        values = [coerce(var.read(), fmt) for var, fmt in self.variables]
        stamp = (timestamp_ms & 0xFFFFFF).to_bytes(3, "little")
        return self._struct.pack(self.ident, stamp, *values)


# ------------------------------------------------------------------ the TOC
def variables(fw: Crazyflie) -> list[LogVariable]:
    """The log TOC of ``fw``, in the order of its ids (the order is part of the TOC's CRC)."""
    rows = (_estimate_rows(fw) + _power_and_radio_rows(fw) + _kalman_and_sensor_rows(fw) + _target_rows(fw)
            + _status_rows(fw))
    return [LogVariable(k, group, name, code, read) for k, (group, name, code, read) in enumerate(rows)]


def _quaternion(fw: Crazyflie) -> np.ndarray:
    return quaternions(fw.drones.truth.attitude[fw.index : fw.index + 1])[0]


def _specific_force(fw: Crazyflie) -> np.ndarray:
    i = fw.index
    truth = fw.drones.truth
    return specific_force_body(truth.attitude[i : i + 1], truth.acceleration[i : i + 1])[0]


XYZ = ("x", "y", "z")
VELOCITY = ("vx", "vy", "vz")
ACCELERATION = ("ax", "ay", "az")
QUATERNION = ("qx", "qy", "qz", "qw")


def _axes(group: str, names: tuple[str, ...], code: int, read: Callable[[int], float]) -> list[Row]:
    """One row per axis k, named ``names[k]``, that reads ``read(k)``."""
    return [(group, name, code, partial(read, k)) for k, name in enumerate(names)]


def _estimate_rows(fw: Crazyflie) -> list[Row]:
    i, est, truth, g = fw.index, fw.drones.estimator, fw.drones.truth, GRAVITY
    return [
        *_axes("stateEstimate", XYZ, F, lambda k: est.position[i, k]),
        *_axes("stateEstimate", VELOCITY, F, lambda k: est.velocity[i, k]),
        *_axes("stateEstimate", ACCELERATION, F, lambda k: est.acceleration[i, k] / g),
        ("stateEstimate", "roll", F, lambda: math.degrees(truth.attitude[i, 0])),
        # The firmware logs pitch in its legacy convention (sign flipped).
        ("stateEstimate", "pitch", F, lambda: -math.degrees(truth.attitude[i, 1])),
        ("stateEstimate", "yaw", F, lambda: 0.0),
        *_axes("stateEstimate", QUATERNION, F, lambda k: _quaternion(fw)[k]),
        ("stabilizer", "roll", F, lambda: math.degrees(truth.attitude[i, 0])),
        ("stabilizer", "pitch", F, lambda: -math.degrees(truth.attitude[i, 1])),
        ("stabilizer", "yaw", F, lambda: 0.0),
        ("stabilizer", "thrust", F, lambda: fw.drones.thrust_command[i]),
    ]


def _power_and_radio_rows(fw: Crazyflie) -> list[Row]:
    battery = fw.battery
    return [
        ("pm", "vbat", F, lambda: battery.voltage),
        ("pm", "vbatMV", U16, lambda: 1000.0 * battery.voltage),
        ("pm", "state", I8, lambda: battery.state),
        ("pm", "batteryLevel", U8, lambda: battery.level_percent),
        ("supervisor", "info", U16, fw.supervisor_info),
        ("radio", "rssi", U8, lambda: 35.0),
        ("radio", "isConnected", U8, lambda: 1.0),
    ]


def _kalman_and_sensor_rows(fw: Crazyflie) -> list[Row]:
    i, est, truth, g = fw.index, fw.drones.estimator, fw.drones.truth, GRAVITY
    return [
        *_axes("kalman", ("varPX", "varPY", "varPZ"), F, lambda k: est.p00[i, k]),
        *_axes("kalman", ("stateX", "stateY", "stateZ"), F, lambda k: est.position[i, k]),
        *_axes("kalman", ("statePX", "statePY", "statePZ"), F, lambda k: est.velocity[i, k]),
        *_axes("gyro", ("x", "y"), F, lambda k: math.degrees(truth.attitude_rate[i, k])),
        ("gyro", "z", F, lambda: 0.0),
        *_axes("acc", XYZ, F, lambda k: _specific_force(fw)[k] / g),
    ]


def _target_rows(fw: Crazyflie) -> list[Row]:
    i, d = fw.index, fw.drones
    sp, ctrl = d.setpoints, d.controller
    return [
        *_axes("ctrltarget", XYZ, F, lambda k: sp.position[i, k]),
        *_axes("ctrltarget", VELOCITY, F, lambda k: ctrl.velocity_reference[i, k]),
        *_axes("ctrltarget", ACCELERATION, F, lambda k: sp.acceleration[i, k]),
        ("ctrltarget", "roll", F, lambda: math.degrees(d.attitude_command[i, 0])),
        ("ctrltarget", "pitch", F, lambda: -math.degrees(d.attitude_command[i, 1])),
        ("ctrltarget", "yaw", F, lambda: math.degrees(sp.yaw[i])),
    ]


def _status_rows(fw: Crazyflie) -> list[Row]:
    i, d = fw.index, fw.drones
    return [
        ("sys", "canfly", U8, lambda: float(fw.supervisor.can_fly)),
        ("sys", "isFlying", U8, lambda: float(fw.supervisor.is_flying)),
        ("sys", "isTumbled", U8, lambda: 0.0),
        ("range", "zrange", U16, lambda: 1000.0 * (d.truth.position[i, 2] - d.params.floor_z)),
        # No multi-ranger deck: its sensors read "out of range".
        *(("range", name, U16, lambda: 8000.0) for name in ("front", "back", "left", "right", "up")),
        *_axes("locSrv", XYZ, F, lambda k: fw.ext_position[k]),
        *_axes("locSrv", QUATERNION, F, lambda k: fw.ext_quaternion[k]),
        *(("motor", f"m{k}", U16, lambda: d.thrust_command[i]) for k in range(1, 5)),
    ]


# -------------------------------------------------------------- the service
def handle(fw: Crazyflie, channel: int, data: bytes, t: float) -> list[bytes] | None:
    if channel == CHAN_TOC:
        return _toc(fw, data)
    if channel == CHAN_SETTINGS and data:
        return _control(fw, data, t)
    return None


def _toc(fw: Crazyflie, data: bytes) -> list[bytes] | None:
    toc = fw.log_toc
    if data == bytes((CMD_GET_INFO_V2,)):
        fw.toc_info_requests += 1
        info = struct.pack("<BHIBB", CMD_GET_INFO_V2, len(toc), toc.crc, LOG_MAX_BLOCKS, LOG_MAX_OPS)
        return fw.reply(CRTPPort.LOGGING, CHAN_TOC, info)
    if len(data) == 3 and data[0] == CMD_GET_ITEM_V2:
        fw.toc_item_requests += 1
        item = toc.item_reply(data[1] | data[2] << 8)
        return None if item is None else fw.reply(CRTPPort.LOGGING, CHAN_TOC, item)
    return None


def _answer(fw: Crazyflie, command: int, block_id: int, err: int) -> list[bytes]:
    """The control answer [command, block id, errno]; an error counts as refused."""
    payload = bytes((command, block_id & 0xFF, err))
    return (fw.refuse if err else fw.reply)(CRTPPort.LOGGING, CHAN_SETTINGS, payload)


def _control(fw: Crazyflie, data: bytes, t: float) -> list[bytes] | None:
    """One block command, as the firmware's log.c: [command, block id, ...]."""
    command = data[0]
    if command == CMD_RESET_LOGGING:
        if len(data) != 1:
            return None
        fw.log_blocks.clear()
        return _answer(fw, command, 0, 0)
    if len(data) < 2:
        return None
    handler = _CONTROL.get(command)
    return None if handler is None else handler(fw, command, data, t)


def _lookup(fw: Crazyflie, entries: bytes) -> list[tuple[LogVariable, str]] | None:
    """The (variable, fetch format) pairs of [fetch type, id u16] entries; None if one is unknown."""
    parsed: list[tuple[LogVariable, str]] = []
    for k in range(0, len(entries), 3):
        fetch = entries[k] & 0x0F
        ident = entries[k + 1] | entries[k + 2] << 8
        if fetch not in LOG_FORMATS or ident >= len(fw.log_toc):
            return None
        parsed.append((fw.log_toc.items[ident], LOG_FORMATS[fetch]))
    return parsed


def _create_or_append(fw: Crazyflie, command: int, data: bytes, t: float) -> list[bytes] | None:
    block_id, entries = data[1], data[2:]
    if len(entries) % 3 != 0:
        return None
    parsed = _lookup(fw, entries)
    if parsed is None:
        return _answer(fw, command, block_id, errno.ENOENT)
    blocks = fw.log_blocks
    if command == CMD_CREATE_BLOCK_V2:
        if block_id in blocks:
            return _answer(fw, command, block_id, errno.EEXIST)
        if len(blocks) >= LOG_MAX_BLOCKS:
            return _answer(fw, command, block_id, errno.ENOMEM)
        block = LogBlock(block_id)
    else:
        if block_id not in blocks:
            return _answer(fw, command, block_id, errno.ENOENT)
        block = blocks[block_id]
    if sum(len(b.variables) for b in blocks.values()) + len(parsed) > LOG_MAX_OPS:
        return _answer(fw, command, block_id, errno.ENOMEM)
    candidate = LogBlock(block_id, block.variables + parsed, block.period_s, block.running, block.next_due)
    if candidate.payload_size > LOG_MAX_PAYLOAD:
        return _answer(fw, command, block_id, errno.E2BIG)
    blocks[block_id] = candidate
    return _answer(fw, command, block_id, 0)


def _start(fw: Crazyflie, command: int, data: bytes, t: float) -> list[bytes] | None:
    block_id = data[1]
    if command == CMD_START_LOGGING and len(data) == 3:
        period_s = data[2] * PERIOD_UNIT_S
    elif command == CMD_START_LOGGING_V2 and len(data) == 4:
        period_s = (data[2] | data[3] << 8) / 1000.0
    else:
        return None
    block = fw.log_blocks.get(block_id)
    if block is None:
        return _answer(fw, command, block_id, errno.ENOENT)
    if period_s < MIN_PERIOD_S:
        return _answer(fw, command, block_id, errno.EINVAL)
    block.period_s = period_s
    block.running = True
    block.next_due = fw.next_tick(t) + period_s
    return _answer(fw, command, block_id, 0)


def _stop(fw: Crazyflie, command: int, data: bytes, t: float) -> list[bytes] | None:
    if len(data) != 2:
        return None
    block = fw.log_blocks.get(data[1])
    if block is None:
        return _answer(fw, command, data[1], errno.ENOENT)
    block.running = False
    return _answer(fw, command, data[1], 0)


def _delete(fw: Crazyflie, command: int, data: bytes, t: float) -> list[bytes] | None:
    if len(data) != 2:
        return None
    if fw.log_blocks.pop(data[1], None) is None:
        return _answer(fw, command, data[1], errno.ENOENT)
    return _answer(fw, command, data[1], 0)


def _v1(fw: Crazyflie, command: int, data: bytes, t: float) -> list[bytes] | None:
    return _answer(fw, command, data[1], errno.ENOEXEC)  # firmware 2024 has dropped the V1 block commands


_CONTROL: dict[int, Callable[[Crazyflie, int, bytes, float], list[bytes] | None]] = {
    CMD_CREATE_BLOCK_V2: _create_or_append,
    CMD_APPEND_BLOCK_V2: _create_or_append,
    CMD_START_LOGGING: _start,
    CMD_START_LOGGING_V2: _start,
    CMD_STOP_LOGGING: _stop,
    CMD_DELETE_BLOCK: _delete,
    CMD_CREATE_BLOCK: _v1,
    CMD_APPEND_BLOCK: _v1,
}


def sample(fw: Crazyflie, t: float) -> None:
    """Pack the log blocks due at t into ``fw.outbox`` (called on every control tick).

    While nobody listens (``fw.streaming`` is False), due blocks are skipped rather than packed.
    """
    for block in fw.log_blocks.values():
        if block.running and t + 1e-6 >= block.next_due:
            if fw.streaming:
                stamp = int(round((block.next_due - fw.boot_time) * 1000.0))
                fw.outbox.append(bytes((crtp.header(CRTPPort.LOGGING, CHAN_LOGDATA),)) + block.pack(stamp))
            block.next_due += block.period_s
            if block.next_due < t:
                block.next_due = t + block.period_s
