"""PLATFORM 0xD: protocol version, firmware version, device type; legacy arming and crash recovery."""

from __future__ import annotations

import struct
from typing import TYPE_CHECKING

from cflib.crazyflie.platformservice import (
    APP_CHANNEL,
    PLATFORM_COMMAND,
    PLATFORM_REQUEST_ARMING,
    PLATFORM_REQUEST_CRASH_RECOVERY,
    PLATFORM_REQUEST_USER_NOTIFICATION,
    PLATFORM_SET_CONT_WAVE,
    VERSION_COMMAND,
    VERSION_GET_FIRMWARE,
    VERSION_GET_PROTOCOL,
)
from cflib.crtp.crtpstack import CRTPPort

if TYPE_CHECKING:
    from scaffold_agents.sim.firmware.crazyflie import Crazyflie

PROTOCOL_VERSION = 12
FIRMWARE_TAG = b"2024.2+scaffold-sim"
DEVICE_TYPE = b"CF21"
VERSION_GET_DEVICE_TYPE = 2  # not named in cflib 0.1.34

_VERSIONS = {
    VERSION_GET_PROTOCOL: struct.pack("<Bi", VERSION_GET_PROTOCOL, PROTOCOL_VERSION),
    VERSION_GET_FIRMWARE: bytes((VERSION_GET_FIRMWARE,)) + FIRMWARE_TAG,
    VERSION_GET_DEVICE_TYPE: bytes((VERSION_GET_DEVICE_TYPE,)) + DEVICE_TYPE,
}


def handle(fw: Crazyflie, channel: int, data: bytes, t: float) -> list[bytes] | None:
    if channel == VERSION_COMMAND and len(data) == 1:
        answer = _VERSIONS.get(data[0])
        return None if answer is None else fw.reply(CRTPPort.PLATFORM, VERSION_COMMAND, answer)
    if channel == PLATFORM_COMMAND and data:
        return _platform_command(fw, data)
    if channel == APP_CHANNEL:  # nothing listens
        return []
    return None


def _platform_command(fw: Crazyflie, data: bytes) -> list[bytes] | None:
    command = data[0]
    if command == PLATFORM_SET_CONT_WAVE and len(data) == 2:  # continuous wave: not a radio here
        pass
    elif command == PLATFORM_REQUEST_ARMING and len(data) == 2:  # legacy arming (protocol < 12)
        fw.supervisor.request_arming(bool(data[1]))
    elif command == PLATFORM_REQUEST_CRASH_RECOVERY and len(data) == 1:  # legacy crash recovery
        fw.supervisor.request_crash_recovery()
    elif not (command == PLATFORM_REQUEST_USER_NOTIFICATION and len(data) == 2):
        return None
    return fw.reply(CRTPPort.PLATFORM, PLATFORM_COMMAND, data)
