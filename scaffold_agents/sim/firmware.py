"""One emulated Crazyflie's firmware: the CRTP services and the onboard logic.

A :class:`Crazyflie` answers CRTP packets the way firmware 2024+ does for
cflib 0.1.34 (protocol version 12; docs/sim.md, from Bitcraze's CRTP docs) and
runs, at 100 Hz, the parts of the stabilizer loop that are not vectorized:
the high-level commander, the commander's priorities and watchdog, the
supervisor (25 Hz) and the battery. Its numeric state lives in the shared
:class:`~scaffold_agents.sim.drones.Drones` arrays, row ``index``.

Services (port: what is emulated)

* LINKCTRL 0xF: source magic, echo, sink; null packets; the power-management
  commands cflib's ``PowerSwitch`` sends (power off, power on, reboot).
* PLATFORM 0xD: protocol version 12, firmware version, device type; legacy
  arming.
* LOG 0x5: TOC (V2; info and item requests counted), blocks (create/append/start/stop/delete/reset),
  periodic data. Values are converted to the requested fetch type.
* PARAM 0x2: TOC (V2), read, write (echoed with the value in effect),
  set-by-name, value-updated pushes, default values.
* MEM 0x4: one trajectory memory (4096 bytes), read and write.
* COMMANDER 0x3 (RPYT, with the thrust lock) and COMMANDER_GENERIC 0x7
  (stop, velocity, z-distance, hover, full state, position, manual;
  notify-setpoint-stop).
* SETPOINT_HL 0x8: set group mask, takeoff, land (also "with velocity"),
  stop, go_to (smooth or linear), define/start uploaded Poly4D trajectories.
* LOCALIZATION 0x6: extpos and extpose into the estimator; legacy
  emergency stop and keepalive.
* SUPERVISOR 0x9: state bitfield and single-bit queries, arm, crash
  recovery, emergency stop (latching), e-stop keepalive.

Every handler checks the payload's exact length and that its numbers are
finite before it changes anything; a malformed packet is dropped (counted),
never half-applied. Nothing here reads a clock: times are arguments.
"""

from __future__ import annotations

import errno
import math
import struct
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from scaffold_agents.sim import controller as C
from scaffold_agents.sim import crtp
from scaffold_agents.sim.battery import Battery
from scaffold_agents.sim.crtp import Port
from scaffold_agents.sim.drones import Drones
from scaffold_agents.sim.hl_planner import Planner, PlannerState, Trajectory, parse_poly4d
from scaffold_agents.sim.physics import GRAVITY, quaternions, specific_force_body
from scaffold_agents.sim.setpoint import NULL_SETPOINT, Mode, Setpoint
from scaffold_agents.sim.supervisor import State as SupervisorState
from scaffold_agents.sim.supervisor import Supervisor
from scaffold_agents.sim.toc import LOG_FORMATS, PARAM_FORMATS, LogVariable, Parameter, Toc, coerce

PROTOCOL_VERSION = 12
FIRMWARE_TAG = b"2024.2+scaffold-sim"
DEVICE_TYPE = b"CF21"
LINK_MAGIC = b"Bitcraze Crazyflie".ljust(30, b"\0")
CONTROL_RATE_HZ = 100.0
SUPERVISOR_DIVIDER = 4  # 100 Hz / 4 = 25 Hz

LOG_MAX_BLOCKS = 16
LOG_MAX_OPS = 128
LOG_MAX_PAYLOAD = 26

TRAJECTORY_MEMORY_SIZE = 4096
MEM_TYPE_TRAJ = 0x12
NUM_TRAJECTORY_DEFINITIONS = 10

RPYT_MIN_THRUST = 1000
RPYT_MAX_THRUST = 60000

PRIORITY_DISABLE = 0
PRIORITY_HIGHLEVEL = 1
PRIORITY_CRTP = 2

# Commander generic setpoint types.
TYPE_STOP = 0
TYPE_VELOCITY_WORLD_LEGACY = 1
TYPE_ZDISTANCE_LEGACY = 2
TYPE_HOVER_LEGACY = 5
TYPE_FULL_STATE = 6
TYPE_POSITION = 7
TYPE_VELOCITY_WORLD = 8
TYPE_ZDISTANCE = 9
TYPE_HOVER = 10
TYPE_MANUAL = 11

# Bootloader commands carried by null packets [0xFE, cmd, ...].
BOOTLOADER_ALLOFF = 0x01
BOOTLOADER_SYSOFF = 0x02
BOOTLOADER_SYSON = 0x03
BOOTLOADER_RESET_INIT = 0xFF
BOOTLOADER_RESET = 0xF0

_F5 = struct.Struct("<Bffff")


def _finite(*values: float) -> bool:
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
        if age > 0.5:
            self.priority = PRIORITY_DISABLE
        return age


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


class Crazyflie:
    """The firmware of drone ``index`` of ``drones``."""

    def __init__(self, index: int, drones: Drones, battery: Battery, t: float, console: bool = True) -> None:
        """Boot drone ``index`` at time t; its control ticks fall on t + k / CONTROL_RATE_HZ."""
        self.index = index
        self.tick_origin = t
        self.drones = drones
        self.battery = battery
        self.console_enabled = console
        self.malformed = 0  # packets dropped: wrong length, non-finite numbers, unknown port
        self.refused = 0  # requests answered with an error (unknown id, command, state)
        self._refused = False
        self.boots = 0
        # TOC requests (log and param), over every boot: a client with a valid TOC cache
        # asks for the info (CRC) only; one without downloads every item again.
        self.toc_info_requests = 0
        self.toc_item_requests = 0
        self.outbox: deque[bytes] = deque(maxlen=256)  # log data and console text for the link peer
        self.streaming = False  # set by the server: is someone listening?
        self._boot(t)

    # ------------------------------------------------------------------ boot
    def _boot(self, t: float) -> None:
        """Power-on state; the truth (where the drone is) and the battery carry over."""
        i = self.index
        self.boots += 1
        self.boot_time = t
        self.powered = True
        self.commander = Commander(t)
        self.supervisor = Supervisor(auto_arming=True)
        # A real Crazyflie passes its pre-flight checks while it boots, before its radio
        # answers; do those first supervisor steps now so a client never sees them.
        for _ in range(3):
            self.supervisor.update(t, 0.0, False)
        self.planner = Planner()
        self.hl_pos = self.drones.truth.position[i].copy()
        self.hl_vel = np.zeros(3)
        self.hl_yaw = 0.0
        self.hl_group_mask = 0
        self.trajectory_memory = bytearray(TRAJECTORY_MEMORY_SIZE)
        self.trajectory_definitions: dict[int, tuple[int, int, int, int]] = {}
        self.thrust_locked = True
        self.log_blocks: dict[int, LogBlock] = {}
        self.ext_position = np.full(3, np.nan)
        self.ext_quaternion = np.array([0.0, 0.0, 0.0, 1.0])
        self.ext_pose_count = 0
        self._ticks = 0
        self.log_toc: Toc[LogVariable] = Toc(self._log_variables())
        self.param_toc: Toc[Parameter] = Toc(self._parameters())
        self.param_values: dict[int, float] = {p.ident: p.default for p in self.param_toc.items}
        self._apply_all_params()
        self.drones.estimator.reset(i, self._initial_position())
        self.drones.controller.reset(i)
        self.drones.setpoints.write(i, NULL_SETPOINT)

    def _initial_position(self) -> np.ndarray:
        return np.array([self.param("kalman.initialX"), self.param("kalman.initialY"), self.param("kalman.initialZ")])

    def power_off(self) -> None:
        self.powered = False
        self.log_blocks.clear()
        self.drones.setpoints.write(self.index, NULL_SETPOINT)

    def reboot(self, t: float) -> None:
        self._boot(t)

    # ------------------------------------------------------------- TOC content
    def _log_variables(self) -> list[LogVariable]:
        i = self.index
        d = self.drones
        truth, est, sp, ctrl = d.truth, d.estimator, d.setpoints, d.controller
        g = GRAVITY
        F, U8, U16, I8 = 7, 1, 2, 4
        rows: list[tuple[str, str, int, Callable[[], float]]] = [
            ("stateEstimate", "x", F, lambda: est.position[i, 0]),
            ("stateEstimate", "y", F, lambda: est.position[i, 1]),
            ("stateEstimate", "z", F, lambda: est.position[i, 2]),
            ("stateEstimate", "vx", F, lambda: est.velocity[i, 0]),
            ("stateEstimate", "vy", F, lambda: est.velocity[i, 1]),
            ("stateEstimate", "vz", F, lambda: est.velocity[i, 2]),
            ("stateEstimate", "ax", F, lambda: est.acceleration[i, 0] / g),
            ("stateEstimate", "ay", F, lambda: est.acceleration[i, 1] / g),
            ("stateEstimate", "az", F, lambda: est.acceleration[i, 2] / g),
            ("stateEstimate", "roll", F, lambda: math.degrees(truth.attitude[i, 0])),
            # The firmware logs pitch in its legacy convention (sign flipped).
            ("stateEstimate", "pitch", F, lambda: -math.degrees(truth.attitude[i, 1])),
            ("stateEstimate", "yaw", F, lambda: 0.0),
            ("stateEstimate", "qx", F, lambda: self._quaternion()[0]),
            ("stateEstimate", "qy", F, lambda: self._quaternion()[1]),
            ("stateEstimate", "qz", F, lambda: self._quaternion()[2]),
            ("stateEstimate", "qw", F, lambda: self._quaternion()[3]),
            ("stabilizer", "roll", F, lambda: math.degrees(truth.attitude[i, 0])),
            ("stabilizer", "pitch", F, lambda: -math.degrees(truth.attitude[i, 1])),
            ("stabilizer", "yaw", F, lambda: 0.0),
            ("stabilizer", "thrust", F, lambda: d.thrust_command[i]),
            ("pm", "vbat", F, lambda: self.battery.voltage),
            ("pm", "vbatMV", U16, lambda: 1000.0 * self.battery.voltage),
            ("pm", "state", I8, lambda: self.battery.state),
            ("pm", "batteryLevel", U8, lambda: self.battery.level_percent),
            ("supervisor", "info", U16, self.supervisor_info),
            ("radio", "rssi", U8, lambda: 35.0),
            ("radio", "isConnected", U8, lambda: 1.0),
            ("kalman", "varPX", F, lambda: est.p00[i, 0]),
            ("kalman", "varPY", F, lambda: est.p00[i, 1]),
            ("kalman", "varPZ", F, lambda: est.p00[i, 2]),
            ("kalman", "stateX", F, lambda: est.position[i, 0]),
            ("kalman", "stateY", F, lambda: est.position[i, 1]),
            ("kalman", "stateZ", F, lambda: est.position[i, 2]),
            ("kalman", "statePX", F, lambda: est.velocity[i, 0]),
            ("kalman", "statePY", F, lambda: est.velocity[i, 1]),
            ("kalman", "statePZ", F, lambda: est.velocity[i, 2]),
            ("gyro", "x", F, lambda: math.degrees(truth.attitude_rate[i, 0])),
            ("gyro", "y", F, lambda: math.degrees(truth.attitude_rate[i, 1])),
            ("gyro", "z", F, lambda: 0.0),
            ("acc", "x", F, lambda: self._specific_force()[0] / g),
            ("acc", "y", F, lambda: self._specific_force()[1] / g),
            ("acc", "z", F, lambda: self._specific_force()[2] / g),
            ("ctrltarget", "x", F, lambda: sp.position[i, 0]),
            ("ctrltarget", "y", F, lambda: sp.position[i, 1]),
            ("ctrltarget", "z", F, lambda: sp.position[i, 2]),
            ("ctrltarget", "vx", F, lambda: ctrl.velocity_reference[i, 0]),
            ("ctrltarget", "vy", F, lambda: ctrl.velocity_reference[i, 1]),
            ("ctrltarget", "vz", F, lambda: ctrl.velocity_reference[i, 2]),
            ("ctrltarget", "ax", F, lambda: sp.acceleration[i, 0]),
            ("ctrltarget", "ay", F, lambda: sp.acceleration[i, 1]),
            ("ctrltarget", "az", F, lambda: sp.acceleration[i, 2]),
            ("ctrltarget", "roll", F, lambda: math.degrees(d.attitude_command[i, 0])),
            ("ctrltarget", "pitch", F, lambda: -math.degrees(d.attitude_command[i, 1])),
            ("ctrltarget", "yaw", F, lambda: math.degrees(sp.yaw[i])),
            ("sys", "canfly", U8, lambda: float(self.supervisor.can_fly)),
            ("sys", "isFlying", U8, lambda: float(self.supervisor.is_flying)),
            ("sys", "isTumbled", U8, lambda: 0.0),
            ("range", "zrange", U16, lambda: 1000.0 * (truth.position[i, 2] - d.params.floor_z)),
            ("range", "front", U16, lambda: 8000.0),
            ("range", "back", U16, lambda: 8000.0),
            ("range", "left", U16, lambda: 8000.0),
            ("range", "right", U16, lambda: 8000.0),
            ("range", "up", U16, lambda: 8000.0),
            ("locSrv", "x", F, lambda: self.ext_position[0]),
            ("locSrv", "y", F, lambda: self.ext_position[1]),
            ("locSrv", "z", F, lambda: self.ext_position[2]),
            ("locSrv", "qx", F, lambda: self.ext_quaternion[0]),
            ("locSrv", "qy", F, lambda: self.ext_quaternion[1]),
            ("locSrv", "qz", F, lambda: self.ext_quaternion[2]),
            ("locSrv", "qw", F, lambda: self.ext_quaternion[3]),
            ("motor", "m1", U16, lambda: d.thrust_command[i]),
            ("motor", "m2", U16, lambda: d.thrust_command[i]),
            ("motor", "m3", U16, lambda: d.thrust_command[i]),
            ("motor", "m4", U16, lambda: d.thrust_command[i]),
        ]
        return [LogVariable(k, group, name, code, read) for k, (group, name, code, read) in enumerate(rows)]

    def _parameters(self) -> list[Parameter]:
        i = self.index
        d = self.drones
        ctrl = d.controller
        start = d.truth.position[i]
        U8, U16, U32, F, RO = 0x08, 0x09, 0x0A, 0x06, 0x40

        def gain(column: int) -> Callable[[float], None]:
            def apply(value: float) -> None:
                ctrl.gains[i, column] = value
            return apply

        def stop(value: float) -> None:
            self.supervisor.emergency_stop_parameter = bool(value)

        def reset_estimation(value: float) -> None:
            if value:
                self.drones.estimator.reset(i, self._initial_position())
                self.param_values[self.param_toc.by_name["kalman.resetEstimation"].ident] = 0

        def low_voltage(value: float) -> None:
            self.battery.low_voltage = value

        rows: list[tuple[str, str, int, float, Callable[[float], None] | None]] = [
            ("stabilizer", "estimator", U8, 0, None),
            ("stabilizer", "controller", U8, 0, None),
            ("stabilizer", "stop", U8, 0, stop),
            ("commander", "enHighLevel", U8, 1, None),
            ("flightmode", "stabModeRoll", U8, 1, None),
            ("flightmode", "stabModePitch", U8, 1, None),
            ("flightmode", "stabModeYaw", U8, 0, None),
            ("flightmode", "posSet", U8, 0, None),
            ("flightmode", "althold", U8, 0, None),
            ("flightmode", "poshold", U8, 0, None),
            ("flightmode", "yawMode", U8, 1, None),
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
            ("hlCommander", "groupmask", U8, 0, self._set_group_mask),
            ("supervisor", "tmblChckEn", U8, 1, None),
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
            ("ctrlMel", "kp_xy", F, 0.4, None),
            ("ctrlMel", "kd_xy", F, 0.2, None),
            ("ctrlMel", "ki_xy", F, 0.05, None),
            ("ctrlMel", "kp_z", F, 1.25, None),
            ("ctrlMel", "kd_z", F, 0.4, None),
            ("ctrlMel", "ki_z", F, 0.05, None),
            ("ctrlMel", "mass", F, float(d.params.mass_kg[i]), None),
            ("ctrlMel", "massThrust", F, float(d.params.pwm_per_newton[i]), None),
            ("pm", "lowVoltage", F, 3.2, low_voltage),
            ("pm", "criticalLowVoltage", F, 3.0, None),
            ("firmware", "revision0", U32 | RO, 0x5CAFF01D, None),
            ("firmware", "revision1", U16 | RO, 0, None),
            ("firmware", "modified", U8 | RO, 1, None),
            ("cpu", "flash", U16 | RO, 1024, None),
            ("system", "selftestPassed", U8 | RO, 1, None),
        ]
        return [Parameter(k, group, name, code, default, on_set)
                for k, (group, name, code, default, on_set) in enumerate(rows)]

    def _apply_all_params(self) -> None:
        for p in self.param_toc.items:
            if p.on_set is not None and p.name not in ("resetEstimation",):
                p.on_set(self.param_values[p.ident])

    def param(self, full_name: str) -> float:
        return self.param_values[self.param_toc.by_name[full_name].ident]

    def _set_param(self, p: Parameter, value: float) -> None:
        self.param_values[p.ident] = value
        if p.on_set is not None:
            p.on_set(value)

    def _set_group_mask(self, value: float) -> None:
        self.hl_group_mask = int(value) & 0xFF

    def _quaternion(self) -> np.ndarray:
        return quaternions(self.drones.truth.attitude[self.index : self.index + 1])[0]

    def _specific_force(self) -> np.ndarray:
        i = self.index
        t = self.drones.truth
        return specific_force_body(t.attitude[i : i + 1], t.acceleration[i : i + 1])[0]

    def supervisor_info(self) -> int:
        bits = self.supervisor.info_bitfield()
        state = self.planner.state
        if state in (PlannerState.FLYING, PlannerState.LANDING):
            bits |= 0x100
        if self.planner.trajectory is not None and self.planner.is_finished(self._now):
            bits |= 0x200
        if state == PlannerState.DISABLED:
            bits |= 0x400
        return bits

    # --------------------------------------------------------------- the loop
    _now = 0.0

    def tick(self, t: float) -> None:
        """The 100 Hz part of the stabilizer loop at time t."""
        self._now = t
        i = self.index
        d = self.drones
        self._ticks += 1
        dt = 1.0 / CONTROL_RATE_HZ
        self.battery.step(dt, float(d.thrust_command[i] / d.params.hover_pwm[i]))
        if not self.powered:
            d.setpoints.write(i, NULL_SETPOINT)
            return
        hl = self._high_level_setpoint(t)
        if hl is not None:
            self.commander.set(hl, PRIORITY_HIGHLEVEL, t)
        age = self.commander.age(t)
        if self._ticks % SUPERVISOR_DIVIDER == 0:
            before = self.supervisor.state
            after = self.supervisor.update(t, age, bool(d.thrust_command[i] > 0.0))
            if after != before:
                self._announce(after)
        self._write_effective_setpoint()
        self.sample_logs(t)

    def _write_effective_setpoint(self) -> None:
        setpoint = self.supervisor.override(self.commander.setpoint)
        if self.battery.empty or not self.powered:
            setpoint = NULL_SETPOINT
        self.drones.setpoints.write(self.index, setpoint)

    def _announce(self, state: SupervisorState) -> None:
        messages = {
            SupervisorState.WARNING_LEVEL_OUT: "SUP: setpoint watchdog, level out\n",
            SupervisorState.EXCEPT_FREE_FALL: "SUP: exception, free fall\n",
            SupervisorState.LOCKED: "SUP: Locked, reboot required\n",
        }
        text = messages.get(state)
        if text and self.console_enabled:
            data = text.encode("ascii")
            for k in range(0, len(data), crtp.MAX_PAYLOAD):
                self.outbox.append(crtp.encode(Port.CONSOLE, 0, data[k : k + crtp.MAX_PAYLOAD]))

    def _estimate(self) -> tuple[np.ndarray, np.ndarray]:
        est = self.drones.estimator
        return est.position[self.index].copy(), est.velocity[self.index].copy()

    def _high_level_setpoint(self, t: float) -> Setpoint | None:
        goal = self.planner.current_goal(t)
        if self.planner.state in (PlannerState.IDLE, PlannerState.DISABLED):
            self.hl_pos, self.hl_vel = self._estimate()
            self.hl_yaw = 0.0
            return NULL_SETPOINT if self.planner.state == PlannerState.IDLE else None
        if goal is None:
            self.planner.disable()
            return None
        pos, vel, acc = goal
        self.hl_pos, self.hl_vel, self.hl_yaw = pos[:3].copy(), vel[:3].copy(), float(pos[3])
        return Setpoint(
            mode_xy=Mode.ABS,
            mode_z=Mode.ABS,
            mode_attitude=Mode.DISABLE,
            position=(float(pos[0]), float(pos[1]), float(pos[2])),
            velocity=(float(vel[0]), float(vel[1]), float(vel[2])),
            acceleration=(float(acc[0]), float(acc[1]), float(acc[2])),
            yaw=float(pos[3]),
        )

    def _streaming_setpoint(self, setpoint: Setpoint, t: float) -> None:
        if self.commander.set(setpoint, PRIORITY_CRTP, t):
            self.planner.disable()
            self._write_effective_setpoint()

    # ------------------------------------------------------------- logging
    def sample_logs(self, t: float) -> None:
        """Pack the log blocks due at t into ``outbox`` (called on every control tick).

        Blocks run on the 10 ms control grid; the 24-bit timestamp is the due
        time in ms since boot. While nobody listens (``streaming`` is False),
        due blocks are skipped rather than packed.
        """
        if not self.log_blocks:
            return
        for block in self.log_blocks.values():
            if block.running and t + 1e-6 >= block.next_due:
                if self.streaming:
                    stamp = int(round((block.next_due - self.boot_time) * 1000.0))
                    self.outbox.append(bytes((crtp.header(Port.LOGGING, 2),)) + block.pack(stamp))
                block.next_due += block.period_s
                if block.next_due < t:
                    block.next_due = t + block.period_s

    # ------------------------------------------------------------ dispatch
    def handle(self, packet: crtp.Packet, t: float) -> tuple[list[bytes], bool]:
        """Replies (datagrams) to one packet, and whether the packet was well formed."""
        self._now = t
        port, channel, data = packet
        if port == Port.LINKCTRL and channel == 3:
            return self._handle_null(data, t)
        if not self.powered:
            return [], False
        handler = self._handlers.get(port)
        if handler is None:
            self.malformed += 1
            return [], False
        self._refused = False
        replies = handler(self, channel, data, t)
        if replies is None:
            self.malformed += 1
            return [], False
        if self._refused:
            self.refused += 1
            return replies, False
        return replies, True

    def _reply(self, port: int, channel: int, payload: bytes) -> list[bytes]:
        return [crtp.encode(port, channel, payload[: crtp.MAX_PAYLOAD])]

    def _refuse(self, port: int, channel: int, payload: bytes) -> list[bytes]:
        """An error answer: the request was understood but not carried out (it changes nothing)."""
        self._refused = True
        return self._reply(port, channel, payload)

    def _handle_null(self, data: bytes, t: float) -> tuple[list[bytes], bool]:
        if len(data) >= 2 and data[0] == 0xFE:
            command = data[1]
            if command in (BOOTLOADER_ALLOFF, BOOTLOADER_SYSOFF):
                self.power_off()
            elif command == BOOTLOADER_SYSON:
                if not self.powered:
                    self.reboot(t)
            elif command == BOOTLOADER_RESET and len(data) >= 3:
                if data[2] == 1:
                    self.reboot(t)
                else:
                    self.power_off()  # the bootloader answers no CRTP service
            elif command != BOOTLOADER_RESET_INIT:
                return [bytes((crtp.NULL_HEADER,))], False
            return [bytes((crtp.NULL_HEADER, 0xFE, command))], True
        return [bytes((crtp.NULL_HEADER,))], len(data) == 0

    # LINKCTRL
    def _linkctrl(self, channel: int, data: bytes, t: float) -> list[bytes] | None:
        if channel == 0:
            return self._reply(Port.LINKCTRL, 0, data)
        if channel == 1:
            return self._reply(Port.LINKCTRL, 1, LINK_MAGIC)
        if channel == 2:
            return []
        return None

    # PLATFORM
    def _platform(self, channel: int, data: bytes, t: float) -> list[bytes] | None:
        if channel == 1 and len(data) == 1:
            if data[0] == 0:
                return self._reply(Port.PLATFORM, 1, struct.pack("<Bi", 0, PROTOCOL_VERSION))
            if data[0] == 1:
                return self._reply(Port.PLATFORM, 1, b"\x01" + FIRMWARE_TAG)
            if data[0] == 2:
                return self._reply(Port.PLATFORM, 1, b"\x02" + DEVICE_TYPE)
            return None
        if channel == 0 and data:
            command = data[0]
            if command == 0 and len(data) == 2:  # continuous wave: not a radio here
                return self._reply(Port.PLATFORM, 0, data)
            if command == 1 and len(data) == 2:  # legacy arming (protocol < 12)
                self.supervisor.request_arming(bool(data[1]))
                return self._reply(Port.PLATFORM, 0, data)
            if command == 2 and len(data) == 1:  # legacy crash recovery
                self.supervisor.request_crash_recovery()
                return self._reply(Port.PLATFORM, 0, data)
            if command == 3 and len(data) == 2:  # user notification
                return self._reply(Port.PLATFORM, 0, data)
            return None
        if channel == 2:  # app channel: nothing listens
            return []
        return None

    # LOG
    def _log(self, channel: int, data: bytes, t: float) -> list[bytes] | None:
        if channel == 0:
            if data == b"\x03":
                self.toc_info_requests += 1
                info = struct.pack("<BHIBB", 3, len(self.log_toc), self.log_toc.crc, LOG_MAX_BLOCKS, LOG_MAX_OPS)
                return self._reply(Port.LOGGING, 0, info)
            if len(data) == 3 and data[0] == 2:
                self.toc_item_requests += 1
                item = self.log_toc.item_reply(data[1] | data[2] << 8)
                return None if item is None else self._reply(Port.LOGGING, 0, item)
            return None
        if channel == 1 and data:
            return self._log_control(data, t)
        return None

    # One branch per CRTP logging control command (create/append/start/stop/reset), as the firmware's log.c.
    def _log_control(self, data: bytes, t: float) -> list[bytes] | None:  # noqa: C901
        command = data[0]

        def answer(block_id: int, err: int) -> list[bytes]:
            if err:
                self._refused = True
            return self._reply(Port.LOGGING, 1, bytes((command, block_id & 0xFF, err)))

        if command == 5:
            if len(data) != 1:
                return None
            self.log_blocks.clear()
            return answer(0, 0)
        if len(data) < 2:
            return None
        block_id = data[1]
        if command in (6, 7):
            entries = data[2:]
            if len(entries) % 3 != 0:
                return None
            parsed: list[tuple[LogVariable, str]] = []
            for k in range(0, len(entries), 3):
                fetch = entries[k] & 0x0F
                ident = entries[k + 1] | entries[k + 2] << 8
                if fetch not in LOG_FORMATS or ident >= len(self.log_toc):
                    return answer(block_id, errno.ENOENT)
                parsed.append((self.log_toc.items[ident], LOG_FORMATS[fetch]))
            if command == 6:
                if block_id in self.log_blocks:
                    return answer(block_id, errno.EEXIST)
                if len(self.log_blocks) >= LOG_MAX_BLOCKS:
                    return answer(block_id, errno.ENOMEM)
                block = LogBlock(block_id)
            else:
                if block_id not in self.log_blocks:
                    return answer(block_id, errno.ENOENT)
                block = self.log_blocks[block_id]
            total_ops = sum(len(b.variables) for b in self.log_blocks.values()) + len(parsed)
            if total_ops > LOG_MAX_OPS:
                return answer(block_id, errno.ENOMEM)
            candidate = LogBlock(block_id, block.variables + parsed, block.period_s, block.running, block.next_due)
            if candidate.payload_size > LOG_MAX_PAYLOAD:
                return answer(block_id, errno.E2BIG)
            self.log_blocks[block_id] = candidate
            return answer(block_id, 0)
        if command in (3, 8):
            if command == 3 and len(data) == 3:
                period_s = data[2] * 0.010
            elif command == 8 and len(data) == 4:
                period_s = (data[2] | data[3] << 8) / 1000.0
            else:
                return None
            started = self.log_blocks.get(block_id)
            if started is None:
                return answer(block_id, errno.ENOENT)
            if period_s < 0.010:
                return answer(block_id, errno.EINVAL)
            started.period_s = period_s
            started.running = True
            # Start on the control loop's 10 ms grid: blocks are sampled on its ticks.
            ticks = math.ceil((t - self.tick_origin) * CONTROL_RATE_HZ - 1e-6)
            started.next_due = self.tick_origin + ticks / CONTROL_RATE_HZ + period_s
            return answer(block_id, 0)
        if command == 4:
            if len(data) != 2:
                return None
            stopped = self.log_blocks.get(block_id)
            if stopped is None:
                return answer(block_id, errno.ENOENT)
            stopped.running = False
            return answer(block_id, 0)
        if command == 2:
            if len(data) != 2:
                return None
            if self.log_blocks.pop(block_id, None) is None:
                return answer(block_id, errno.ENOENT)
            return answer(block_id, 0)
        if command in (0, 1):  # V1 block commands: firmware 2024 answers ENOEXEC
            return answer(block_id, errno.ENOEXEC)
        return None

    # PARAM
    def _param(self, channel: int, data: bytes, t: float) -> list[bytes] | None:
        toc = self.param_toc
        if channel == 0:
            if data == b"\x03":
                self.toc_info_requests += 1
                return self._reply(Port.PARAM, 0, struct.pack("<BHI", 3, len(toc), toc.crc))
            if len(data) == 3 and data[0] == 2:
                self.toc_item_requests += 1
                item = toc.item_reply(data[1] | data[2] << 8)
                return None if item is None else self._reply(Port.PARAM, 0, item)
            return None
        if channel == 1:
            if len(data) != 2:
                return None
            ident = data[0] | data[1] << 8
            if ident >= len(toc):
                return self._refuse(Port.PARAM, 1, data + bytes((errno.ENOENT,)))
            return self._reply(Port.PARAM, 1, data + b"\x00" + self._packed_value(toc.items[ident]))
        if channel == 2:
            if len(data) < 2:
                return None
            ident = data[0] | data[1] << 8
            if ident >= len(toc):
                return self._refuse(Port.PARAM, 2, data[:2] + bytes((errno.ENOENT,)))
            p = toc.items[ident]
            if len(data) != 2 + p.size:
                return None
            if p.read_only:
                return []  # the firmware does not answer writes to read-only parameters
            value = struct.unpack("<" + p.fmt, data[2:])[0]
            if isinstance(value, float) and not math.isfinite(value):
                # Refuse, but answer with the value in effect so cflib's cache stays true.
                return self._refuse(Port.PARAM, 2, data[:2] + self._packed_value(p))
            self._set_param(p, value)
            return self._reply(Port.PARAM, 2, data[:2] + self._packed_value(p))
        if channel == 3 and data:
            return self._param_misc(data)
        return None

    def _packed_value(self, p: Parameter) -> bytes:
        return struct.pack("<" + p.fmt, coerce(self.param_values[p.ident], p.fmt))

    def _param_misc(self, data: bytes) -> list[bytes] | None:
        command = data[0]
        toc = self.param_toc
        if command == 0:  # set by name: [0, group\0, name\0, type, value]
            first = data.find(b"\0", 1)
            second = data.find(b"\0", first + 1) if first >= 0 else -1
            if first < 0 or second < 0 or len(data) < second + 2:
                return None
            names = data[1 : second + 1]
            try:
                full = data[1:first].decode("ascii") + "." + data[first + 1 : second].decode("ascii")
            except UnicodeDecodeError:
                return None
            type_code = data[second + 1]
            raw = data[second + 2 :]
            p = toc.by_name.get(full)
            if p is None:
                err = errno.ENOENT
            elif p.read_only:
                err = errno.EACCES
            elif type_code != (p.type_code & 0x0F) or len(raw) != p.size:
                err = errno.EINVAL
            else:
                value = struct.unpack("<" + p.fmt, raw)[0]
                if isinstance(value, float) and not math.isfinite(value):
                    err = errno.EINVAL
                else:
                    self._set_param(p, value)
                    err = 0
            if err:
                return self._refuse(Port.PARAM, 3, b"\x00" + names + bytes((err,)))
            replies = self._reply(Port.PARAM, 3, b"\x00" + names + bytes((err,)))
            if err == 0 and p is not None:
                replies += self._reply(Port.PARAM, 3, struct.pack("<BH", 1, p.ident) + self._packed_value(p))
            return replies
        if command in (2, 3, 4, 5, 6, 7, 8):
            if len(data) != 3:
                return None
            ident = data[1] | data[2] << 8
            if ident >= len(toc):
                return self._refuse(Port.PARAM, 3, data + bytes((errno.ENOENT,)))
            p = toc.items[ident]
            if command == 8:
                return self._reply(Port.PARAM, 3, data + b"\x00" + struct.pack("<" + p.fmt, coerce(p.default, p.fmt)))
            if command == 6:
                return self._reply(Port.PARAM, 3, data + struct.pack("<" + p.fmt, coerce(p.default, p.fmt)))
            return self._refuse(Port.PARAM, 3, data + bytes((errno.ENOENT,)))
        return None

    # MEM
    def _mem(self, channel: int, data: bytes, t: float) -> list[bytes] | None:
        if channel == 0:
            if data == b"\x01":
                return self._reply(Port.MEM, 0, b"\x01\x01")
            if len(data) == 2 and data[0] == 2:
                if data[1] != 0:
                    return self._refuse(Port.MEM, 0, data)
                info = struct.pack("<BBBI", 2, 0, MEM_TYPE_TRAJ, TRAJECTORY_MEMORY_SIZE) + bytes(8)
                return self._reply(Port.MEM, 0, info)
            if data == b"\x00":
                return self._reply(Port.MEM, 0, b"\x00\x01")
            return None
        if channel == 1:  # read [id, addr u32, len]
            if len(data) != 6:
                return None
            mem_id, address, length = struct.unpack("<BIB", data)
            head = data[:5]
            if mem_id != 0 or length > 24 or address + length > TRAJECTORY_MEMORY_SIZE:
                return self._refuse(Port.MEM, 1, head + bytes((errno.EIO,)))
            return self._reply(Port.MEM, 1, head + b"\x00" + bytes(self.trajectory_memory[address : address + length]))
        if channel == 2:  # write [id, addr u32, data]
            if len(data) < 5 or len(data) > 5 + 24:
                return None
            mem_id, address = struct.unpack_from("<BI", data)
            chunk = data[5:]
            head = data[:5]
            if mem_id != 0 or address + len(chunk) > TRAJECTORY_MEMORY_SIZE:
                return self._refuse(Port.MEM, 2, head + bytes((errno.EIO,)))
            self.trajectory_memory[address : address + len(chunk)] = chunk
            return self._reply(Port.MEM, 2, head + b"\x00")
        return None

    # COMMANDER (legacy RPYT)
    def _commander(self, channel: int, data: bytes, t: float) -> list[bytes] | None:
        if channel != 0 or len(data) != 14:
            return None
        roll, wire_pitch, _yaw_rate, thrust = struct.unpack("<fffH", data)
        if not _finite(roll, wire_pitch):
            return None
        if self.thrust_locked:
            if thrust == 0:
                self.thrust_locked = False
            thrust = 0
        elif thrust < RPYT_MIN_THRUST:
            thrust = 0
        else:
            thrust = min(thrust, RPYT_MAX_THRUST)
        rate_roll = self.param("flightmode.stabModeRoll") == 0
        rate_pitch = self.param("flightmode.stabModePitch") == 0
        mode = Mode.VELOCITY if (rate_roll and rate_pitch) else Mode.ABS
        roll_rad = math.radians(roll)
        pitch_rad = -math.radians(wire_pitch)  # cflib negated it on the wire
        if mode == Mode.VELOCITY:
            setpoint = Setpoint(mode_attitude=mode, roll_rate=roll_rad, pitch_rate=pitch_rad, thrust_pwm=float(thrust))
        else:
            setpoint = Setpoint(mode_attitude=mode, roll=roll_rad, pitch=pitch_rad, thrust_pwm=float(thrust))
        self._streaming_setpoint(setpoint, t)
        return []

    # COMMANDER_GENERIC
    def _commander_generic(self, channel: int, data: bytes, t: float) -> list[bytes] | None:
        if not data:
            return None
        kind = data[0]
        if channel == 1:
            if kind == 0 and len(data) == 5:  # notify setpoint stop
                self.commander.relax_priority()
                return []
            return None
        if channel != 0:
            return None
        setpoint = self._decode_generic(kind, data)
        if setpoint is None:
            return None
        self._streaming_setpoint(setpoint, t)
        return []

    def _decode_generic(self, kind: int, data: bytes) -> Setpoint | None:
        if kind == TYPE_STOP:
            return NULL_SETPOINT if len(data) == 1 else None
        if kind in (TYPE_VELOCITY_WORLD, TYPE_VELOCITY_WORLD_LEGACY, TYPE_ZDISTANCE, TYPE_ZDISTANCE_LEGACY,
                    TYPE_HOVER, TYPE_HOVER_LEGACY, TYPE_POSITION):
            if len(data) != _F5.size:
                return None
            _, a, b, c, e = _F5.unpack(data)
            if not _finite(a, b, c, e):
                return None
            if kind in (TYPE_VELOCITY_WORLD, TYPE_VELOCITY_WORLD_LEGACY):
                return Setpoint(mode_xy=Mode.VELOCITY, mode_z=Mode.VELOCITY, velocity=(a, b, c))
            if kind in (TYPE_ZDISTANCE, TYPE_ZDISTANCE_LEGACY):
                # cflib does not negate pitch here; the firmware's legacy pitch sign applies.
                return Setpoint(mode_z=Mode.ABS, mode_attitude=Mode.ABS, position=(0.0, 0.0, e),
                                roll=math.radians(a), pitch=-math.radians(b))
            if kind in (TYPE_HOVER, TYPE_HOVER_LEGACY):
                # Body-frame velocities; the body frame is the world frame at yaw 0.
                return Setpoint(mode_xy=Mode.VELOCITY, mode_z=Mode.ABS, velocity=(a, b, 0.0), position=(0.0, 0.0, e))
            return Setpoint(mode_xy=Mode.ABS, mode_z=Mode.ABS, position=(a, b, c), yaw=math.radians(e))
        if kind == TYPE_FULL_STATE:
            if len(data) != 29:
                return None
            values = struct.unpack("<BhhhhhhhhhIhhh", data)
            pos = tuple(v / 1000.0 for v in values[1:4])
            vel = tuple(v / 1000.0 for v in values[4:7])
            acc = tuple(v / 1000.0 for v in values[7:10])
            return Setpoint(mode_xy=Mode.ABS, mode_z=Mode.ABS, position=pos, velocity=vel, acceleration=acc)
        if kind == TYPE_MANUAL:
            if len(data) != 16:
                return None
            _, roll, wire_pitch, _yaw_rate, thrust, rate = struct.unpack("<BfffHB", data)
            if not _finite(roll, wire_pitch):
                return None
            r, p = math.radians(roll), -math.radians(wire_pitch)
            if rate:
                return Setpoint(mode_attitude=Mode.VELOCITY, roll_rate=r, pitch_rate=p, thrust_pwm=float(thrust))
            return Setpoint(mode_attitude=Mode.ABS, roll=r, pitch=p, thrust_pwm=float(thrust))
        return None

    # SETPOINT_HL
    _HL_FORMATS: dict[int, struct.Struct] = {
        0: struct.Struct("<BB"),
        1: struct.Struct("<BBff"),
        2: struct.Struct("<BBff"),
        3: struct.Struct("<BB"),
        4: struct.Struct("<BBBfffff"),
        5: struct.Struct("<BBBBBf"),
        6: struct.Struct("<BBBBIB"),
        7: struct.Struct("<BBff?f"),
        8: struct.Struct("<BBff?f"),
        9: struct.Struct("<BBf?f?f"),
        10: struct.Struct("<BBf?f?f"),
        11: struct.Struct("<BBBBfffff"),
        12: struct.Struct("<BBBBfffff"),
        13: struct.Struct("<BBBBBBf"),
    }

    def _high_level(self, channel: int, data: bytes, t: float) -> list[bytes] | None:
        if channel != 0 or not data:
            return None
        head = (data[:3] + b"\0\0")[:3]
        layout = self._HL_FORMATS.get(data[0])
        if layout is None:
            return self._refuse(Port.SETPOINT_HL, 0, head + bytes((errno.ENOEXEC,)))
        if len(data) != layout.size:
            return None
        values = layout.unpack(data)
        if not _finite(*(v for v in values if isinstance(v, float))):
            return self._refuse(Port.SETPOINT_HL, 0, head + bytes((errno.EINVAL,)))
        err = self._high_level_command(values, t)
        if err:
            return self._refuse(Port.SETPOINT_HL, 0, head + bytes((err,)))
        return self._reply(Port.SETPOINT_HL, 0, head + bytes((err,)))

    def _in_group(self, group: int) -> bool:
        return group == 0 or (group & self.hl_group_mask) != 0

    # One branch per high-level commander packet type, as the firmware's crtp_commander_high_level.c.
    # Over 80 lines (since the lint rewrap): kept whole until the firmware model is split by CRTP
    # service (issue 19, item 5), where each packet type becomes its own registered handler.
    def _high_level_command(self, v: tuple, t: float) -> int:  # noqa: C901
        command = v[0]
        planner = self.planner
        if command == 0:
            self.hl_group_mask = v[1]
            return 0
        if command == 6:
            trajectory_id, location, kind, offset, n_pieces = v[1:]
            if trajectory_id >= NUM_TRAJECTORY_DEFINITIONS:
                return errno.ENOEXEC
            self.trajectory_definitions[trajectory_id] = (location, kind, offset, n_pieces)
            return 0
        if not self._in_group(v[1]):
            return 0
        if command == 3:
            planner.stop()
            return 0
        if not self.supervisor.can_fly:
            return errno.EBUSY
        if command in (1, 2, 7, 8, 9, 10):
            if command in (1, 2):
                height, duration = v[2], v[3]
                yaw = self.hl_yaw
            elif command in (7, 8):
                height, yaw, use_current_yaw, duration = v[2:]
                if use_current_yaw:
                    yaw = self.hl_yaw
            else:
                height, relative, yaw, use_current_yaw, velocity = v[2:]
                if use_current_yaw:
                    yaw = self.hl_yaw
                if relative:
                    height = self.hl_pos[2] + height if command == 9 else self.hl_pos[2] - height
                default = self.param("hlCommander.vtoff" if command == 9 else "hlCommander.vland")
                speed = velocity if velocity > 0 else default
                duration = abs(height - self.hl_pos[2]) / max(speed, 1e-3)
            if duration <= 0:
                return errno.EINVAL
            if command in (1, 7, 9):
                ok = planner.takeoff(t, self.hl_pos, self.hl_yaw, height, yaw, duration)
            else:
                ok = planner.land(t, self.hl_pos, self.hl_yaw, height, yaw, duration)
            return 0 if ok else 1
        if command in (4, 12):
            if command == 4:
                relative, x, y, z, yaw, duration = v[2:]
                is_linear = False
            else:
                relative, is_linear, x, y, z, yaw, duration = v[2:]
            if duration <= 0:
                return errno.EINVAL
            if planner.state in (PlannerState.IDLE, PlannerState.DISABLED):
                pos, vel, acc, cur_yaw = self.hl_pos, self.hl_vel, np.zeros(3), self.hl_yaw
            else:
                goal = planner.current_goal(t)
                if goal is None:
                    pos, vel, acc, cur_yaw = self.hl_pos, self.hl_vel, np.zeros(3), self.hl_yaw
                else:
                    pos, vel, acc, cur_yaw = goal[0][:3], goal[1][:3], goal[2][:3], float(goal[0][3])
            target = np.array([x, y, z], dtype=float)
            goal_yaw = yaw
            if relative:
                target = target + pos
                goal_yaw = yaw + cur_yaw
            planner.go_to(t, pos, cur_yaw, vel, acc, target, goal_yaw, duration, bool(is_linear))
            return 0
        if command in (5, 13):
            if command == 5:
                relative, reverse, trajectory_id, timescale = v[2:]
            else:
                relative, _relative_yaw, reverse, trajectory_id, timescale = v[2:]
            definition = self.trajectory_definitions.get(trajectory_id)
            if definition is None or timescale <= 0:
                return errno.EINVAL
            location, kind, offset, n_pieces = definition
            if location != 1 or kind != 0:  # only uncompressed Poly4D in memory
                return errno.ENOEXEC
            pieces = parse_poly4d(self.trajectory_memory, offset, n_pieces)
            if pieces is None:
                return errno.EINVAL
            trajectory = Trajectory(pieces, t_begin=t, timescale=timescale, reversed=bool(reverse))
            if relative:
                start, _, _ = Trajectory(pieces, t_begin=0.0, reversed=bool(reverse)).evaluate(0.0)
                shift = np.zeros(4)
                shift[:3] = self.hl_pos - start[:3]
                trajectory.shift = shift
            planner.start_trajectory(trajectory)
            return 0
        return errno.ENOEXEC  # spiral and anything newer

    # LOCALIZATION
    def _localization(self, channel: int, data: bytes, t: float) -> list[bytes] | None:
        if channel == 0:
            if len(data) != 12:
                return None
            position = struct.unpack("<fff", data)
            if not _finite(*position):
                return None
            self._external_position(np.array(position))
            return []
        if channel == 1 and data:
            kind = data[0]
            if kind == 8 and len(data) == 29:
                values = struct.unpack("<Bfffffff", data)
                if not _finite(*values[1:]):
                    return None
                self.ext_quaternion = np.array(values[4:8])
                self._external_position(np.array(values[1:4]))
                return []
            if kind == 3 and len(data) == 1:
                self.supervisor.request_emergency_stop()
                return []
            if kind == 4 and len(data) == 1:
                self.supervisor.keepalive(t)
                return []
            return None
        return None

    def _external_position(self, position: np.ndarray) -> None:
        self.ext_position = position
        self.ext_pose_count += 1
        self.drones.estimator.update_position(self.index, position, self.param("locSrv.extPosStdDev"))

    # SUPERVISOR
    def _supervisor(self, channel: int, data: bytes, t: float) -> list[bytes] | None:
        if not data:
            return None
        command = data[0]
        if channel == 0:
            if len(data) != 1:
                return None
            bits = self.supervisor_info()
            if command == 0x0C:
                return self._reply(Port.SUPERVISOR, 0, struct.pack("<BH", 0x8C, bits))
            if 0x01 <= command <= 0x0B:
                return self._reply(Port.SUPERVISOR, 0, bytes((0x80 | command, (bits >> (command - 1)) & 1)))
            return None
        if channel == 1:
            if command == 1 and len(data) == 2:
                ok = self.supervisor.request_arming(bool(data[1]))
                return self._reply(Port.SUPERVISOR, 1, bytes((0x81, int(ok), int(self.supervisor.armed))))
            if command == 2 and len(data) == 1:
                ok = self.supervisor.request_crash_recovery()
                return self._reply(Port.SUPERVISOR, 1, bytes((0x82, int(ok), int(not self.supervisor.crashed))))
            if command == 3 and len(data) == 1:
                self.supervisor.request_emergency_stop()
                return []
            if command == 4 and len(data) == 1:
                self.supervisor.keepalive(t)
                return []
        return None

    _handlers: dict[int, Callable[["Crazyflie", int, bytes, float], list[bytes] | None]] = {
        Port.LINKCTRL: _linkctrl,
        Port.PLATFORM: _platform,
        Port.LOGGING: _log,
        Port.PARAM: _param,
        Port.MEM: _mem,
        Port.COMMANDER: _commander,
        Port.COMMANDER_GENERIC: _commander_generic,
        Port.SETPOINT_HL: _high_level,
        Port.LOCALIZATION: _localization,
        Port.SUPERVISOR: _supervisor,
    }


__all__ = ["Crazyflie", "Commander", "LogBlock", "PARAM_FORMATS", "PROTOCOL_VERSION"]
