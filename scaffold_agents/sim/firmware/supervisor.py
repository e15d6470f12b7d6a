"""SUPERVISOR 0x9: the state bitfield and its single-bit queries, arm, crash recovery, emergency
stop (latching) and the e-stop keepalive; and what the supervisor says on the console.

The state machine itself is ``sim/supervisor.py``; the bits above it (high-level commander active,
trajectory finished, high-level commander disabled) are the planner's.
"""

from __future__ import annotations

import struct
from typing import TYPE_CHECKING

from cflib.crazyflie.supervisor import (
    BIT_HL_CONTROL_ACTIVE,
    BIT_HL_CONTROL_DISABLED,
    BIT_HL_TRAJ_FINISHED,
    CMD_ARM_SYSTEM,
    CMD_EMERGENCY_STOP,
    CMD_EMERGENCY_STOP_WATCHDOG,
    CMD_GET_STATE_BITFIELD,
    CMD_RECOVER_SYSTEM,
    SUPERVISOR_CH_COMMAND,
    SUPERVISOR_CH_INFO,
)
from cflib.crtp.crtpstack import CRTPPort

from scaffold_agents.sim.hl_planner import PlannerState
from scaffold_agents.sim.supervisor import State

if TYPE_CHECKING:
    from scaffold_agents.sim.firmware.crazyflie import Crazyflie

RESPONSE = 0x80  # the high bit of an answer's command byte
# Channel 0 queries 1..11 ask for one bit each: query q answers bit q - 1 of the bitfield.
FIRST_BIT_QUERY, LAST_BIT_QUERY = 0x01, 0x0B

_ANNOUNCEMENTS = {
    State.WARNING_LEVEL_OUT: "SUP: setpoint watchdog, level out\n",
    State.EXCEPT_FREE_FALL: "SUP: exception, free fall\n",
    State.LOCKED: "SUP: Locked, reboot required\n",
}


def info(fw: Crazyflie, t: float) -> int:
    """The supervisor's state bitfield at t, with the high-level commander's bits."""
    bits = fw.supervisor.info_bitfield()
    planner = fw.planner
    if planner.state in (PlannerState.FLYING, PlannerState.LANDING):
        bits |= 1 << BIT_HL_CONTROL_ACTIVE
    if planner.trajectory is not None and planner.is_finished(t):
        bits |= 1 << BIT_HL_TRAJ_FINISHED
    if planner.state == PlannerState.DISABLED:
        bits |= 1 << BIT_HL_CONTROL_DISABLED
    return bits


def announcement(state: State) -> str | None:
    """The console line the firmware prints on entering ``state``, if any."""
    return _ANNOUNCEMENTS.get(state)


def handle(fw: Crazyflie, channel: int, data: bytes, t: float) -> list[bytes] | None:
    if not data:
        return None
    if channel == SUPERVISOR_CH_INFO:
        return _query(fw, data)
    if channel == SUPERVISOR_CH_COMMAND:
        return _command(fw, data, t)
    return None


def _query(fw: Crazyflie, data: bytes) -> list[bytes] | None:
    if len(data) != 1:
        return None
    query = data[0]
    bits = fw.supervisor_info()
    if query == CMD_GET_STATE_BITFIELD:
        return fw.reply(CRTPPort.SUPERVISOR, SUPERVISOR_CH_INFO, struct.pack("<BH", RESPONSE | query, bits))
    if FIRST_BIT_QUERY <= query <= LAST_BIT_QUERY:
        bit = (bits >> (query - FIRST_BIT_QUERY)) & 1
        return fw.reply(CRTPPort.SUPERVISOR, SUPERVISOR_CH_INFO, bytes((RESPONSE | query, bit)))
    return None


def _command(fw: Crazyflie, data: bytes, t: float) -> list[bytes] | None:
    command = data[0]
    supervisor = fw.supervisor
    if command == CMD_ARM_SYSTEM and len(data) == 2:
        ok = supervisor.request_arming(bool(data[1]))
        answer = bytes((RESPONSE | command, int(ok), int(supervisor.armed)))
        return fw.reply(CRTPPort.SUPERVISOR, SUPERVISOR_CH_COMMAND, answer)
    if command == CMD_RECOVER_SYSTEM and len(data) == 1:
        ok = supervisor.request_crash_recovery()
        answer = bytes((RESPONSE | command, int(ok), int(not supervisor.crashed)))
        return fw.reply(CRTPPort.SUPERVISOR, SUPERVISOR_CH_COMMAND, answer)
    if command == CMD_EMERGENCY_STOP and len(data) == 1:
        supervisor.request_emergency_stop()
        return []
    if command == CMD_EMERGENCY_STOP_WATCHDOG and len(data) == 1:
        supervisor.keepalive(t)
        return []
    return None
