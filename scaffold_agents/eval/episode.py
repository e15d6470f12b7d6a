"""One episode in fast time: the robots' own decision logic against the simulated lab.

What runs is what ``scaffold launch`` runs, minus the operating system:

- one :class:`~scaffold_agents.robot.node.RobotNode` per robot, unchanged, with
  its blocks from :func:`~scaffold_agents.robot.blocks.build_blocks` (the
  planning cycle in-process, see :mod:`scaffold_agents.eval.variants`);
- the lab's :class:`~scaffold_agents.sim.core.SimCore` (physics, firmware,
  wind, the social-force crowd) and its :class:`~scaffold_agents.sim.mocap.MocapSystem`,
  stepped to each event's time, never to a clock;
- each drone link through cflib's packet builders into the emulated firmware
  (:mod:`scaffold_agents.eval.drone_link`);
- every message through :mod:`scaffold_agents.eval.network` with the launcher's
  topology and the requested per-robot delay, jitter and loss.

Time. One simulated clock for everything. Each robot's tracking loop ticks
every ``1 / timing.tracking_rate_hz`` and its planning loop (planning tick,
then status tick, as ``scaffold robot`` does) every ``1 / timing.planning_rate_hz``,
each from a random phase. A planning cycle takes no simulated time to run, but
its plan leaves the robot when the computation would have ended: after the
cycle's measured CPU time (``compute="cpu"``, the default: what it costs on this
machine, not inflated by other jobs sharing the cores), its wall time
(``"wall"``, what a loaded machine would add) or a fixed number of seconds
(``compute=0.005``: then an episode is reproducible to the bit from its seed).
As in ``scaffold robot``, a cycle that overruns its period delays the next one
(no catching up). The tracker switches to a new plan at
the cycle's start rather than ~5 ms later; the new plan agrees with the old one
on its committed part (rule 1), so that changes nothing it flies.

Scoring. Plans and statuses are tapped as they are published, ground truth
is sampled at ``sim.truth_rate_hz`` like the lab's, and the run is scored by
:func:`scaffold_agents.record.report.compute_metrics`, the same function that
writes a real run's ``metrics.json``.
"""

from __future__ import annotations

import random
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scaffold_agents.eval.drone_link import SimDroneLink
from scaffold_agents.eval.network import LinkModel, SimBus, SimNetwork
from scaffold_agents.eval.outcomes import episode_outcomes
from scaffold_agents.eval.variants import planning_for
from scaffold_agents.record.report import compute_metrics
from scaffold_agents.record.run_data import PlanRecord, RunData, StatusSeries, Truth, append_status, plan_record
from scaffold_agents.robot.blocks import build_blocks
from scaffold_agents.robot.node import NodeOptions, RobotNode
from scaffold_agents.robot.runner import (
    Schedule,
    bring_up,
    missions_ended,
    planning_period_s,
    planning_step,
    tracking_period_s,
)
from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.config import Fleet
from scaffold_agents.sim.core import SimCore
from scaffold_agents.sim.lab import IDENTITY_QUATERNION, load_crowd
from scaffold_agents.sim.mocap import MocapSystem
from scaffold_agents.sim.physics import quaternions

T0 = 1_700_000_000.0
SETTLE_S = 0.2  # simulated seconds after the last robot's mission ended
LAB = "lab"
DEFAULT_WIRE_KINDS = frozenset({"plan", "cmd"})


class SimClock:
    """The episode's clock: Unix seconds, moved only by the harness."""

    def __init__(self, t: float) -> None:
        self.t = t

    def now(self) -> float:
        return self.t


@dataclass(frozen=True)
class EpisodeOptions:
    variant: str = "scaffold"
    delay_s: float = 0.0  # per robot link, one way
    jitter_s: float = 0.0
    loss: float = 0.0
    # "links": the launcher's topology (every message to and from a robot crosses its delayed
    # link); "peers": RMADER's protocol (only robot-to-robot plans are late, once end to end).
    delay_scope: str = "links"
    # What a planning cycle costs before its plan leaves: "cpu" (its measured CPU time),
    # "wall" (its measured wall time, which other load on the machine inflates) or seconds.
    compute: str | float = "cpu"
    max_time_s: float | None = None  # simulated seconds; default fleet.timing.mission_timeout_s
    wire_kinds: frozenset[str] = DEFAULT_WIRE_KINDS  # key kinds sent as bytes through wire.encode/decode
    keep_series: bool = False  # keep truth arrays in the result (for figures and the agreement test)
    # The robot processes come up this long after the lab (scaffold launch: ~10 s for the
    # lab, the kernels' preparation and cflib's connection), while the humans already walk;
    # one figure for all, or one per robot id (robots left out start at 0).
    robots_start_s: float | dict[str, float] = 0.0


@dataclass
class EpisodeResult:
    seed: int
    variant: str
    outcome: str  # "completed" | "timeout"
    sim_time_s: float
    wall_time_s: float
    metrics: dict
    path_length_m: dict[str, float]
    plan_compute_ms: list[float] = field(default_factory=list)
    truth: Truth | None = None
    cpu_by_part_s: dict[str, float] = field(default_factory=dict)
    ticks: dict[str, int] = field(default_factory=dict)

    @property
    def collision_free(self) -> bool:
        return all(v == 0 for v in self.metrics["collisions"].values())

    @property
    def success(self) -> bool:
        """Every robot reached its goal, nobody touched anything, and the mission ended."""
        m = self.metrics
        return self.outcome == "completed" and m["robots_at_goal"] == m["robots"] and self.collision_free

    @property
    def success_home(self) -> bool:
        """As :attr:`success`, a robot that landed near its goal (its pad blocked) counting as home."""
        m = self.metrics
        return self.outcome == "completed" and m["outcomes"]["robots_home"] == m["robots"] and self.collision_free

    def summary(self) -> dict:
        m = self.metrics
        ttg = [e["time_to_goal_s"] for e in m["per_robot"].values() if e["time_to_goal_s"] is not None]
        return {
            "seed": self.seed, "variant": self.variant, "outcome": self.outcome, "success": self.success,
            "collision_free": self.collision_free, "collisions": m["collisions"],
            "robots_at_goal": m["robots_at_goal"], "robots": m["robots"],
            "min_sep_robot_robot_m": m["min_sep_robot_robot_m"], "min_sep_robot_human_m": m["min_sep_robot_human_m"],
            "min_clearance_robot_static_m": m["min_clearance_robot_static_m"],
            "time_to_goal_s_mean": float(np.mean(ttg)) if ttg else None,
            "mission_time_s": m["mission_time_s"], "teb_violations": m["teb_violations"],
            "reference_conflicts": m["reference_conflicts"]["episodes"],
            "reference_min_gap_m": m["reference_conflicts"]["min_gap_m"],
            "path_length_m_mean": float(np.mean(list(self.path_length_m.values()))) if self.path_length_m else None,
            "message_age_ms_p99": m["message_age_ms_p99"],
            "message_age_ms_p99_by_source": m["message_age_ms_p99_by_source"],
            "plan_ms_p50": m["plan_ms_p50"], "predict_ms_p50": m["predict_ms_p50"],
            "sim_time_s": round(self.sim_time_s, 3), "wall_time_s": round(self.wall_time_s, 3),
            "cpu_by_part_s": self.cpu_by_part_s, "ticks": self.ticks,
            # docs/metrics.md, "Scenes": stuck time, landings near the goal, why robots timed out.
            "success_home": self.success_home, "robots_home": m["outcomes"]["robots_home"],
            "robots_landed_near_goal": m["outcomes"]["robots_landed_near_goal"],
            "stuck_s": m["outcomes"]["stuck_s"], "stuck_s_by_robot": m["outcomes"]["stuck_s_by_robot"],
            "timeout_causes": m["outcomes"]["timeout_causes"],
        }


class _Recorder:
    """The flight recorder's part the report needs: plans and statuses as published."""

    def __init__(self) -> None:
        self.plans: dict[str, list[PlanRecord]] = defaultdict(list)
        self.statuses: dict[str, StatusSeries] = defaultdict(StatusSeries)
        self.first: float | None = None
        self.last: float | None = None

    def tap(self, endpoint: str, key: str, message, t: float) -> None:
        self.first = t if self.first is None else self.first
        self.last = t
        if isinstance(message, wire.Plan):
            self.plans[message.robot_id].append(plan_record(message, t))
        elif isinstance(message, wire.Status):
            append_status(self.statuses[message.robot_id], message, t)


class _TruthLog:
    """Ground truth at the lab's truth rate, as the arrays the report scores."""

    def __init__(self, fleet: Fleet, core: SimCore) -> None:
        self.core = core
        self.ids = list(core.robot_ids) + list(core.human_ids)
        self.kinds = ["robot"] * len(core.robot_ids) + ["human"] * len(core.human_ids)
        radius = {r.id: r.body_radius_m for r in fleet.robots} | {h.id: h.radius_m for h in fleet.humans}
        self.radii = np.array([radius[i] for i in self.ids])
        self.t: list[float] = []
        self.positions: list[np.ndarray] = []
        self.velocities: list[np.ndarray] = []
        self.motors: list[np.ndarray] = []

    def sample(self, t: float) -> None:
        core, d = self.core, self.core.drones
        self.t.append(t)
        self.positions.append(np.vstack([d.truth.position, core.human_positions(t)]))
        self.velocities.append(np.vstack([d.truth.position_rate, core.human_velocities()]))
        motors = np.zeros(len(self.ids), dtype=bool)
        motors[: len(core.robot_ids)] = d.truth.thrust_n > 0.0
        self.motors.append(motors)

    def truth(self) -> Truth:
        return Truth(t=np.array(self.t), ids=self.ids, kinds=self.kinds, positions=np.array(self.positions),
                     velocities=np.array(self.velocities), radii=self.radii, motors_on=np.array(self.motors))


def _path_lengths(truth: Truth, robot_ids: list[str]) -> dict[str, float]:
    """Distance flown by each robot's true position while its motors were on."""
    out = {}
    for r, rid in enumerate(robot_ids):
        p = truth.positions[:, r]
        on = truth.motors_on[:, r]
        steps = np.linalg.norm(np.diff(p, axis=0), axis=1)
        out[rid] = float(np.sum(steps[on[1:] & on[:-1]]))
    return out


def reference_conflicts(run: RunData, airborne: np.ndarray) -> dict:
    """How often two airborne robots' *reference* boxes overlapped: the safety contract itself.

    Each robot's reference is the plan in force at each truth sample (the latest by
    ``made_at``, as ``metrics.teb_check`` takes it), its box that plan's TEB plus the
    body radius. Rules 1-3 (docs/safety.md) keep these boxes apart at every instant;
    bodies only touch if that fails *and* the tracking errors use up the TEBs, so
    this counts what the age-aware inflation protects even where no body touched.
    ``episodes``: maximal runs of overlapping samples, all pairs; ``min_gap_m``: the
    smallest per-axis gap between two boxes (negative: overlapping).
    """
    from scaffold_agents.record import metrics as m

    truth = run.truth
    assert truth is not None  # the harness always samples the truth
    t = truth.t
    robots = run.fleet.robots
    refs = np.full((t.size, len(robots), 3), np.nan)
    half = np.full((t.size, len(robots), 3), np.nan)
    for r, robot in enumerate(robots):
        plans = run.plans.get(robot.id, [])
        if not plans:
            continue
        index = m.plan_in_force_index(np.array([p.made_at for p in plans]), t)
        for k in np.unique(index[index >= 0]):
            plan = plans[k]
            if plan.state in ("grounded", "estopped"):
                continue
            where = np.flatnonzero(index == k)
            refs[where, r] = m.interpolate_path(plan.times, plan.positions, t[where])
            half[where, r] = plan.teb + plan.body_radius_m
    count, min_gap = 0, None
    for i in range(len(robots)):
        for j in range(i + 1, len(robots)):
            with np.errstate(invalid="ignore"):
                gap = np.max(np.abs(refs[:, i] - refs[:, j]) - half[:, i] - half[:, j], axis=1)
                both = airborne[:, i] & airborne[:, j] & np.isfinite(gap)
                overlap = both & (gap < -1e-6)
            count += int(m.episodes(overlap[:, None])[0])
            if both.any():
                low = float(np.min(gap[both]))
                min_gap = low if min_gap is None else min(min_gap, low)
    return {"episodes": count, "min_gap_m": None if min_gap is None else round(min_gap, 4)}


@dataclass
class _Lab:
    """The simulated lab: physics, firmware and crowd, the mocap sampling them, and the ground truth log."""

    core: SimCore
    mocap: MocapSystem
    truth_log: _TruthLog

    @classmethod
    def build(cls, fleet: Fleet) -> "_Lab":
        core = SimCore(fleet, T0, crowd=load_crowd(fleet))
        mocap = MocapSystem(fleet.mocap, core.rng_mocap, core.robot_ids + core.human_ids, T0)

        def capture(t: float) -> None:
            robot_q = quaternions(core.drones.truth.attitude)
            humans = core.human_positions(t)
            positions = np.vstack([core.drones.truth.position, humans]) if len(humans) else core.drones.truth.position
            quats = np.vstack([robot_q, np.tile(IDENTITY_QUATERNION, (len(humans), 1))]) if len(humans) else robot_q
            mocap.capture(t, positions, quats)

        core.add_sampler(fleet.mocap.rate_hz, capture)
        truth_log = _TruthLog(fleet, core)
        core.add_sampler(fleet.sim.truth_rate_hz, truth_log.sample)
        return cls(core, mocap, truth_log)

    def publish_mocap(self, network: SimNetwork, pose_keys: dict[str, str], t: float) -> None:
        """The mocap frames due by ``t``, one pose per body, onto the network from the lab's endpoint."""
        for frame in self.mocap.due(t):
            positions = frame.positions.tolist()
            orientations = frame.quaternions.tolist()
            velocities = frame.velocities.tolist()
            sequence = frame.sequence.tolist()
            for k, body in enumerate(frame.body_ids):
                pose = wire.Pose(body=body, t=frame.time, position=tuple(positions[k]),
                                 orientation=tuple(orientations[k]), velocity=tuple(velocities[k]),
                                 seq=sequence[k], source="sim")
                network.publish(LAB, pose_keys[body], pose, t)


@dataclass
class _Robot:
    """One robot's node, its bus, and its two loops' schedules (from a random phase after its start)."""

    node: RobotNode
    bus: SimBus
    start_s: float
    tracking: Schedule
    planning: Schedule
    started: bool = False


@dataclass
class _Accounts:
    """Where an episode's CPU went, by part (lab, network, tracking, planning), and how many ticks ran."""

    cost: defaultdict[str, float] = field(default_factory=lambda: defaultdict(float))
    ticks: defaultdict[str, int] = field(default_factory=lambda: defaultdict(int))
    compute_ms: list[float] = field(default_factory=list)  # each search's CPU time
    planner_log: defaultdict[str, list[tuple[float, str, str]]] = field(
        default_factory=lambda: defaultdict(list))  # (t, status, reason) per search, per robot


def _timed_planning(fleet: Fleet, robot_id: str, options: EpisodeOptions, bus: SimBus, accounts: _Accounts):
    """The robot's planning cycle, timed: its plan leaves the bus when the computation would have ended."""
    planning = planning_for(fleet, robot_id, options.variant)
    planner_log = accounts.planner_log[robot_id]

    def timed(inputs):
        t_wall, t_cpu = time.perf_counter(), time.thread_time()
        outputs = planning(inputs)
        if outputs.status != "none":
            planner_log.append((inputs.t_now, outputs.status, outputs.reason))
        spent = {"cpu": time.thread_time() - t_cpu, "wall": time.perf_counter() - t_wall}
        if outputs.plan_ms is not None:
            accounts.compute_ms.append(spent["cpu"] * 1e3)
        bus.send_delay_s = spent[options.compute] if isinstance(options.compute, str) else float(options.compute)
        return outputs

    return timed


def _robots(fleet: Fleet, options: EpisodeOptions, lab: _Lab, network: SimNetwork, clock: SimClock,
            rng: random.Random, accounts: _Accounts) -> list[_Robot]:
    nodes, buses = [], []
    for robot in fleet.robots:
        bus = network.bus(robot.id, clock)
        blocks = build_blocks(fleet, robot.id, planning=_timed_planning(fleet, robot.id, options, bus, accounts))
        nodes.append(RobotNode(fleet, robot.id, clock=clock, bus=bus,
                               link=SimDroneLink(lab.core.firmware(robot.id), clock), blocks=blocks,
                               options=NodeOptions(auto_start=True)))
        buses.append(bus)
    late = options.robots_start_s
    starts = [T0 + (late.get(r.id, 0.0) if isinstance(late, dict) else late) for r in fleet.robots]
    tracking_dt, planning_dt = tracking_period_s(fleet), planning_period_s(fleet)
    # Every robot's tracking phase, then every robot's planning phase: the draws' order fixes an episode.
    tracking = [Schedule(tracking_dt, start + rng.uniform(0.0, tracking_dt)) for start in starts]
    planning = [Schedule(planning_dt, start + rng.uniform(0.0, planning_dt)) for start in starts]
    return [_Robot(*parts) for parts in zip(nodes, buses, starts, tracking, planning)]


def _tick(robot: _Robot, t: float, accounts: _Accounts) -> None:
    """The robot's loops due at ``t``; a planning cycle's compute time delays its plan and its next cycle."""
    node, cost, ticks = robot.node, accounts.cost, accounts.ticks
    if robot.tracking.due(t):
        c = time.thread_time()
        node.tracking_tick()
        cost["tracking"] += time.thread_time() - c
        ticks["tracking"] += 1
        robot.tracking.ticked(t)
    if robot.planning.due(t):
        c = time.thread_time()
        spent = 0.0

        def cycle_done() -> None:  # the plan is out (late by the compute time), the status is not yet
            nonlocal spent
            cost["planning"] += time.thread_time() - c
            ticks["planning"] += 1
            spent, robot.bus.send_delay_s = robot.bus.send_delay_s, 0.0

        planning_step(node, cycle_done)
        robot.planning.ticked(t + spent)


def _fly(fleet: Fleet, options: EpisodeOptions, clock: SimClock, lab: _Lab, network: SimNetwork,
         robots: list[_Robot], accounts: _Accounts) -> str:
    """Step every event in time order until every mission has ended ("completed") or time is up ("timeout")."""
    pose_keys = {body: keys.mocap(fleet.name, body) for body in lab.mocap.body_ids}
    max_time = options.max_time_s if options.max_time_s is not None else fleet.timing.mission_timeout_s
    end, done_check, last_start = T0 + max_time, T0, max(r.start_s for r in robots)
    cost = accounts.cost
    while True:
        t = min(min(r.tracking.next_s for r in robots), min(r.planning.next_s for r in robots),
                network.next_due, lab.mocap.next_delivery)
        if t > end:
            return "timeout"
        c0 = time.thread_time()
        lab.core.advance(t)
        clock.t = t
        for robot in robots:
            if not robot.started and t >= robot.start_s:  # as scaffold robot: subscribe, first status, connect
                robot.started = True
                bring_up(robot.node)
        lab.publish_mocap(network, pose_keys, t)
        c1 = time.thread_time()
        for action in network.pop_due(t):
            action()
        c2 = time.thread_time()
        cost["lab"] += c1 - c0
        cost["network"] += c2 - c1
        for robot in robots:
            _tick(robot, t, accounts)
        if t >= done_check:
            done_check = t + 0.1
            if all(r.started for r in robots) and missions_ended(r.node for r in robots) and t > last_start + 1.0:
                # Let the last commands take effect (a landed drone's motors cut) before the truth ends.
                lab.core.advance(t + SETTLE_S)
                return "completed"


def _score(fleet: Fleet, seed: int, options: EpisodeOptions, lab: _Lab, network: SimNetwork, recorder: _Recorder,
           robots: list[_Robot], accounts: _Accounts, outcome: str, sim_end: float, started: float) -> EpisodeResult:
    truth = lab.truth_log.truth()
    run = RunData(
        fleet=fleet, log_path=Path("<fast-time harness>"), truth=truth, plans=dict(recorder.plans),
        statuses=dict(recorder.statuses), poses={}, liveliness=[], recorder_stats=None,
        message_counts=dict(network.sent), first_log_time=T0, last_log_time=sim_end, truncated=False,
        problem="", unreadable=0,
    )
    metrics, score = compute_metrics(run)
    metrics["outcome"] = outcome
    metrics["reference_conflicts"] = reference_conflicts(run, score.airborne)
    metrics["outcomes"] = episode_outcomes(run, score, metrics, accounts.planner_log, outcome)
    metrics["rejected_messages"] = {r.node.robot.id: r.bus.rejections.snapshot() for r in robots}
    return EpisodeResult(
        seed=seed, variant=options.variant, outcome=outcome, sim_time_s=sim_end - T0,
        wall_time_s=time.perf_counter() - started, metrics=metrics,
        path_length_m=_path_lengths(truth, [r.id for r in fleet.robots]),
        plan_compute_ms=accounts.compute_ms, truth=truth if options.keep_series else None,
        cpu_by_part_s={k: round(v, 3) for k, v in accounts.cost.items()}, ticks=dict(accounts.ticks),
    )


def run_episode(fleet: Fleet, seed: int, options: EpisodeOptions = EpisodeOptions()) -> EpisodeResult:
    """Fly ``fleet`` once in simulated time; ``seed`` draws the network, the loop phases and (via the
    fleet's ``sim.seed``) the lab's randomness."""
    started = time.perf_counter()
    rng = random.Random(seed)
    clock = SimClock(T0)
    lab = _Lab.build(fleet)
    link = LinkModel(options.delay_s, options.jitter_s, options.loss)
    network = SimNetwork({r.id: link for r in fleet.robots}, seed=rng.getrandbits(32),
                         wire_kinds=options.wire_kinds, scope=options.delay_scope)
    recorder = _Recorder()
    network.taps.append(recorder.tap)
    accounts = _Accounts()
    robots = _robots(fleet, options, lab, network, clock, rng, accounts)
    outcome = _fly(fleet, options, clock, lab, network, robots, accounts)
    for robot in robots:
        robot.node.status_tick(force=True)
    return _score(fleet, seed, options, lab, network, recorder, robots, accounts, outcome, clock.t, started)
