"""LOCALIZATION 0x6: external position and pose (mocap) into the estimator; the legacy emergency
stop and its keepalive."""

from __future__ import annotations

import struct
from typing import TYPE_CHECKING

import numpy as np
from cflib.crazyflie.localization import Localization

from scaffold_agents.sim.firmware.commander import finite

if TYPE_CHECKING:
    from scaffold_agents.sim.firmware.crazyflie import Crazyflie

_POSITION = struct.Struct("<fff")
_EXT_POSE = struct.Struct("<Bfffffff")  # [type, x, y, z, qx, qy, qz, qw]


def handle(fw: Crazyflie, channel: int, data: bytes, t: float) -> list[bytes] | None:
    if channel == Localization.POSITION_CH:
        if len(data) != _POSITION.size:
            return None
        position = _POSITION.unpack(data)
        if not finite(*position):
            return None
        _external_position(fw, np.array(position))
        return []
    if channel == Localization.GENERIC_CH and data:
        return _generic(fw, data, t)
    return None


def _generic(fw: Crazyflie, data: bytes, t: float) -> list[bytes] | None:
    kind = data[0]
    if kind == Localization.EXT_POSE and len(data) == _EXT_POSE.size:
        values = _EXT_POSE.unpack(data)
        if not finite(*values[1:]):
            return None
        fw.ext_quaternion = np.array(values[4:8])
        _external_position(fw, np.array(values[1:4]))
        return []
    if kind == Localization.EMERGENCY_STOP and len(data) == 1:
        fw.supervisor.request_emergency_stop()
        return []
    if kind == Localization.EMERGENCY_STOP_WATCHDOG and len(data) == 1:
        fw.supervisor.keepalive(t)
        return []
    return None


def _external_position(fw: Crazyflie, position: np.ndarray) -> None:
    fw.ext_position = position
    fw.ext_pose_count += 1
    fw.drones.estimator.update_position(fw.index, position, fw.param("locSrv.extPosStdDev"))
