"""A recorded run as arrays: ground truth, plans, statuses and human poses, from the MCAP log.

Every logged body is decoded back through the wire models (the log holds only
messages that passed validation when recorded, and re-validating keeps a
hand-edited or foreign file from feeding the report garbage); a record that
does not validate is counted in ``RunData.unreadable`` and skipped.
"""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scaffold_agents.errors import UserError
from scaffold_agents.record.mcap_log import (
    FOXGLOVE_SCHEMA_PREFIX,
    LIVELINESS_SCHEMA_NAME,
    LOG_NAME,
    STATS_TOPIC,
    LogContents,
    LogRecord,
    read_log,
)
from scaffold_agents.record.recorder import FLEET_COPY_NAME
from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.config import Fleet, load_fleet, parse_fleet


@dataclass
class Truth:
    """Ground truth sampled at the lab's times ``t`` (T,), bodies in ``ids`` order."""

    t: np.ndarray
    ids: list[str]
    kinds: list[str]
    positions: np.ndarray  # (T, N, 3), NaN where a body was not in a sample
    velocities: np.ndarray  # (T, N, 3)
    radii: np.ndarray  # (N,)
    motors_on: np.ndarray  # (T, N) bool

    def of_kind(self, kind: str) -> list[int]:
        return [i for i, k in enumerate(self.kinds) if k == kind]


@dataclass(frozen=True)
class PlanRecord:
    robot_id: str
    seq: int
    made_at: float
    received_at: float
    committed_until: float
    times: np.ndarray
    positions: np.ndarray
    teb: np.ndarray  # (3,)
    body_radius_m: float
    state: str
    goal: tuple[float, float, float]


@dataclass
class StatusSeries:
    """One robot's statuses in receive order."""

    t: list[float] = field(default_factory=list)
    received_at: list[float] = field(default_factory=list)
    mode: list[str] = field(default_factory=list)
    goal_reached: list[bool] = field(default_factory=list)
    plan_ms: list[float] = field(default_factory=list)
    predict_ms: list[float] = field(default_factory=list)
    replan_hz: list[float] = field(default_factory=list)
    tracking_period_p99_ms: list[float] = field(default_factory=list)
    tracking_period_max_ms: list[float] = field(default_factory=list)
    teb_violations: list[int] = field(default_factory=list)
    message_ages_ms: list[dict[str, float]] = field(default_factory=list)
    human_beta: list[dict[str, float]] = field(default_factory=list)
    rejected: list[dict[str, int]] = field(default_factory=list)
    plan_failures: list[int] = field(default_factory=list)


@dataclass
class RunData:
    fleet: Fleet
    log_path: Path
    truth: Truth | None
    plans: dict[str, list[PlanRecord]]  # robot id -> plans sorted by made_at
    statuses: dict[str, StatusSeries]
    # body -> (t (K,), positions (K, 3)) in capture order; the robots' own poses are not kept
    poses: dict[str, tuple[np.ndarray, np.ndarray]]
    liveliness: list[tuple[float, str, bool]]  # (receive time, robot id, alive)
    recorder_stats: dict | None
    message_counts: dict[str, int]
    first_log_time: float | None
    last_log_time: float | None
    truncated: bool
    problem: str
    unreadable: int


def _load_fleet(run_dir: Path, contents: LogContents | None) -> Fleet:
    copy = run_dir / FLEET_COPY_NAME
    if copy.exists():
        return load_fleet(copy)
    if contents is not None and contents.attachments and FLEET_COPY_NAME in contents.attachments:
        return parse_fleet(contents.attachments[FLEET_COPY_NAME].decode(), f"{LOG_NAME}:{FLEET_COPY_NAME}")
    raise UserError(f"{run_dir}: no {FLEET_COPY_NAME} and no fleet file attached to the log")


def _stack_truth(samples: list[wire.Truth]) -> Truth | None:
    if not samples:
        return None
    samples.sort(key=lambda m: m.t)
    order: dict[str, int] = {}
    kinds: list[str] = []
    radii: list[float] = []
    for sample in samples:
        for body, kind, radius in zip(sample.ids, sample.kinds, sample.radii):
            if body not in order:
                order[body] = len(order)
                kinds.append(kind)
                radii.append(float(radius))
    count, n = len(samples), len(order)
    positions = np.full((count, n, 3), np.nan)
    velocities = np.full((count, n, 3), np.nan)
    motors = np.zeros((count, n), dtype=bool)
    cache: dict[tuple[str, ...], np.ndarray] = {}
    for k, sample in enumerate(samples):
        ids = tuple(sample.ids)
        columns = cache.get(ids)
        if columns is None:
            columns = cache[ids] = np.array([order[i] for i in ids], dtype=int)
        positions[k, columns] = sample.positions
        velocities[k, columns] = sample.velocities
        motors[k, columns] = sample.motors_on
    return Truth(t=np.array([s.t for s in samples]), ids=list(order), kinds=kinds, positions=positions,
                 velocities=velocities, radii=np.array(radii), motors_on=motors)


def plan_record(message: wire.Plan, received_at: float) -> PlanRecord:
    """A received plan as the report keeps it."""
    return PlanRecord(
        robot_id=message.robot_id, seq=message.seq, made_at=message.made_at, received_at=received_at,
        committed_until=message.committed_until, times=np.asarray(message.times),
        positions=np.asarray(message.positions), teb=np.array(message.teb_m), body_radius_m=message.body_radius_m,
        state=message.state, goal=message.goal)


def append_status(series: StatusSeries, message: wire.Status, received_at: float) -> None:
    """Add a received status to a robot's series."""
    series.t.append(message.t)
    series.received_at.append(received_at)
    series.mode.append(message.mode)
    series.goal_reached.append(message.goal_reached)
    series.plan_ms.append(message.plan_ms)
    series.predict_ms.append(message.predict_ms)
    series.replan_hz.append(message.replan_hz)
    series.tracking_period_p99_ms.append(message.tracking_period_p99_ms)
    series.tracking_period_max_ms.append(message.tracking_period_max_ms)
    series.teb_violations.append(message.teb_violations)
    series.message_ages_ms.append(dict(message.message_ages_ms))
    series.human_beta.append(dict(message.human_beta))
    series.rejected.append(dict(message.rejected))
    series.plan_failures.append(message.plan_failures)


def decode_record(record: LogRecord) -> object | None:
    """The wire message a log record holds, re-validated; None when it does not validate."""
    try:
        parsed = keys.parse(record.topic)
        cls = parsed.message_type
        if cls is None:
            raise ValueError(f"no message type for {record.topic}")
        return cls.model_validate(json.loads(record.data))
    except Exception:
        return None


@dataclass
class _Reading:
    """What :func:`load_run` has gathered from the log so far."""

    skip_topics: set[str]
    truth_samples: list[wire.Truth] = field(default_factory=list)
    plans: dict[str, list[PlanRecord]] = field(default_factory=lambda: defaultdict(list))
    statuses: dict[str, StatusSeries] = field(default_factory=lambda: defaultdict(StatusSeries))
    poses: dict[str, list[tuple[float, tuple]]] = field(default_factory=lambda: defaultdict(list))
    liveliness: list[tuple[float, str, bool]] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=lambda: defaultdict(int))
    stats: dict | None = None
    unreadable: int = 0
    first: float | None = None
    last: float | None = None

    def add(self, record: LogRecord) -> None:
        self.first = record.log_time if self.first is None else min(self.first, record.log_time)
        self.last = record.log_time if self.last is None else max(self.last, record.log_time)
        self.counts[record.schema_name] += 1
        if record.topic == STATS_TOPIC:
            self.stats = json.loads(record.data)
        elif record.topic in self.skip_topics or record.schema_name.startswith(FOXGLOVE_SCHEMA_PREFIX):
            pass  # Foxglove's scene is drawn from the wire messages beside it: nothing new to load
        elif record.schema_name == LIVELINESS_SCHEMA_NAME:
            body = json.loads(record.data)
            self.liveliness.append((record.log_time, body["robot_id"], bool(body["alive"])))
        else:
            self._add_message(decode_record(record), record.log_time)

    def _add_message(self, message: object | None, received_at: float) -> None:
        if message is None:
            self.unreadable += 1
        elif isinstance(message, wire.Truth):
            self.truth_samples.append(message)
        elif isinstance(message, wire.Plan):
            self.plans[message.robot_id].append(plan_record(message, received_at))
        elif isinstance(message, wire.Status):
            append_status(self.statuses[message.robot_id], message, received_at)
        elif isinstance(message, wire.Pose):
            self.poses[message.body].append((message.t, message.position))

    def pose_arrays(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        out = {}
        for body, samples in self.poses.items():
            samples.sort(key=lambda s: s[0])
            out[body] = (np.array([s[0] for s in samples]), np.array([s[1] for s in samples], dtype=float))
        return out


def load_run(run_dir: str | Path) -> RunData:
    """Read ``run_dir/log.mcap`` (and ``fleet.toml``) into arrays."""
    run_dir = Path(run_dir)
    log_path = run_dir / LOG_NAME
    if not log_path.exists():
        raise UserError(f"{run_dir}: no flight log {LOG_NAME} (is this a run folder?)")
    contents = LogContents()
    # Only the humans' poses feed the report (the prediction snapshot): skip decoding the rest.
    known = _load_fleet(run_dir, None) if (run_dir / FLEET_COPY_NAME).exists() else None
    reading = _Reading(skip_topics=set() if known is None else {keys.mocap(known.name, r.id) for r in known.robots})
    for record in read_log(log_path, contents=contents):
        reading.add(record)
    fleet = known if known is not None else _load_fleet(run_dir, contents)
    for robot_plans in reading.plans.values():
        robot_plans.sort(key=lambda p: (p.made_at, p.seq))
    return RunData(
        fleet=fleet, log_path=log_path, truth=_stack_truth(reading.truth_samples), plans=dict(reading.plans),
        statuses=dict(reading.statuses), poses=reading.pose_arrays(), liveliness=reading.liveliness,
        recorder_stats=reading.stats, message_counts=dict(reading.counts), first_log_time=reading.first,
        last_log_time=reading.last, truncated=contents.truncated, problem=contents.problem,
        unreadable=reading.unreadable,
    )
