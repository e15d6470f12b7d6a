"""MEM 0x4: one memory, the high-level commander's trajectory memory (4096 bytes), read and write."""

from __future__ import annotations

import errno
import struct
from typing import TYPE_CHECKING

from cflib.crazyflie.mem import CHAN_INFO, CHAN_READ, CHAN_WRITE, CMD_INFO_DETAILS, CMD_INFO_NBR, CMD_INFO_VER
from cflib.crazyflie.mem.memory_element import MemoryElement
from cflib.crtp.crtpstack import CRTPPort

if TYPE_CHECKING:
    from scaffold_agents.sim.firmware.crazyflie import Crazyflie

TRAJECTORY_MEMORY_SIZE = 4096
TRAJECTORY_MEMORY_ID = 0
MAX_DATA_LENGTH = 24  # per read or write packet, as cflib splits them
MEM_VERSION = 1


def handle(fw: Crazyflie, channel: int, data: bytes, t: float) -> list[bytes] | None:
    if channel == CHAN_INFO:
        return _info(fw, data)
    if channel == CHAN_READ:  # [id, address u32, length]
        return _read(fw, data)
    if channel == CHAN_WRITE:  # [id, address u32, data]
        return _write(fw, data)
    return None


def _info(fw: Crazyflie, data: bytes) -> list[bytes] | None:
    if data == bytes((CMD_INFO_NBR,)):
        return fw.reply(CRTPPort.MEM, CHAN_INFO, bytes((CMD_INFO_NBR, 1)))
    if len(data) == 2 and data[0] == CMD_INFO_DETAILS:
        if data[1] != TRAJECTORY_MEMORY_ID:
            return fw.refuse(CRTPPort.MEM, CHAN_INFO, data)
        info = struct.pack("<BBBI", CMD_INFO_DETAILS, TRAJECTORY_MEMORY_ID, MemoryElement.TYPE_TRAJ,
                           TRAJECTORY_MEMORY_SIZE) + bytes(8)
        return fw.reply(CRTPPort.MEM, CHAN_INFO, info)
    if data == bytes((CMD_INFO_VER,)):
        return fw.reply(CRTPPort.MEM, CHAN_INFO, bytes((CMD_INFO_VER, MEM_VERSION)))
    return None


def _read(fw: Crazyflie, data: bytes) -> list[bytes] | None:
    if len(data) != 6:
        return None
    mem_id, address, length = struct.unpack("<BIB", data)
    head = data[:5]
    if mem_id != TRAJECTORY_MEMORY_ID or length > MAX_DATA_LENGTH or address + length > TRAJECTORY_MEMORY_SIZE:
        return fw.refuse(CRTPPort.MEM, CHAN_READ, head + bytes((errno.EIO,)))
    chunk = bytes(fw.trajectory_memory[address : address + length])
    return fw.reply(CRTPPort.MEM, CHAN_READ, head + b"\x00" + chunk)


def _write(fw: Crazyflie, data: bytes) -> list[bytes] | None:
    if len(data) < 5 or len(data) > 5 + MAX_DATA_LENGTH:
        return None
    mem_id, address = struct.unpack_from("<BI", data)
    chunk = data[5:]
    head = data[:5]
    if mem_id != TRAJECTORY_MEMORY_ID or address + len(chunk) > TRAJECTORY_MEMORY_SIZE:
        return fw.refuse(CRTPPort.MEM, CHAN_WRITE, head + bytes((errno.EIO,)))
    fw.trajectory_memory[address : address + len(chunk)] = chunk
    return fw.reply(CRTPPort.MEM, CHAN_WRITE, head + b"\x00")
