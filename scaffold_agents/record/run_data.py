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
from scaffold_agents.record.mcap_log import LIVELINESS_SCHEMA_NAME, LOG_NAME, STATS_TOPIC, LogContents, read_log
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


def load_run(run_dir: str | Path) -> RunData:
    """Read ``run_dir/log.mcap`` (and ``fleet.toml``) into arrays."""
    run_dir = Path(run_dir)
    log_path = run_dir / LOG_NAME
    if not log_path.exists():
        raise UserError(f"{run_dir}: no flight log {LOG_NAME} (is this a run folder?)")
    contents = LogContents()
    truth_samples: list[wire.Truth] = []
    plans: dict[str, list[PlanRecord]] = defaultdict(list)
    statuses: dict[str, StatusSeries] = defaultdict(StatusSeries)
    poses: dict[str, list[tuple[float, tuple]]] = defaultdict(list)
    liveliness: list[tuple[float, str, bool]] = []
    counts: dict[str, int] = defaultdict(int)
    stats = None
    unreadable = 0
    first = last = None
    # Only the humans' poses feed the report (the prediction snapshot): skip decoding the rest.
    known = _load_fleet(run_dir, None) if (run_dir / FLEET_COPY_NAME).exists() else None
    skip_poses = None if known is None else {
        keys.mocap(known.name, r.id) for r in known.robots}
    for record in read_log(log_path, contents=contents):
        first = record.log_time if first is None else min(first, record.log_time)
        last = record.log_time if last is None else max(last, record.log_time)
        counts[record.schema_name] += 1
        if record.topic == STATS_TOPIC:
            stats = json.loads(record.data)
            continue
        if skip_poses is not None and record.topic in skip_poses:
            continue
        if record.schema_name == LIVELINESS_SCHEMA_NAME:
            body = json.loads(record.data)
            liveliness.append((record.log_time, body["robot_id"], bool(body["alive"])))
            continue
        try:
            parsed = keys.parse(record.topic)
            cls = parsed.message_type
            if cls is None:
                raise ValueError(f"no message type for {record.topic}")
            message = cls.model_validate(json.loads(record.data))
        except Exception:
            unreadable += 1
            continue
        if isinstance(message, wire.Truth):
            truth_samples.append(message)
        elif isinstance(message, wire.Plan):
            plans[message.robot_id].append(PlanRecord(
                robot_id=message.robot_id, seq=message.seq, made_at=message.made_at,
                received_at=record.log_time, committed_until=message.committed_until,
                times=np.asarray(message.times), positions=np.asarray(message.positions),
                teb=np.array(message.teb_m), body_radius_m=message.body_radius_m, state=message.state,
                goal=message.goal))
        elif isinstance(message, wire.Status):
            series = statuses[message.robot_id]
            series.t.append(message.t)
            series.received_at.append(record.log_time)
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
        elif isinstance(message, wire.Pose):
            poses[message.body].append((message.t, message.position))
    fleet = known if known is not None else _load_fleet(run_dir, contents)
    for robot_plans in plans.values():
        robot_plans.sort(key=lambda p: (p.made_at, p.seq))
    pose_arrays = {}
    for body, samples in poses.items():
        samples.sort(key=lambda s: s[0])
        pose_arrays[body] = (np.array([s[0] for s in samples]), np.array([s[1] for s in samples], dtype=float))
    return RunData(
        fleet=fleet, log_path=log_path, truth=_stack_truth(truth_samples), plans=dict(plans),
        statuses=dict(statuses), poses=pose_arrays, liveliness=liveliness, recorder_stats=stats,
        message_counts=dict(counts), first_log_time=first, last_log_time=last,
        truncated=contents.truncated, problem=contents.problem, unreadable=unreadable,
    )
