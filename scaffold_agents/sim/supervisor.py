"""The firmware supervisor: arming, the setpoint watchdog, emergency stop, locking.

A state machine evaluated at 25 Hz (firmware ``supervisor_state_machine.c``)
over condition bits: armed, flying (motors above idle within the last 2 s),
watchdog warning (the commander's setpoint is older than 0.5 s), watchdog
timeout (older than 2 s), emergency stop (requested, by parameter
``stabilizer.stop``, or the e-stop keepalive missed for 1 s once started).

    PreFlChecksNotPassed -> PreFlChecksPassed -> (armed) ReadyToFly
    ReadyToFly --flying--> Flying --no thrust for 2 s--> Landed -> Reset -> PreFlChecksNotPassed
    Flying --watchdog warning--> WarningLevelOut --fresh setpoint--> Flying
    Flying / WarningLevelOut --watchdog timeout, e-stop, disarm--> ExceptFreeFall -> Locked
    any pre-flight state --e-stop--> ExceptFreeFall -> Locked

Locked is final until the drone reboots. With auto-arming (Crazyflie 2.x
default) the drone arms itself on entering PreFlChecksPassed. Motors may
run only in ReadyToFly, Flying, WarningLevelOut and Landed; WarningLevelOut
levels the drone (roll, pitch 0) and keeps its z control; every other state
replaces the setpoint by the null setpoint.
"""

from __future__ import annotations

from enum import IntEnum

from scaffold_agents.sim.setpoint import NULL_SETPOINT, Setpoint, level_out

WDT_WARNING_S = 0.5
WDT_TIMEOUT_S = 2.0
IS_FLYING_HYSTERESIS_S = 2.0
ESTOP_KEEPALIVE_TIMEOUT_S = 1.0
RATE_HZ = 25.0


class State(IntEnum):
    NOT_INITIALIZED = 0
    PRE_FLIGHT_CHECKS_NOT_PASSED = 1
    PRE_FLIGHT_CHECKS_PASSED = 2
    READY_TO_FLY = 3
    FLYING = 4
    LANDED = 5
    RESET = 6
    WARNING_LEVEL_OUT = 7
    EXCEPT_FREE_FALL = 8
    LOCKED = 9


_MOTORS_ALLOWED = (State.READY_TO_FLY, State.FLYING, State.WARNING_LEVEL_OUT, State.LANDED)


class Supervisor:
    def __init__(self, auto_arming: bool = True) -> None:
        self.auto_arming = auto_arming
        self.state = State.NOT_INITIALIZED
        self.armed = False
        self.crashed = False
        self.emergency_stop_requested = False  # latches: only a reboot clears it
        self.emergency_stop_parameter = False
        self.keepalive_time: float | None = None
        self._latest_thrust_time: float | None = None
        self.transitions: list[tuple[float, State]] = []

    # -- requests from CRTP ------------------------------------------------
    def request_arming(self, do_arm: bool) -> bool:
        if do_arm == self.armed:
            return True
        if do_arm and self.state != State.PRE_FLIGHT_CHECKS_PASSED:
            return False
        self.armed = do_arm
        return True

    def request_crash_recovery(self) -> bool:
        self.crashed = False
        return True

    def request_emergency_stop(self) -> None:
        self.emergency_stop_requested = True

    def keepalive(self, t: float) -> None:
        self.keepalive_time = t

    # -- queries -----------------------------------------------------------
    @property
    def motors_allowed(self) -> bool:
        return self.state in _MOTORS_ALLOWED

    @property
    def can_fly(self) -> bool:
        return self.motors_allowed

    @property
    def can_arm(self) -> bool:
        return self.state == State.PRE_FLIGHT_CHECKS_PASSED

    @property
    def is_flying(self) -> bool:
        return self.state in (State.FLYING, State.WARNING_LEVEL_OUT)

    @property
    def is_locked(self) -> bool:
        return self.state == State.LOCKED

    def info_bitfield(self) -> int:
        """Bits 0-7 of ``supervisor.info``; the high-level commander adds bits 8-10."""
        bits = 0
        if self.can_arm:
            bits |= 0x01
        if self.armed:
            bits |= 0x02
        if self.auto_arming:
            bits |= 0x04
        if self.can_fly:
            bits |= 0x08
        if self.is_flying:
            bits |= 0x10
        if self.is_locked:
            bits |= 0x40
        if self.crashed:
            bits |= 0x80
        return bits

    # -- the state machine -------------------------------------------------
    def _emergency(self, t: float) -> bool:
        if self.emergency_stop_requested or self.emergency_stop_parameter:
            return True
        return self.keepalive_time is not None and t > self.keepalive_time + ESTOP_KEEPALIVE_TIMEOUT_S

    # One branch per supervisor state, as the firmware's supervisor.c transition table.
    def update(self, t: float, setpoint_age_s: float, motors_running: bool) -> State:  # noqa: C901
        """One supervisor step at time t; returns the new state."""
        if motors_running:
            self._latest_thrust_time = t
        flying = self._latest_thrust_time is not None and t - self._latest_thrust_time < IS_FLYING_HYSTERESIS_S
        warning = setpoint_age_s > WDT_WARNING_S
        timeout = setpoint_age_s > WDT_TIMEOUT_S
        estop = self._emergency(t)
        s = self.state
        new = s
        if s == State.NOT_INITIALIZED:
            new = State.PRE_FLIGHT_CHECKS_NOT_PASSED
        elif s == State.PRE_FLIGHT_CHECKS_NOT_PASSED:
            new = State.EXCEPT_FREE_FALL if estop else State.PRE_FLIGHT_CHECKS_PASSED
        elif s == State.PRE_FLIGHT_CHECKS_PASSED:
            if estop:
                new = State.EXCEPT_FREE_FALL
            elif self.armed:
                new = State.READY_TO_FLY
        elif s == State.READY_TO_FLY:
            if estop:
                new = State.EXCEPT_FREE_FALL
            elif not self.armed:
                new = State.PRE_FLIGHT_CHECKS_NOT_PASSED
            elif flying:
                new = State.FLYING
        elif s == State.FLYING:
            if timeout or estop or not self.armed:
                new = State.EXCEPT_FREE_FALL
            elif warning:
                new = State.WARNING_LEVEL_OUT
            elif not flying:
                new = State.LANDED
        elif s == State.LANDED:
            new = State.RESET
        elif s == State.RESET:
            new = State.PRE_FLIGHT_CHECKS_NOT_PASSED
        elif s == State.WARNING_LEVEL_OUT:
            if timeout or estop or not self.armed:
                new = State.EXCEPT_FREE_FALL
            elif not warning:
                new = State.FLYING
        elif s == State.EXCEPT_FREE_FALL:
            new = State.LOCKED
        if new != s:
            self.state = new
            self.transitions.append((t, new))
            if len(self.transitions) > 64:
                del self.transitions[:32]
            if new not in _MOTORS_ALLOWED:
                self.armed = False
            if self.auto_arming and new == State.PRE_FLIGHT_CHECKS_PASSED:
                self.armed = True
        return self.state

    def override(self, setpoint: Setpoint) -> Setpoint:
        """What the controller gets in the current state."""
        if self.state == State.WARNING_LEVEL_OUT:
            return level_out(setpoint)
        if self.state in (State.READY_TO_FLY, State.FLYING, State.LANDED):
            return setpoint
        return NULL_SETPOINT
