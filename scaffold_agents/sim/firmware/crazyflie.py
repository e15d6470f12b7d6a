"""One emulated Crazyflie: its state, boot, the 100 Hz loop and the dispatch of CRTP packets to services.

A :class:`Crazyflie` answers CRTP packets the way firmware 2024+ does for cflib 0.1.34 (protocol
version 12; docs/sim.md) and runs, at 100 Hz, the parts of the stabilizer loop that are not
vectorized: the high-level commander, the commander's priorities and watchdog, the supervisor
(25 Hz) and the battery. Its numeric state lives in the shared
:class:`~scaffold_agents.sim.drones.Drones` arrays, row ``index``.

Each CRTP port is one service module of this package (:data:`SERVICES`), a handler
``handle(fw, channel, payload, t)`` that returns the reply datagrams, or None for a malformed
packet. Every handler checks the payload's exact length and that its numbers are finite before it
changes anything; a malformed packet is dropped (counted), never half-applied. Nothing here reads
a clock: times are arguments.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Callable

import numpy as np
from cflib.crtp.crtpstack import CRTPPort

from scaffold_agents.sim import crtp
from scaffold_agents.sim.battery import Battery
from scaffold_agents.sim.drones import Drones
from scaffold_agents.sim.firmware import (
    commander,
    console,
    high_level_commander,
    link,
    localization,
    log,
    mem,
    param,
    platformservice,
    supervisor,
)
from scaffold_agents.sim.firmware.commander import PRIORITY_HIGHLEVEL, Commander
from scaffold_agents.sim.firmware.log import LogBlock
from scaffold_agents.sim.firmware.mem import TRAJECTORY_MEMORY_SIZE
from scaffold_agents.sim.hl_planner import Planner
from scaffold_agents.sim.setpoint import NULL_SETPOINT
from scaffold_agents.sim.supervisor import Supervisor
from scaffold_agents.sim.toc import LogVariable, Parameter, Toc

CONTROL_RATE_HZ = 100.0
SUPERVISOR_DIVIDER = 4  # 100 Hz / 4 = 25 Hz

Handler = Callable[["Crazyflie", int, bytes, float], "list[bytes] | None"]

SERVICES: dict[int, Handler] = {
    CRTPPort.LINKCTRL: link.handle,
    CRTPPort.PLATFORM: platformservice.handle,
    CRTPPort.LOGGING: log.handle,
    CRTPPort.PARAM: param.handle,
    CRTPPort.MEM: mem.handle,
    CRTPPort.COMMANDER: commander.handle_rpyt,
    CRTPPort.COMMANDER_GENERIC: commander.handle_generic,
    CRTPPort.SETPOINT_HL: high_level_commander.handle,
    CRTPPort.LOCALIZATION: localization.handle,
    CRTPPort.SUPERVISOR: supervisor.handle,
}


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
        self._now = t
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
        self.log_toc: Toc[LogVariable] = Toc(log.variables(self))
        self.param_toc: Toc[Parameter] = Toc(param.parameters(self))
        self.param_values: dict[int, float] = {p.ident: p.default for p in self.param_toc.items}
        param.apply_all(self)
        self.drones.estimator.reset(i, self.initial_position())
        self.drones.controller.reset(i)
        self.drones.setpoints.write(i, NULL_SETPOINT)

    def initial_position(self) -> np.ndarray:
        """Where the estimator starts: the ``kalman.initial*`` parameters."""
        return np.array([self.param("kalman.initialX"), self.param("kalman.initialY"), self.param("kalman.initialZ")])

    def power_off(self) -> None:
        self.powered = False
        self.log_blocks.clear()
        self.drones.setpoints.write(self.index, NULL_SETPOINT)

    def reboot(self, t: float) -> None:
        self._boot(t)

    # ----------------------------------------------------------- state
    def param(self, full_name: str) -> float:
        """The value in effect of parameter ``group.name``."""
        return self.param_values[self.param_toc.by_name[full_name].ident]

    def supervisor_info(self) -> int:
        """The supervisor's state bitfield (as SUPERVISOR 0x9 and the ``supervisor.info`` log answer)."""
        return supervisor.info(self, self._now)

    def next_tick(self, t: float) -> float:
        """The first control tick at or after t."""
        ticks = math.ceil((t - self.tick_origin) * CONTROL_RATE_HZ - 1e-6)
        return self.tick_origin + ticks / CONTROL_RATE_HZ

    # --------------------------------------------------------------- the loop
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
        hl = high_level_commander.setpoint(self, t)
        if hl is not None:
            self.commander.set(hl, PRIORITY_HIGHLEVEL, t)
        age = self.commander.age(t)
        if self._ticks % SUPERVISOR_DIVIDER == 0:
            before = self.supervisor.state
            after = self.supervisor.update(t, age, bool(d.thrust_command[i] > 0.0))
            if after != before:
                text = supervisor.announcement(after)
                if text and self.console_enabled:
                    self.outbox.extend(console.packets(text))
        self.write_effective_setpoint()
        if self.log_blocks:
            log.sample(self, t)

    def write_effective_setpoint(self) -> None:
        """The commander's setpoint as the supervisor lets it through, to the controller."""
        setpoint = self.supervisor.override(self.commander.setpoint)
        if self.battery.empty or not self.powered:
            setpoint = NULL_SETPOINT
        self.drones.setpoints.write(self.index, setpoint)

    # ------------------------------------------------------------ dispatch
    def handle(self, packet: crtp.Packet, t: float) -> tuple[list[bytes], bool]:
        """Replies (datagrams) to one packet, and whether the packet was well formed."""
        self._now = t
        port, channel, data = packet
        if port == CRTPPort.LINKCTRL and channel == link.NULL_CHANNEL:
            return link.handle_null(self, data, t)
        if not self.powered:
            return [], False
        service = SERVICES.get(port)
        if service is None:
            self.malformed += 1
            return [], False
        self._refused = False
        replies = service(self, channel, data, t)
        if replies is None:
            self.malformed += 1
            return [], False
        if self._refused:
            self.refused += 1
            return replies, False
        return replies, True

    def reply(self, port: int, channel: int, payload: bytes) -> list[bytes]:
        """A service's answer: one datagram."""
        return [crtp.encode(port, channel, payload[: crtp.MAX_PAYLOAD])]

    def refuse(self, port: int, channel: int, payload: bytes) -> list[bytes]:
        """An error answer: the request was understood but not carried out (it changes nothing)."""
        self._refused = True
        return self.reply(port, channel, payload)
