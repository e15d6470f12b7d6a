"""A single-cell LiPo that drains with use, as the power manager reports it.

Charge (state of charge, 1 = full) drops by ``drain_per_s`` times the load
per second, the load being the thrust as a fraction of hover thrust plus a
small constant for the electronics:

    soc' = -drain_per_s * (0.1 + T / T_hover)

The open-circuit voltage runs linearly from 3.0 V (empty) to 4.2 V (full)
and sags under load by 0.25 V at hover thrust. ``pm.state`` is 0 (on
battery), 3 (low power: below ``pm.lowVoltage``) or 4 (shutdown: empty). An
empty battery cuts the motors; the link stays up (a real Crazyflie would
power off, which over UDP would leave cflib waiting forever).
"""

from __future__ import annotations

from dataclasses import dataclass

EMPTY_V = 3.0
FULL_V = 4.2
SAG_V_AT_HOVER = 0.25
IDLE_LOAD = 0.1

STATE_BATTERY = 0
STATE_LOW_POWER = 3
STATE_SHUTDOWN = 4


@dataclass
class Battery:
    drain_per_s: float
    charge: float = 1.0
    load: float = 0.0
    low_voltage: float = 3.2

    def step(self, dt: float, thrust_over_hover: float) -> None:
        self.load = max(0.0, thrust_over_hover)
        self.charge = max(0.0, self.charge - self.drain_per_s * (IDLE_LOAD + self.load) * dt)

    @property
    def voltage(self) -> float:
        return EMPTY_V + (FULL_V - EMPTY_V) * self.charge - SAG_V_AT_HOVER * self.load

    @property
    def empty(self) -> bool:
        return self.charge <= 0.0

    @property
    def state(self) -> int:
        if self.empty:
            return STATE_SHUTDOWN
        if self.voltage < self.low_voltage:
            return STATE_LOW_POWER
        return STATE_BATTERY

    @property
    def level_percent(self) -> int:
        return int(round(100.0 * self.charge))
