"""SETPOINT_HL 0x8: the high-level commander (firmware ``crtp_commander_high_level.c``).

Set group mask, takeoff, land (also "with velocity"), stop, go_to (smooth or linear), define and
start uploaded Poly4D trajectories. Every command is answered [its first three bytes, errno]; the
planner (``sim/hl_planner.py``) flies the plans, and :func:`setpoint` turns its state into the
high-level setpoint of each control tick.
"""

from __future__ import annotations

import errno
import struct
from typing import TYPE_CHECKING, Callable

import numpy as np
from cflib.crazyflie.high_level_commander import HighLevelCommander as HL
from cflib.crtp.crtpstack import CRTPPort

from scaffold_agents.sim.firmware.commander import finite
from scaffold_agents.sim.hl_planner import PlannerState, Trajectory, parse_poly4d
from scaffold_agents.sim.setpoint import NULL_SETPOINT, Mode, Setpoint

if TYPE_CHECKING:
    from scaffold_agents.sim.firmware.crazyflie import Crazyflie

HL_CHANNEL = 0
NUM_TRAJECTORY_DEFINITIONS = 10
# The firmware's commands cflib 0.1.34 does not name (it sends the "_2" versions instead).
COMMAND_TAKEOFF = 1
COMMAND_LAND = 2
COMMAND_TAKEOFF_WITH_VELOCITY = 9
COMMAND_LAND_WITH_VELOCITY = 10

_FORMATS: dict[int, struct.Struct] = {
    HL.COMMAND_SET_GROUP_MASK: struct.Struct("<BB"),
    COMMAND_TAKEOFF: struct.Struct("<BBff"),
    COMMAND_LAND: struct.Struct("<BBff"),
    HL.COMMAND_STOP: struct.Struct("<BB"),
    HL.COMMAND_GO_TO: struct.Struct("<BBBfffff"),
    HL.COMMAND_START_TRAJECTORY: struct.Struct("<BBBBBf"),
    HL.COMMAND_DEFINE_TRAJECTORY: struct.Struct("<BBBBIB"),
    HL.COMMAND_TAKEOFF_2: struct.Struct("<BBff?f"),
    HL.COMMAND_LAND_2: struct.Struct("<BBff?f"),
    COMMAND_TAKEOFF_WITH_VELOCITY: struct.Struct("<BBf?f?f"),
    COMMAND_LAND_WITH_VELOCITY: struct.Struct("<BBf?f?f"),
    HL.COMMAND_SPIRAL: struct.Struct("<BBBBfffff"),
    HL.COMMAND_GO_TO_2: struct.Struct("<BBBBfffff"),
    HL.COMMAND_START_TRAJECTORY_2: struct.Struct("<BBBBBBf"),
}

Command = Callable[["Crazyflie", tuple, float], int]


def handle(fw: Crazyflie, channel: int, data: bytes, t: float) -> list[bytes] | None:
    if channel != HL_CHANNEL or not data:
        return None
    head = (data[:3] + b"\0\0")[:3]
    layout = _FORMATS.get(data[0])
    if layout is None:
        return fw.refuse(CRTPPort.SETPOINT_HL, HL_CHANNEL, head + bytes((errno.ENOEXEC,)))
    if len(data) != layout.size:
        return None
    values = layout.unpack(data)
    if not finite(*(v for v in values if isinstance(v, float))):
        return fw.refuse(CRTPPort.SETPOINT_HL, HL_CHANNEL, head + bytes((errno.EINVAL,)))
    err = command(fw, values, t)
    return (fw.refuse if err else fw.reply)(CRTPPort.SETPOINT_HL, HL_CHANNEL, head + bytes((err,)))


def command(fw: Crazyflie, v: tuple, t: float) -> int:
    """Carry out the unpacked command ``v`` = (command, group or id, ...); its errno (0: done).

    As the firmware: the group mask and trajectory definitions apply to every drone; the other
    commands only to the drones in their group, and all but stop only if the drone can fly.
    """
    ungrouped = _UNGROUPED.get(v[0])
    if ungrouped is not None:
        return ungrouped(fw, v, t)
    if not in_group(fw, v[1]):
        return 0
    if v[0] == HL.COMMAND_STOP:
        fw.planner.stop()
        return 0
    if not fw.supervisor.can_fly:
        return errno.EBUSY
    flight = _FLIGHT.get(v[0])
    return errno.ENOEXEC if flight is None else flight(fw, v, t)  # spiral and anything newer: ENOEXEC


def in_group(fw: Crazyflie, group: int) -> bool:
    return group == HL.ALL_GROUPS or (group & fw.hl_group_mask) != 0


def _set_group_mask(fw: Crazyflie, v: tuple, t: float) -> int:
    fw.hl_group_mask = v[1]
    return 0


def _define_trajectory(fw: Crazyflie, v: tuple, t: float) -> int:
    trajectory_id, location, kind, offset, n_pieces = v[1:]
    if trajectory_id >= NUM_TRAJECTORY_DEFINITIONS:
        return errno.ENOEXEC
    fw.trajectory_definitions[trajectory_id] = (location, kind, offset, n_pieces)
    return 0


# ------------------------------------------------------------ takeoff and land
def _takeoff_or_land(fw: Crazyflie, v: tuple, t: float) -> int:
    """Takeoff and land, in their three layouts: (height, duration), (height, yaw, use current
    yaw, duration) and (height, relative, yaw, use current yaw, velocity)."""
    kind = v[0]
    if kind in (COMMAND_TAKEOFF, COMMAND_LAND):
        height, duration = v[2], v[3]
        yaw = fw.hl_yaw
    elif kind in (HL.COMMAND_TAKEOFF_2, HL.COMMAND_LAND_2):
        height, yaw, use_current_yaw, duration = v[2:]
        if use_current_yaw:
            yaw = fw.hl_yaw
    else:
        height, duration, yaw = _with_velocity(fw, v)
    if duration <= 0:
        return errno.EINVAL
    if kind in (COMMAND_TAKEOFF, HL.COMMAND_TAKEOFF_2, COMMAND_TAKEOFF_WITH_VELOCITY):
        ok = fw.planner.takeoff(t, fw.hl_pos, fw.hl_yaw, height, yaw, duration)
    else:
        ok = fw.planner.land(t, fw.hl_pos, fw.hl_yaw, height, yaw, duration)
    return 0 if ok else 1


def _with_velocity(fw: Crazyflie, v: tuple) -> tuple[float, float, float]:
    """(height, duration, yaw) of a takeoff or land "with velocity": the duration from the speed."""
    takeoff = v[0] == COMMAND_TAKEOFF_WITH_VELOCITY
    height, relative, yaw, use_current_yaw, velocity = v[2:]
    if use_current_yaw:
        yaw = fw.hl_yaw
    if relative:
        height = fw.hl_pos[2] + height if takeoff else fw.hl_pos[2] - height
    default = fw.param("hlCommander.vtoff" if takeoff else "hlCommander.vland")
    speed = velocity if velocity > 0 else default
    return height, abs(height - fw.hl_pos[2]) / max(speed, 1e-3), yaw


# ------------------------------------------------------------------- go to
def _go_to(fw: Crazyflie, v: tuple, t: float) -> int:
    if v[0] == HL.COMMAND_GO_TO:
        relative, x, y, z, yaw, duration = v[2:]
        is_linear = False
    else:
        relative, is_linear, x, y, z, yaw, duration = v[2:]
    if duration <= 0:
        return errno.EINVAL
    pos, vel, acc, current_yaw = _reference(fw, t)
    target = np.array([x, y, z], dtype=float)
    goal_yaw = yaw
    if relative:
        target = target + pos
        goal_yaw = yaw + current_yaw
    fw.planner.go_to(t, pos, current_yaw, vel, acc, target, goal_yaw, duration, bool(is_linear))
    return 0


def _reference(fw: Crazyflie, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Where a new plan starts: the plan being flown at t, else the last high-level state."""
    planner = fw.planner
    if planner.state not in (PlannerState.IDLE, PlannerState.DISABLED):
        goal = planner.current_goal(t)
        if goal is not None:
            return goal[0][:3], goal[1][:3], goal[2][:3], float(goal[0][3])
    return fw.hl_pos, fw.hl_vel, np.zeros(3), fw.hl_yaw


# -------------------------------------------------------------- trajectories
def _start_trajectory(fw: Crazyflie, v: tuple, t: float) -> int:
    if v[0] == HL.COMMAND_START_TRAJECTORY:
        relative, reverse, trajectory_id, timescale = v[2:]
    else:
        relative, _relative_yaw, reverse, trajectory_id, timescale = v[2:]
    definition = fw.trajectory_definitions.get(trajectory_id)
    if definition is None or timescale <= 0:
        return errno.EINVAL
    location, kind, offset, n_pieces = definition
    if location != HL.TRAJECTORY_LOCATION_MEM or kind != HL.TRAJECTORY_TYPE_POLY4D:  # only uncompressed, in memory
        return errno.ENOEXEC
    pieces = parse_poly4d(fw.trajectory_memory, offset, n_pieces)
    if pieces is None:
        return errno.EINVAL
    trajectory = Trajectory(pieces, t_begin=t, timescale=timescale, reversed=bool(reverse))
    if relative:
        start, _, _ = Trajectory(pieces, t_begin=0.0, reversed=bool(reverse)).evaluate(0.0)
        shift = np.zeros(4)
        shift[:3] = fw.hl_pos - start[:3]
        trajectory.shift = shift
    fw.planner.start_trajectory(trajectory)
    return 0


_UNGROUPED: dict[int, Command] = {
    HL.COMMAND_SET_GROUP_MASK: _set_group_mask,
    HL.COMMAND_DEFINE_TRAJECTORY: _define_trajectory,
}
_FLIGHT: dict[int, Command] = {
    COMMAND_TAKEOFF: _takeoff_or_land,
    COMMAND_LAND: _takeoff_or_land,
    HL.COMMAND_TAKEOFF_2: _takeoff_or_land,
    HL.COMMAND_LAND_2: _takeoff_or_land,
    COMMAND_TAKEOFF_WITH_VELOCITY: _takeoff_or_land,
    COMMAND_LAND_WITH_VELOCITY: _takeoff_or_land,
    HL.COMMAND_GO_TO: _go_to,
    HL.COMMAND_GO_TO_2: _go_to,
    HL.COMMAND_START_TRAJECTORY: _start_trajectory,
    HL.COMMAND_START_TRAJECTORY_2: _start_trajectory,
}


# ------------------------------------------------------------ the control tick
def setpoint(fw: Crazyflie, t: float) -> Setpoint | None:
    """The high-level commander's setpoint at t (None: it has none); tracks its state in ``fw.hl_*``."""
    planner = fw.planner
    goal = planner.current_goal(t)
    if planner.state in (PlannerState.IDLE, PlannerState.DISABLED):
        est = fw.drones.estimator
        fw.hl_pos, fw.hl_vel = est.position[fw.index].copy(), est.velocity[fw.index].copy()
        fw.hl_yaw = 0.0
        return NULL_SETPOINT if planner.state == PlannerState.IDLE else None
    if goal is None:
        planner.disable()
        return None
    pos, vel, acc = goal
    fw.hl_pos, fw.hl_vel, fw.hl_yaw = pos[:3].copy(), vel[:3].copy(), float(pos[3])
    return Setpoint(
        mode_xy=Mode.ABS,
        mode_z=Mode.ABS,
        mode_attitude=Mode.DISABLE,
        position=(float(pos[0]), float(pos[1]), float(pos[2])),
        velocity=(float(vel[0]), float(vel[1]), float(vel[2])),
        acceleration=(float(acc[0]), float(acc[1]), float(acc[2])),
        yaw=float(pos[3]),
    )
