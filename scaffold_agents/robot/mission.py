"""The robot's mission as a small state machine: pure, time is an argument.

    starting -> connecting -> grounded -> taking_off -> flying -> landing -> landed
                                  ^  ^                     |  ^
                                  |  |                     v  |
                                  |  +-- blind landing --  holding (own mocap stale)
                                  +----- (takeoff) -------+
    any -> estopped (latching)        any -> failed (link lost for good)

A robot whose mocap stops (the router or the mocap system gone) holds on the
onboard estimator, descends on it after ``mocap_land_after_s`` and lands; a
landing that began blind ends in "grounded", not "landed": once the pose has
been fresh again for ``resume_after_s`` (its standing plan on the floor has
reached every peer, assumption A5) it takes off for its goal again, by itself
with ``auto_start`` or on a takeoff command (docs/safety.md, "When the router
or the mocap goes away").

The plan covers the whole flight (climb, cruise, descent onto the pad), so
"taking_off", "flying" and "landing" differ only in where the reference is;
they matter to operators and to the status, not to the controller.

What this module decides: the mode, the goal the planner must reach, and
what the tracking loop must do (:class:`Drive`). What it does not: any math
on trajectories (the planner) or control (FaSTrack).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

# The landed detail of a robot that landed next to its pad because a person stood on it.
LANDED_NEAR_GOAL = "landed_near_goal"


class MissionMode(enum.StrEnum):
    """The mission's modes. Their values are the strings on the wire (``wire.Status.mode`` is this
    type), and a member equals its string: ``MissionMode.LANDED == "landed"``."""

    STARTING = "starting"
    CONNECTING = "connecting"
    GROUNDED = "grounded"
    TAKING_OFF = "taking_off"
    FLYING = "flying"
    HOLDING = "holding"
    LANDING = "landing"
    LANDED = "landed"
    ESTOPPED = "estopped"
    FAILED = "failed"


# A robot in one of these is done until an operator says otherwise: a launcher's or the harness's run is over
# once every robot is in one. "grounded" is not: a grounded robot takes off for its goal by itself.
MISSION_ENDED = frozenset({MissionMode.LANDED, MissionMode.ESTOPPED, MissionMode.FAILED})
# On the floor, or unable to fly: nothing to land before the process exits.
NOTHING_TO_LAND = MISSION_ENDED | {MissionMode.GROUNDED}


class Drive(enum.Enum):
    """What the tracking loop does this tick."""

    MOTORS_OFF = "motors_off"  # on the ground: stop setpoints only
    TRACK = "track"  # FaSTrack on the current plan
    HOLD_ONBOARD = "hold_onboard"  # no fresh mocap: position setpoint on the onboard estimator
    DESCEND_ONBOARD = "descend_onboard"  # no mocap for long: descend slowly on the onboard estimator
    ESTOP = "estop"  # motors cut, latching


@dataclass(frozen=True)
class MissionInputs:
    now: float
    link_ok: bool
    # New poses keep arriving and none is older than the fleet's delay bound (a steady network
    # latency is not staleness: it grows the TEB instead, see the planning cycle).
    pose_fresh: bool
    position: tuple[float, float, float] | None
    reference_z: float | None  # the plan's reference height now, None without a plan
    plan_reaches_goal: bool  # the current plan ends at the current goal


@dataclass
class Mission:
    goal: tuple[float, float, float]
    flight_height_m: float
    goal_tolerance_m: float
    mocap_land_after_s: float
    auto_start: bool = True
    resume_after_s: float = 1.0  # fresh mocap this long after a blind landing before flying again
    mode: MissionMode = MissionMode.STARTING
    detail: str = ""
    goal_reached: bool = False
    # Set while the planner aims at a spot next to the pad because a person blocks it.
    landing_spot: tuple[float, float] | None = None
    _stale_since: float | None = None
    _airborne_seen: bool = False
    _takeoff_requested: bool = False
    _blind_goal: tuple[float, float, float] | None = None  # the goal when a blind descent began
    _resume_pending: bool = False  # landed blind: waiting for the mocap before flying again
    _fresh_since: float | None = None
    events: list[str] = field(default_factory=list)

    # -- operator commands --------------------------------------------------------
    def command(self, action: str, goal: tuple[float, float, float] | None, position) -> str:
        """Apply an operator command; return what was done (for the robot's log)."""
        if self.mode == MissionMode.ESTOPPED:
            return f"ignored {action}: estopped (latching)"
        if action == "estop":
            self._enter(MissionMode.ESTOPPED, "e-stop by operator")
            return "estop"
        if action == "takeoff":
            if self.mode in (MissionMode.GROUNDED, MissionMode.LANDED):
                self._takeoff_requested = True
                self.goal_reached = False
                return "takeoff"
            return f"ignored takeoff in mode {self.mode}"
        if action == "land":
            if position is None:
                return "ignored land: no pose"
            self.goal = (float(position[0]), float(position[1]), 0.0)
            self.goal_reached = False
            self._blind_goal = None  # the operator's landing wins over resuming the mission
            return f"land at ({position[0]:.2f}, {position[1]:.2f})"
        if action == "goto" and goal is not None:
            self.goal = (float(goal[0]), float(goal[1]), float(goal[2]))
            self.goal_reached = False
            self._blind_goal = None
            if self.mode in (MissionMode.GROUNDED, MissionMode.LANDED):
                self._takeoff_requested = True
            return f"goto ({goal[0]:.2f}, {goal[1]:.2f}, {goal[2]:.2f})"
        return f"ignored {action}"

    def wants_flight(self) -> bool:
        """Whether the planner should plan a flight now (rather than a standing promise to stay put)."""
        if self.mode in (MissionMode.TAKING_OFF, MissionMode.FLYING, MissionMode.LANDING):
            return True
        if self.mode in (MissionMode.GROUNDED, MissionMode.LANDED) and not self._resume_pending:
            return self._takeoff_requested or (
                self.auto_start and self.mode == MissionMode.GROUNDED and not self.goal_reached)
        return False

    def land_near(self, spot: tuple[float, float] | None) -> None:
        """The planner now aims at ``spot`` (x, y) next to the blocked pad, or (None) at the goal again."""
        self.landing_spot = None if spot is None else (float(spot[0]), float(spot[1]))

    def onboard_descent_done(self) -> None:
        self._stale_since = None
        self._landed_blind("landed on the onboard estimator (no mocap)")

    def _landed_blind(self, how: str) -> None:
        """On the floor after a descent that began without mocap: wait for it, then carry on."""
        if self._blind_goal is not None:
            self.goal = self._blind_goal
        self._blind_goal = None
        # On the floor now: the take-off that resumes must not read as a landing at its first tick
        # (drone and reference still on the floor; the router-restart test ended "landed" so).
        self._airborne_seen = False
        self._resume_pending = True
        self._fresh_since = None
        self._enter(MissionMode.GROUNDED, f"{how}: flies on after {self.resume_after_s:g} s of mocap")

    def _waiting_to_resume(self, inputs: MissionInputs) -> bool:
        """After a blind landing: True while the pose has not been fresh for ``resume_after_s``."""
        if not self._resume_pending:
            return False
        if not inputs.pose_fresh:
            self._fresh_since = None
            return True
        if self._fresh_since is None:
            self._fresh_since = inputs.now
        if inputs.now - self._fresh_since < self.resume_after_s:
            return True
        self._resume_pending = False
        if self._at_goal(inputs):  # it came down on its pad after all
            self.goal_reached = True
            self._enter(MissionMode.LANDED, "on the pad (landed blind)")
        else:
            self.goal_reached = False
        return False

    def fail(self, reason: str) -> None:
        if self.mode != MissionMode.ESTOPPED:
            self._enter(MissionMode.FAILED, reason)

    # -- one step -------------------------------------------------------------------
    def step(self, inputs: MissionInputs) -> Drive:
        mode = self.mode
        if mode == MissionMode.ESTOPPED:
            return Drive.ESTOP
        if mode == MissionMode.FAILED:
            return Drive.MOTORS_OFF
        if mode in (MissionMode.STARTING, MissionMode.CONNECTING):
            if inputs.link_ok:
                self._enter(MissionMode.GROUNDED, "link up")
            else:
                self._enter(MissionMode.CONNECTING, "")
            return Drive.MOTORS_OFF
        fresh = inputs.pose_fresh
        if mode in (MissionMode.GROUNDED, MissionMode.LANDED):
            if self._waiting_to_resume(inputs):
                return Drive.MOTORS_OFF
            wants = self._takeoff_requested or (self.auto_start and mode == MissionMode.GROUNDED)
            if wants and fresh and inputs.link_ok and inputs.reference_z is not None and not self._at_goal(inputs):
                self._takeoff_requested = False
                self._enter(MissionMode.TAKING_OFF, "")
                return Drive.TRACK
            return Drive.MOTORS_OFF
        # Airborne modes from here on.
        blind = self._mocap_gap(inputs)
        if blind is not None:
            return blind
        position = inputs.position
        if position is not None and position[2] > 0.15:
            self._airborne_seen = True
        if position is not None and self._at_goal(inputs):
            self.goal_reached = True
        if self._airborne_seen and position is not None and position[2] < 0.05 \
                and (inputs.reference_z is not None and inputs.reference_z <= 0.02):
            self._airborne_seen = False
            if self._blind_goal is not None:  # the landing began blind: "land where we are"
                self._landed_blind("landed where the mocap came back")
            else:
                self._enter(MissionMode.LANDED, self._where_landed(position))
            return Drive.MOTORS_OFF
        if inputs.reference_z is not None and position is not None:
            aim = self.landing_spot or self.goal[:2]
            near_goal_xy = max(abs(position[0] - aim[0]), abs(position[1] - aim[1])) < 0.5
            if self.mode == MissionMode.TAKING_OFF and position[2] >= 0.9 * self.flight_height_m:
                self._enter(MissionMode.FLYING, "")
            elif near_goal_xy and self.goal[2] <= 0.05 and inputs.reference_z < 0.9 * self.flight_height_m \
                    and self.mode in (MissionMode.FLYING, MissionMode.HOLDING):
                self._enter(MissionMode.LANDING, "")
        return Drive.TRACK

    def _mocap_gap(self, inputs: MissionInputs) -> Drive | None:
        """Airborne without fresh mocap: hold, then descend (on the onboard estimator); None with mocap."""
        if not inputs.pose_fresh:
            if self._stale_since is None:
                self._stale_since = inputs.now
            stale_for = inputs.now - self._stale_since
            if stale_for >= self.mocap_land_after_s:
                if self._blind_goal is None:
                    self._blind_goal = self.goal
                self._enter(MissionMode.HOLDING, f"no mocap for {stale_for:.1f} s: descending on the onboard estimator")
                return Drive.DESCEND_ONBOARD
            self._enter(MissionMode.HOLDING, "own mocap stale: holding on the onboard estimator")
            return Drive.HOLD_ONBOARD
        if self._stale_since is not None:
            was_descending = inputs.now - self._stale_since >= self.mocap_land_after_s
            self._stale_since = None
            if was_descending:
                # Mocap is back after we began an onboard descent: land where we are.
                if inputs.position is not None:
                    self.goal = (inputs.position[0], inputs.position[1], 0.0)
                self._enter(MissionMode.LANDING, "mocap back: landing where we are")
            else:
                self._enter(MissionMode.FLYING, "mocap back")
        return None

    def _where_landed(self, position) -> str:
        if self.goal_reached:
            return "on the pad"
        spot = self.landing_spot
        if spot is not None and max(abs(position[0] - spot[0]),
                                    abs(position[1] - spot[1])) <= 2 * self.goal_tolerance_m:
            return f"{LANDED_NEAR_GOAL} at ({spot[0]:.2f}, {spot[1]:.2f}): a person blocked the pad"
        return "on the ground"

    def _at_goal(self, inputs: MissionInputs) -> bool:
        if inputs.position is None:
            return False
        dx = [abs(p - g) for p, g in zip(inputs.position, self.goal)]
        return max(dx[0], dx[1]) <= self.goal_tolerance_m and dx[2] <= max(self.goal_tolerance_m, 0.1)

    def _enter(self, mode: MissionMode, detail: str) -> None:
        if mode != self.mode:
            self.events.append(f"{self.mode} -> {mode}" + (f": {detail}" if detail else ""))
            self.mode = mode
            self.detail = detail
