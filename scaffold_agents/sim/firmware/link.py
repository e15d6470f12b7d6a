"""LINKCTRL 0xF: echo, source magic, sink; and the null packets that carry power-management commands.

A null packet (header 0xFF: port 15, channel 3) is what cflib's ``scan_interface()`` probes with
and what its ``PowerSwitch`` sends as ``[0xFE, command, ...]`` to the power-management MCU.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from cflib.crazyflie.link_statistics import ECHO_CHANNEL
from cflib.crazyflie.platformservice import LINKSERVICE_SOURCE
from cflib.crtp.crtpstack import CRTPPort
from cflib.utils.power_switch import PowerSwitch

from scaffold_agents.sim import crtp

if TYPE_CHECKING:
    from scaffold_agents.sim.firmware.crazyflie import Crazyflie

LINK_MAGIC = b"Bitcraze Crazyflie".ljust(30, b"\0")
SINK_CHANNEL = 2  # the firmware drops what arrives here (cflib has no name for it)
NULL_CHANNEL = 3  # with port 15: the null packet
BOOTLOADER_PREFIX = 0xFE


def handle(fw: Crazyflie, channel: int, data: bytes, t: float) -> list[bytes] | None:
    if channel == ECHO_CHANNEL:
        return fw.reply(CRTPPort.LINKCTRL, ECHO_CHANNEL, data)
    if channel == LINKSERVICE_SOURCE:
        return fw.reply(CRTPPort.LINKCTRL, LINKSERVICE_SOURCE, LINK_MAGIC)
    if channel == SINK_CHANNEL:
        return []
    return None


def handle_null(fw: Crazyflie, data: bytes, t: float) -> tuple[list[bytes], bool]:
    """Replies to a null packet, and whether it was well formed (answered even while powered off)."""
    if len(data) >= 2 and data[0] == BOOTLOADER_PREFIX:
        command = data[1]
        if command in (PowerSwitch.BOOTLOADER_CMD_ALLOFF, PowerSwitch.BOOTLOADER_CMD_SYSOFF):
            fw.power_off()
        elif command == PowerSwitch.BOOTLOADER_CMD_SYSON:
            if not fw.powered:
                fw.reboot(t)
        elif command == PowerSwitch.BOOTLOADER_CMD_RESET and len(data) >= 3:
            if data[2] == 1:
                fw.reboot(t)
            else:
                fw.power_off()  # the bootloader answers no CRTP service
        elif command != PowerSwitch.BOOTLOADER_CMD_RESET_INIT:
            return [bytes((crtp.NULL_HEADER,))], False
        return [bytes((crtp.NULL_HEADER, BOOTLOADER_PREFIX, command))], True
    return [bytes((crtp.NULL_HEADER,))], len(data) == 0
