"""The robot's decision logic: what to do with each message and each tick.

:class:`RobotNode` joins the blocks (FaSTrack controller, human predictors,
planner) to the world through three things it is given: a clock, a bus and a
drone link. It never reads the wall clock, never opens a socket and never
starts a thread, so the same code runs in ``scaffold robot`` (wall clock,
zenoh, cflib) and in the fast-time evaluation harness (simulated clock,
simulated network, simulated drone).

Who calls what:

- bus callbacks (zenoh threads): ``on_mocap``, ``on_plan``, ``on_command``,
  ``on_liveliness`` — short, under a lock, they store and return; an e-stop is
  acted on right there.
- the tracking loop (>= 100 Hz): ``tracking_tick`` — mission step, FaSTrack on the
  current plan, one setpoint to the drone, extpose forwarding, TEB accounting.
- the planning loop (>= 10 Hz): ``planning_tick`` — predictions, the planner,
  publication of the plan; ``status_tick`` publishes the status.
"""

from __future__ import annotations

import logging
import math
import threading
from collections import deque
from dataclasses import dataclass
from typing import Callable, Protocol, cast

import numpy as np

from scaffold_agents.robot.blind_descent import BlindDescent, BlindDescentSettings
from scaffold_agents.robot.mission import Drive, Mission, MissionInputs
from scaffold_agents.robot.peers import PeerState, PeerTable
from scaffold_agents.robot.planner.problem import PeerPlan, rank
from scaffold_agents.robot.planner.problem import Plan as PlannedTrajectory
from scaffold_agents.robot.planner.trajectory import Trajectory
from scaffold_agents.robot.planning import OwnPose, PlanningInputs, PlanningOutputs
from scaffold_agents.robot.target import LAND_NEAR
from scaffold_agents.robot.timing import PeriodStats, RateMeter
from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.bus import Bus, Clock, Received
from scaffold_agents.runtime.config import Fleet
from scaffold_agents.runtime.inbox import Impairment

log = logging.getLogger("scaffold.robot")

# A drone whose process is gone gets no setpoints: the firmware levels it out after 0.5 s and
# cuts its motors after 2 s (the firmware supervisor's setpoint watchdog, which sim/supervisor.py
# emulates); a margin for the fall on top.
DEAD_DRONE_GROWTH_S = 2.5
GROUND_Z_M = 0.05
# A gone drone seen lying still on the floor this long after its loss has no motors left: it
# cannot move until its process is back (and then its mocap shows it moving again).
RESTING_SPEED_MPS = 0.05
RESTING_HEIGHT_M = 0.15
# Once found lying still, it stays so while it lies within this of where it was found: the mocap's
# velocity of a drone at rest is noise (1 mm position noise, 0.05 s window: over 0.05 m/s in a
# fifth of the frames), and judged frame by frame the dead drone grew back over its neighbour
# in those cycles (the survivor's plans failed every few cycles for 25 s, test_faults.py).
RESTING_DRIFT_M = 0.05
COMMAND_LOG_LENGTH = 100


class DroneLink(Protocol):
    """What the node needs from its drone (cflib's CrazyflieLink, or a simulated one)."""

    def send_setpoint(self, roll_deg: float, pitch_deg: float, yawrate_dps: float, thrust_pwm: int) -> bool: ...
    def send_position_setpoint(self, x: float, y: float, z: float, yaw_deg: float) -> bool: ...
    def send_extpose(self, position, quaternion_xyzw) -> bool: ...
    def send_stop(self) -> bool: ...
    def emergency_stop(self) -> bool: ...
    def health(self): ...


class Controller(Protocol):
    def control(self, position, velocity, ref_position, ref_velocity, pose_age_s: float | None = None,
                now_s: float | None = None) -> tuple[float, float, int]: ...

    def reset(self, now_s: float | None = None) -> None: ...


PlanningFn = Callable[[PlanningInputs], PlanningOutputs]


@dataclass
class Blocks:
    """The pure libraries one robot runs, built once (see :mod:`scaffold_agents.robot.blocks`).

    ``planning`` is a :class:`~scaffold_agents.robot.planning.PlanningCycle`'s ``run``, in
    this process or behind a :class:`~scaffold_agents.robot.planning_worker.PlanningWorker`.
    """

    controller: Controller
    tracking_error_bound_m: np.ndarray
    planning: PlanningFn


@dataclass
class _Counters:
    plans_published: int = 0
    plan_failures: int = 0
    escapes: int = 0
    teb_violations: int = 0
    commands_accepted: int = 0
    human_rejects: int = 0


@dataclass(frozen=True, eq=False)
class ActivePlan:
    """The plan the tracker flies, with what was published with it, swapped as one reference.

    The planning thread replaces it while the tracking thread reads it without the lock: one
    assignment, read once a tick, so no tick pairs a new plan with the old tube or flight flag.
    """

    plan: PlannedTrajectory
    is_flight: bool  # a flight to the goal (else a standing promise on the floor)
    teb_m: np.ndarray  # the tube published with the plan


@dataclass
class NodeOptions:
    auto_start: bool = True
    impairment: Impairment | None = None
    status_period_s: float = 0.2


class RobotNode:
    def __init__(self, fleet: Fleet, robot_id: str, *, clock: Clock, bus: Bus, link: DroneLink, blocks: Blocks,
                 options: NodeOptions | None = None) -> None:
        self.fleet = fleet
        self.robot = fleet.robot(robot_id)
        self.robot_type = fleet.robot_type(robot_id)
        self.clock = clock
        self.bus = bus
        self.link = link
        self.blocks = blocks
        self.options = options or NodeOptions()
        self.skew = fleet.safety.clock_skew_bound_s
        self.teb = np.asarray(blocks.tracking_error_bound_m, dtype=np.float64)
        self.mission = Mission(
            goal=self.robot.goal,
            flight_height_m=fleet.planner.flight_height_m,
            goal_tolerance_m=fleet.planner.goal_tolerance_m,
            mocap_land_after_s=fleet.timing.mocap_land_after_s,
            auto_start=self.options.auto_start,
            # A5 after a blind landing: our standing plan on the floor must reach every peer first.
            resume_after_s=fleet.safety.delay_bound_s + 2.0 / fleet.timing.planning_rate_hz,
        )
        self.peers = PeerTable(robot_id, self.skew)
        self.human_ids = {h.id for h in fleet.humans}
        self.robot_ids = {r.id for r in fleet.robots}
        self._lock = threading.Lock()
        self._pose: wire.Pose | None = None
        self._pose_forwarded_seq: int | None = None
        self._pose_age_at_receipt_s = 0.0
        self._pose_received_at = -math.inf
        self._human_obs: dict[str, deque] = {}
        self._active: ActivePlan | None = None  # what the tracker flies
        self._plan_seq = 0
        self._blind: BlindDescent | None = None  # the held setpoint while our mocap is stale
        self._blind_settings = BlindDescentSettings(drift_mps=self.robot_type.disturbance_velocity_mps)
        self._thrust_unlocked = False
        self._teb_violation_active = False
        self._tracking_error = np.zeros(3)
        self._last_status_at = -math.inf
        self._peer_trajectories: dict[str, tuple[float, Trajectory]] = {}
        self._resting_at: dict[str, np.ndarray] = {}  # where a gone peer was found lying still
        self._last_plan_outcome: tuple[str, str] | None = None
        self.counters = _Counters()
        self.tracking_periods = PeriodStats(1.0 / fleet.timing.tracking_rate_hz)
        self.replan_rate = RateMeter(window_s=2.0)
        self.plan_ms: deque[float] = deque(maxlen=200)
        self.predict_ms: deque[float] = deque(maxlen=200)
        self.human_beta: dict[str, float] = {}
        # The last operator commands and what was done with them, for a look from a debugger or a test (the
        # log has them all): bounded, as a robot up for days under a scripted operator must not grow without end.
        self.command_log: deque[str] = deque(maxlen=COMMAND_LOG_LENGTH)
        self._lost_peers: set[str] = set()

    # -- wiring -------------------------------------------------------------------------
    def start(self) -> None:
        name = self.fleet.name
        imp = self.options.impairment
        # Our own pose at the full mocap rate (the tracking loop); the other bodies at what the
        # predictor and the peer model use, skipped before decoding to save the CPU.
        self.bus.subscribe(keys.mocap(name, self.robot.id), self.on_mocap, expected=wire.Pose, impairment=imp)
        self.bus.subscribe(keys.mocap_all(name), self.on_mocap, expected=wire.Pose, impairment=imp,
                           min_interval_s=self.fleet.prediction.time_step_s / 2)
        self.bus.subscribe(keys.plans_all(name), self.on_plan, expected=wire.Plan, impairment=imp)
        # Every operator's key (cmd/<target>/<sender>): the transport drops a command whose sender is not its key's.
        self.bus.subscribe(keys.commands_to(name, self.robot.id), self.on_command, expected=wire.Command,
                           impairment=imp)
        self.bus.subscribe(keys.commands_to(name, keys.ALL), self.on_command, expected=wire.Command, impairment=imp)
        self.bus.watch_liveliness(keys.alive_all(name), self.on_liveliness)
        self.bus.declare_token(keys.alive(name, self.robot.id))

    # -- bus callbacks (short; never raise: the transport contains them anyway) ------------
    def on_mocap(self, received: Received) -> None:
        pose = cast(wire.Pose, received.message)  # subscribed with expected=wire.Pose
        body = pose.body
        if body == self.robot.id:
            with self._lock:  # (the wildcard subscription's copy is older or equal: dropped here)
                if self._pose is None or pose.t > self._pose.t:
                    self._pose = pose
                    self._pose_age_at_receipt_s = max(0.0, received.received_at - pose.t) + self.skew
                    self._pose_received_at = received.received_at
        elif body in self.human_ids:
            with self._lock:
                queue = self._human_obs.get(body)
                if queue is None:
                    queue = self._human_obs[body] = deque(maxlen=1000)
                queue.append((pose.t, pose.position[0], pose.position[1]))
        elif body in self.robot_ids:
            self.peers.on_pose(pose)

    def on_plan(self, received: Received) -> None:
        plan = cast(wire.Plan, received.message)  # subscribed with expected=wire.Plan
        if plan.robot_id in self.robot_ids:
            self.peers.on_plan(plan, received.received_at)

    def on_liveliness(self, key: str, alive: bool) -> None:
        try:
            robot_id = keys.parse(key).name
        except keys.KeyLayoutError:
            return
        if robot_id not in self.robot_ids:
            # Anyone may declare a token: one for a robot the fleet does not have is no peer
            # (the planner would find no fleet entry for it; every cycle failed on one once).
            return
        now = self.clock.now()
        if not self.peers.on_liveliness(robot_id, alive, now):
            return
        # The lines scaffold bench faults reads: when this robot learnt of a loss, on its clock.
        if not alive:
            self._lost_peers.add(robot_id)
            log.warning("peer %s lost (liveliness) at %.3f", robot_id, now)
        elif robot_id in self._lost_peers:
            self._lost_peers.discard(robot_id)
            log.info("peer %s alive again at %.3f", robot_id, now)

    def on_command(self, received: Received) -> None:
        command = cast(wire.Command, received.message)  # subscribed with expected=wire.Command
        with self._lock:
            position = self._pose.position if self._pose is not None else None
            outcome = self.mission.command(command.action, command.goal, position)
            self.counters.commands_accepted += 1
        entry = f"command {command.action} from {command.sender} (seq {command.seq}): {outcome}"
        self.command_log.append(entry)
        log.info(entry)
        if command.action == "estop" and self.mission.mode == "estopped":
            # Do not wait for the next tick: cut the motors from this thread now.
            self.link.emergency_stop()
            self.link.send_stop()

    def land_here(self) -> str:
        """Land where the robot is now, as an operator's land command does; returns what was done."""
        with self._lock:
            position = self._pose.position if self._pose is not None else None
            return self.mission.command("land", None, position)

    # -- tracking loop ----------------------------------------------------------------------
    def tracking_tick(self) -> None:
        now = self.clock.now()
        self.tracking_periods.tick(now)
        with self._lock:
            pose = self._pose
            silence = now - self._pose_received_at
        pose_age = now - pose.t + self.skew if pose is not None else math.inf
        timing = self.fleet.timing
        pose_fresh = silence <= timing.mocap_timeout_s \
            and pose_age <= self.fleet.safety.delay_bound_s + timing.mocap_timeout_s
        active = self._active  # once: the planning thread may swap it during this tick
        is_flight = active is not None and active.is_flight
        ref_position = ref_velocity = None
        if active is not None:
            ref_position = active.plan.trajectory.position_at(now)
            ref_velocity = active.plan.trajectory.velocity_at(now)
        position = pose.position if pose is not None else None
        health = self.link.health()
        if getattr(health, "locked", False) and self.mission.mode not in ("estopped", "failed"):
            # The firmware cut the motors (its setpoint watchdog: this process was frozen for
            # 2 s, say) and stays locked until a reboot: nothing it is sent will fly. Say so,
            # rather than plan flights from the floor for ever (bench faults, stop_robot_10s).
            with self._lock:
                self.mission.fail("the drone's firmware is locked (its watchdog or an e-stop cut the "
                                  "motors): it cannot fly until it is rebooted")
            log.error("%s", self.mission.detail)
        with self._lock:
            drive = self.mission.step(MissionInputs(
                now=now,
                link_ok=health.connected,
                pose_fresh=pose_fresh,
                position=position,
                reference_z=float(ref_position[2]) if (ref_position is not None and is_flight) else None,
                plan_reaches_goal=is_flight,
            ))
        if pose is not None and pose.seq != self._pose_forwarded_seq and pose_fresh:
            self._pose_forwarded_seq = pose.seq
            self.link.send_extpose(pose.position, pose.orientation)
        if drive is Drive.ESTOP:
            self.link.emergency_stop()
            self.link.send_stop()
            return
        if drive is Drive.MOTORS_OFF:
            self._thrust_unlocked = True  # thrust 0 also releases the RPYT thrust lock
            self._blind = None
            self.link.send_setpoint(0.0, 0.0, 0.0, 0)
            return
        if drive in (Drive.HOLD_ONBOARD, Drive.DESCEND_ONBOARD):
            self._onboard_hold(now, drive, ref_position, position, health.estimate_z)
            return
        self._blind = None
        if active is None or ref_position is None or pose is None:
            self.link.send_setpoint(0.0, 0.0, 0.0, 0)
            return
        if ref_position[2] < 0.03 and pose.position[2] < GROUND_Z_M:
            # Reference on the pad and so are we: stay down (before the climb, after touchdown).
            self.link.send_setpoint(0.0, 0.0, 0.0, 0)
            self.blocks.controller.reset(now)
            return
        if not self._thrust_unlocked:
            self.link.send_setpoint(0.0, 0.0, 0.0, 0)
            self._thrust_unlocked = True
        roll, pitch, thrust = self.blocks.controller.control(
            position, pose.velocity, ref_position, ref_velocity, pose_age_s=pose_age, now_s=now)
        self.link.send_setpoint(roll, pitch, 0.0, thrust)
        error = np.asarray(position) - ref_position
        self._tracking_error = error
        outside = bool(np.any(np.abs(error) > active.teb_m))
        if outside and not self._teb_violation_active:
            self.counters.teb_violations += 1
            log.warning("tracking error %s outside the TEB %s", np.round(error, 3), np.round(active.teb_m, 3))
        self._teb_violation_active = outside

    def _onboard_hold(self, now: float, drive: Drive, ref_position, position, estimate_z: float | None) -> None:
        if self._blind is None:
            source = position if position is not None else ref_position
            x, y, z = (float(v) for v in (source if source is not None else self.robot.start))
            last_seen = self._pose_received_at  # the estimate has dead-reckoned since our last pose
            blind_since = last_seen if math.isfinite(last_seen) else now
            self._blind = BlindDescent(self._blind_settings, x, y, z, blind_since_s=blind_since)
        blind = self._blind
        if drive is Drive.DESCEND_ONBOARD and blind.step(now, 1.0 / self.fleet.timing.tracking_rate_hz, estimate_z):
            log.info("blind descent done: reference %.2f m, onboard estimate %s m", blind.z, estimate_z)
            with self._lock:
                self.mission.onboard_descent_done()
            self.link.send_stop()
            return
        self.link.send_position_setpoint(blind.x, blind.y, blind.z, 0.0)

    # -- planning loop ------------------------------------------------------------------------
    def planning_tick(self) -> PlanningOutputs | None:
        now = self.clock.now()
        with self._lock:
            pose = self._pose
            observations = {hid: list(q) for hid, q in self._human_obs.items() if q}
            for queue in self._human_obs.values():
                queue.clear()
            mode = self.mission.mode
            goal = wire.vector3(self.mission.goal)
            wants_flight = self.mission.wants_flight()
        own = OwnPose(pose.t, pose.position, pose.velocity) if pose is not None else None
        inputs = PlanningInputs(
            t_now=now, mode=mode, wants_flight=wants_flight, goal=goal, pose=own,
            pose_age_s=now - pose.t + self.skew if pose is not None else 0.0, observations=observations,
            peers=tuple(self._peer_plans(now)) if wants_flight else (),
            previous=self._active.plan if self._active is not None else None,
        )
        try:
            outputs = self.blocks.planning(inputs)
        except Exception as exc:
            # Keep flying the last plan: it is committed and ends in a hover (docs/design.md section 4, rule 5).
            self.counters.plan_failures += 1
            log.error("planning cycle failed: %s", exc)
            return None
        self._apply(outputs, now, goal)
        return outputs

    def _apply(self, outputs: PlanningOutputs, now: float, goal) -> None:
        self.predict_ms.append(outputs.predict_ms)
        self.human_beta.update(outputs.human_beta)
        self.counters.human_rejects += outputs.rejected_observations
        if outputs.plan_ms is not None:
            self.plan_ms.append(outputs.plan_ms)
            if outputs.status == "failed":
                self.counters.plan_failures += 1
            elif outputs.status == "escape":
                self.counters.escapes += 1
            if (outputs.status, outputs.reason) != self._last_plan_outcome:
                level = logging.WARNING if outputs.status == "failed" else logging.INFO
                log.log(level, "plan %s: %s (max risk %.3f)", outputs.status, outputs.reason, outputs.max_risk)
                self._last_plan_outcome = (outputs.status, outputs.reason)
        if outputs.plan is None:
            return
        if outputs.is_flight:
            with self._lock:
                spot = outputs.target if outputs.target_kind == LAND_NEAR else None
                self.mission.land_near(spot[:2] if spot is not None else None)
        self.replan_rate.tick(now)
        teb = np.asarray(outputs.teb_m)
        self._active = ActivePlan(outputs.plan, outputs.is_flight, teb)
        self._publish_plan(outputs.plan, teb, outputs.state, np.asarray(goal, dtype=float), outputs.urgent)

    def _peer_plans(self, now: float) -> list[PeerPlan]:
        out = []
        for peer in self.peers.snapshot():
            if peer.robot_id == self.robot.id:
                continue
            converted = self._peer_plan(peer)
            if converted is not None:
                out.append(converted)
        return out

    def _peer_plan(self, peer: PeerState) -> PeerPlan | None:
        """A peer as the planner sees it.

        Alive: its latest plan, which the planner inflates for the plan's age.
        Gone (liveliness lost) or never heard from: nobody commands that drone, so its
        firmware watchdog levels it out and cuts its motors within DEAD_DRONE_GROWTH_S; it
        is an obstacle at its freshest known position (mocap if newer than its plan),
        growing at its speed limit for that long. Once that long has passed since the loss
        and the mocap shows it lying still on the floor, its motors are off and it stays
        where it lies: no growth, or a robot next to it when it died could never leave the
        box grown around it (it grows as fast as the robot can fly).
        """
        peer_config = self.fleet.robot(peer.robot_id)
        peer_type = self.fleet.robot_types[peer_config.type]
        plan = peer.plan
        alive = peer.alive is not False and plan is not None
        if alive and plan is not None:
            self._resting_at.pop(peer.robot_id, None)
            cached = self._peer_trajectories.get(peer.robot_id)
            if cached is None or cached[0] != plan.made_at:
                cached = (plan.made_at, Trajectory(plan.times, plan.positions, plan.velocities))
                self._peer_trajectories[peer.robot_id] = cached
            return PeerPlan(peer.robot_id, rank(plan.priority, plan.urgent), cached[1], np.asarray(plan.teb_m),
                            plan.body_radius_m,
                            plan.speed_limit_mps, plan.made_at, plan.committed_until, alive=True)
        pose = peer.pose
        if pose is not None and (plan is None or pose.t > plan.made_at):
            return PeerPlan(peer.robot_id, peer_config.priority, Trajectory.hover(pose.t, np.asarray(pose.position)),
                            np.asarray(plan.teb_m) if plan is not None else self.teb, peer_config.body_radius_m,
                            peer_type.planner_speed_mps, pose.t, pose.t, alive=False,
                            max_growth_s=0.0 if self._resting(peer, pose) else DEAD_DRONE_GROWTH_S)
        if plan is not None:
            return PeerPlan(peer.robot_id, plan.priority, Trajectory(plan.times, plan.positions, plan.velocities),
                            np.asarray(plan.teb_m), plan.body_radius_m, plan.speed_limit_mps, plan.made_at,
                            plan.committed_until, alive=False, max_growth_s=DEAD_DRONE_GROWTH_S)
        return None

    def _resting(self, peer: PeerState, pose: wire.Pose) -> bool:
        """Gone for longer than its watchdog needs to cut the motors, and lying still on the floor:
        found so by its speed, then kept so while it lies within ``RESTING_DRIFT_M`` of that spot."""
        position = np.asarray(pose.position, dtype=float)
        since_loss = -math.inf if peer.lost_at is None else \
            pose.t - peer.lost_at - self.fleet.safety.clock_skew_bound_s
        if peer.alive is not False or since_loss < DEAD_DRONE_GROWTH_S or position[2] > RESTING_HEIGHT_M:
            self._resting_at.pop(peer.robot_id, None)
            return False
        found = self._resting_at.get(peer.robot_id)
        if found is not None and float(np.linalg.norm(position - found)) <= RESTING_DRIFT_M:
            return True
        if float(np.linalg.norm(pose.velocity)) <= RESTING_SPEED_MPS:
            self._resting_at[peer.robot_id] = position
            return True
        self._resting_at.pop(peer.robot_id, None)
        return False

    # -- publishing ---------------------------------------------------------------------------
    def _publish_plan(self, plan: PlannedTrajectory, teb: np.ndarray, state: wire.PlanState, goal: np.ndarray,
                      urgent: bool = False) -> None:
        self._plan_seq += 1
        trajectory = plan.trajectory
        message = wire.Plan(
            robot_id=self.robot.id, priority=self.robot.priority, seq=self._plan_seq, made_at=plan.made_at,
            committed_until=plan.committed_until, times=trajectory.times, positions=trajectory.positions,
            velocities=trajectory.velocities, teb_m=wire.vector3(teb),
            body_radius_m=self.robot.body_radius_m, speed_limit_mps=self.robot_type.planner_speed_mps,
            goal=wire.vector3(goal), state=state, urgent=urgent,
        )
        self.bus.publish(keys.plan(self.fleet.name, self.robot.id), message)
        self.counters.plans_published += 1

    def status_tick(self, force: bool = False) -> wire.Status | None:
        now = self.clock.now()
        if not force and now - self._last_status_at < self.options.status_period_s:
            return None
        self._last_status_at = now
        with self._lock:
            pose = self._pose
            mode, detail, goal_reached = self.mission.mode, self.mission.detail, self.mission.goal_reached
            goal = self.mission.goal
            mocap_age_ms = self._pose_age_at_receipt_s * 1e3
        health = self.link.health()
        ages = self.peers.ages_at_receipt_ms()
        if pose is not None:
            ages["mocap"] = mocap_age_ms
        rejected = dict(getattr(getattr(self.bus, "rejections", None), "snapshot", dict)())
        if self.counters.human_rejects:
            rejected["human_observation"] = self.counters.human_rejects
        status = wire.Status(
            robot_id=self.robot.id, t=now, mode=mode,
            position=pose.position if pose is not None else self.robot.start,
            goal=goal, goal_reached=goal_reached,
            battery_v=max(0.0, health.battery_v), link_quality=min(1.0, max(0.0, health.link_quality)),
            plan_ms=float(np.percentile(self.plan_ms, 50)) if self.plan_ms else 0.0,
            predict_ms=float(np.percentile(self.predict_ms, 50)) if self.predict_ms else 0.0,
            replan_hz=self.replan_rate.rate(now),
            connect_s=max(0.0, float(getattr(health, "connect_s", 0.0))),  # a simulated link has none
            plan_failures=self.counters.plan_failures,
            tracking_period_p99_ms=self.tracking_periods.p99_ms(),
            tracking_period_max_ms=self.tracking_periods.max_ms(),
            tracking_error_m=wire.vector3(self._tracking_error),
            teb_violations=self.counters.teb_violations,
            message_ages_ms={k: round(v, 3) for k, v in list(ages.items())[:200]},
            rejected={k[:64]: int(v) for k, v in list(rejected.items())[:200]},
            human_beta={k: float(v) for k, v in list(self.human_beta.items())[:200]},
            detail=detail[:256],
        )
        self.bus.publish(keys.status(self.fleet.name, self.robot.id), status)
        return status
