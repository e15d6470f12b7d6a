"""``metrics.json`` and figures of one run (definitions: docs/metrics.md).

:func:`compute_metrics` scores a loaded run; :func:`write_report` loads
``RUN_DIR``, writes ``metrics.json`` and the PNG figures, and returns the
metrics. Ground truth (``wire.Truth`` from the lab) decides collisions,
separations, TEB violations, arrivals and mission time; the robots' own
``Status`` messages give latencies, replanning rates, message ages and beta.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from scaffold_agents.record import metrics as m
from scaffold_agents.record.run_data import RunData, load_run

METRICS_NAME = "metrics.json"
# A robot is grounded while its centre is within this of the lowest height it was ever seen at.
GROUND_CLEARANCE_M = 0.05
AIRBORNE_MODES = ("taking_off", "flying", "holding", "landing")


def _round(value: float | None, digits: int = 4) -> float | None:
    if value is None or not math.isfinite(value):
        return None
    return round(float(value), digits)


class RunScore:
    """Per-robot ground-truth series derived once and shared by metrics and figures."""

    def __init__(self, run: RunData) -> None:
        self.run = run
        fleet = run.fleet
        truth = run.truth
        self.robot_ids = [r.id for r in fleet.robots]
        self.human_ids = [h.id for h in fleet.humans]
        if truth is None:
            self.t = np.zeros(0)
            self.robot_pos = np.zeros((0, len(self.robot_ids), 3))
            self.human_pos = np.zeros((0, 0, 3))
            self.robot_radii = np.array([r.body_radius_m for r in fleet.robots])
            self.human_radii = np.zeros(0)
            self.motors = np.zeros((0, len(self.robot_ids)), dtype=bool)
            self.truth_human_ids: list[str] = []
        else:
            self.t = truth.t
            index = {body: i for i, body in enumerate(truth.ids)}
            robot_cols = [index.get(rid) for rid in self.robot_ids]
            self.robot_pos = np.stack([truth.positions[:, c] if c is not None else np.full((truth.t.size, 3), np.nan)
                                       for c in robot_cols], axis=1) if robot_cols else np.zeros((truth.t.size, 0, 3))
            fleet_radius = {r.id: r.body_radius_m for r in fleet.robots}
            self.robot_radii = np.array([truth.radii[c] if c is not None else fleet_radius[rid]
                                         for rid, c in zip(self.robot_ids, robot_cols)])
            self.motors = np.stack([truth.motors_on[:, c] if c is not None else np.zeros(truth.t.size, bool)
                                    for c in robot_cols], axis=1) if robot_cols else np.zeros((truth.t.size, 0), bool)
            humans = truth.of_kind("human")
            self.truth_human_ids = [truth.ids[i] for i in humans]
            self.human_pos = truth.positions[:, humans] if humans else np.zeros((truth.t.size, 0, 3))
            self.human_radii = truth.radii[humans] if humans else np.zeros(0)
        with np.errstate(invalid="ignore"):
            self.rest_z = np.array([np.nanmin(self.robot_pos[:, r, 2]) if np.isfinite(self.robot_pos[:, r, 2]).any()
                                    else fleet.arena.min[2] for r in range(len(self.robot_ids))])
            self.airborne = self.motors & (self.robot_pos[..., 2] > self.rest_z[None, :] + GROUND_CLEARANCE_M)
        self.series: dict[str, np.ndarray] = {}
        self.contact_points: dict[str, list[np.ndarray]] = {}


def goal_on_floor(score: RunScore, r: int) -> bool:
    """Robot ``r``'s goal is on the floor ("land there"): within the ground clearance of its resting height."""
    return bool(score.run.fleet.robots[r].goal[2] <= score.rest_z[r] + GROUND_CLEARANCE_M)


def _arrival(score: RunScore, r: int) -> dict:
    """Takeoff, arrival at goal and landing of robot ``r`` from ground truth (docs/metrics.md)."""
    run = score.run
    robot = run.fleet.robots[r]
    t, pos, airborne = score.t, score.robot_pos[:, r], score.airborne[:, r]
    plans = run.plans.get(robot.id, [])
    teb = plans[-1].teb if plans else np.zeros(3)
    tolerance = run.fleet.planner.goal_tolerance_m
    goal = np.array(robot.goal)
    out = {"takeoff_t": None, "arrival_t": None, "landed_t": None,
           "radius_m": float(tolerance + max(teb[0], teb[1]))}
    if t.size == 0:
        return out
    flying = np.flatnonzero(airborne)
    if flying.size:
        out["takeoff_t"] = float(t[flying[0]])
    horizontal = np.linalg.norm(pos[:, :2] - goal[:2], axis=1)
    with np.errstate(invalid="ignore"):
        near = horizontal <= tolerance + max(teb[0], teb[1])
        if not goal_on_floor(score, r):  # a goal in the air: the height counts too
            near &= np.abs(pos[:, 2] - goal[2]) <= tolerance + teb[2]
    if flying.size:
        near &= t >= t[flying[0]]
    hits = np.flatnonzero(near)
    if hits.size:
        first = hits[0]
        out["arrival_t"] = float(t[first])
        after = np.flatnonzero(near[first:] & ~airborne[first:] & ~score.motors[first:, r])
        if after.size:
            out["landed_t"] = float(t[first + after[0]])
    return out


def landed_near_goal(score: RunScore, r: int, arrival: dict) -> bool:
    """Robot ``r`` took off and is down next to its goal: within the fleet's landing radius of it, not on it.

    That is where a robot lands when a person stands on its pad (docs/safety.md); it is
    counted apart from arrivals. "Down": on the floor with its motors off at the last sample.
    "Within": the landing radius plus the arrival radius, the same allowance a goal has (a
    spot the robot picks on the landing radius itself is reached to within its tracking error).
    "Not on it": farther than the arrival radius. A robot may have passed over its pad (an
    arrival) before the pad was blocked and it landed beside it (plaza seed 0 at 300 ms).
    """
    if arrival["takeoff_t"] is None or score.t.size == 0:
        return False
    robot = score.run.fleet.robots[r]
    last = score.robot_pos[-1, r]
    if not np.isfinite(last).all() or score.airborne[-1, r] or score.motors[-1, r]:
        return False
    off = float(np.hypot(last[0] - robot.goal[0], last[1] - robot.goal[1]))
    return arrival["radius_m"] < off <= score.run.fleet.planner.landing_radius_m + arrival["radius_m"]


def _replanning(plans: list, arrival: dict, period_s: float) -> dict:
    """The planning rate as the plans show it, from take-off to arrival.

    ``replan_hz_mean``: plans published per second over that span (the loop's long-run
    rate, which a windowed estimate like ``Status.replan_hz`` scatters around by the
    wake-up jitter of its end points); ``planning_cycles_missed``: gaps between
    consecutive plans longer than 1.5 periods, each counted as the cycles it skipped.
    """
    start, end = arrival["takeoff_t"], arrival["arrival_t"]
    made = sorted(p.made_at for p in plans)
    times = [t for t in made if start is not None and start <= t <= (end if end is not None else made[-1])]
    if len(times) < 2 or times[-1] <= times[0]:
        return {"replan_hz_mean": None, "planning_cycles_missed": None}
    gaps = [b - a for a, b in zip(times, times[1:])]
    missed = sum(int(round(g / period_s)) - 1 for g in gaps if g > 1.5 * period_s)
    return {"replan_hz_mean": _round((len(times) - 1) / (times[-1] - times[0]), 3),
            "planning_cycles_missed": missed}


def _score_contacts(score: RunScore) -> tuple[dict, dict, dict]:
    """Robot-robot, robot-human and robot-static contacts and separations; fills the score's series."""
    fleet = score.run.fleet
    boxes = [(o.min, o.max) for o in fleet.obstacles]
    rr = m.robot_robot(score.robot_pos, score.robot_radii)
    rh = m.robot_human(score.robot_pos, score.robot_radii, score.human_pos, score.human_radii,
                       fleet.safety.human_height_m)
    rs = m.robot_static(score.robot_pos, score.robot_radii, boxes)
    score.series = {"robot_robot": rr["series"], "robot_human": rh["series"], "robot_static": rs["series"]}
    score.contact_points = {
        "robot_robot": [score.robot_pos[k, i, :2] for k, i, _ in rr["onsets"]],
        "robot_human": [score.robot_pos[k, r, :2] for k, r, _ in rh["onsets"]],
        "robot_static": [score.robot_pos[k, r, :2] for k, r, _ in rs["onsets"]],
    }
    return rr, rh, rs


def _status_figures(status) -> dict:
    """A robot's latencies and rates from its own statuses (the rates while in mode ``flying``)."""
    flying = [i for i, mode in enumerate(status.mode) if mode == "flying"]
    hz = [status.replan_hz[i] for i in flying]
    periods = [status.tracking_period_p99_ms[i] for i in flying if status.tracking_period_p99_ms[i] > 0]
    return {
        "plan_ms_p50": _round(m.percentile([v for v in status.plan_ms if v > 0], 50), 3),
        "plan_ms_p99": _round(m.percentile([v for v in status.plan_ms if v > 0], 99), 3),
        "predict_ms_p50": _round(m.percentile([v for v in status.predict_ms if v > 0], 50), 3),
        "predict_ms_p99": _round(m.percentile([v for v in status.predict_ms if v > 0], 99), 3),
        "replan_hz_min": _round(min(hz), 3) if hz else None,
        "replan_hz_p50": _round(m.percentile(hz, 50), 3),
        "tracking_period_p99_ms_max": _round(max(periods), 3) if periods else None,
        "tracking_period_max_ms": _round(max((status.tracking_period_max_ms[i] for i in flying),
                                             default=0.0), 3) if flying else None,
        "plan_failures": status.plan_failures[-1] if status.plan_failures else 0,
        "rejected": status.rejected[-1] if status.rejected else {},
    }


def _robot_entry(score: RunScore, r: int) -> tuple[dict, dict, int]:
    """Robot ``r``'s ``per_robot`` entry, its arrival (:func:`_arrival`) and its TEB violations."""
    run = score.run
    robot = run.fleet.robots[r]
    plans = run.plans.get(robot.id, [])
    teb = m.teb_check(score.t, score.robot_pos[:, r], score.airborne[:, r], plans)
    arrival = _arrival(score, r)
    status = run.statuses.get(robot.id)
    entry: dict = {
        "at_goal": arrival["arrival_t"] is not None,
        "arrival_radius_m": float(arrival["radius_m"]),
        "landed_near_goal": landed_near_goal(score, r, arrival),
        "reported_goal_reached": bool(status and any(status.goal_reached)),
        "final_mode": status.mode[-1] if status and status.mode else None,
        "takeoff_t": arrival["takeoff_t"], "arrival_t": arrival["arrival_t"], "landed_t": arrival["landed_t"],
        "time_to_goal_s": _round(arrival["arrival_t"] - arrival["takeoff_t"], 3)
        if arrival["arrival_t"] is not None and arrival["takeoff_t"] is not None else None,
        "teb_violations": teb["violations"],
        "teb_violation_spans": [[_round(a, 3), _round(b, 3)] for a, b in teb["spans"]],
        "teb_checked_s": _round(teb["checked_s"], 3),
        "teb_max_excess_m": _round(teb["max_excess_m"]),
        "teb_max_error_ratio": _round(teb["max_error_ratio"]),
        "teb_violations_reported": status.teb_violations[-1] if status and status.teb_violations else None,
        "plans": len(plans),
        **_replanning(plans, arrival, 1.0 / run.fleet.timing.planning_rate_hz),
    }
    if status:
        entry.update(_status_figures(status))
    return entry, arrival, teb["violations"]


def _add_collision_partners(score: RunScore, per_robot: dict[str, dict], rr: dict, rh: dict, rs: dict) -> None:
    """``collisions_with``: per robot, the bodies it touched and in how many contacts."""
    ids = score.robot_ids
    for (i, j), n in rr["pairs"].items():
        per_robot[ids[i]].setdefault("collisions_with", {})[ids[j]] = n
        per_robot[ids[j]].setdefault("collisions_with", {})[ids[i]] = n
    for (r, h), n in rh["pairs"].items():
        per_robot[ids[r]].setdefault("collisions_with", {})[score.truth_human_ids[h]] = n
    for (r, b), n in rs["pairs"].items():
        per_robot[ids[r]].setdefault("collisions_with", {})[score.run.fleet.obstacles[b].name] = n


def _mission_times(score: RunScore, arrivals: list[dict], notes: list[str]) -> tuple[float | None, float | None]:
    """(first take-off to last arrival, first take-off to last landing); null unless every robot arrived."""
    takeoffs = [a["takeoff_t"] for a in arrivals if a["takeoff_t"] is not None]
    reached = [a["arrival_t"] for a in arrivals]
    landed = [a["landed_t"] for a in arrivals]
    all_arrived = bool(arrivals) and all(t is not None for t in reached)
    mission_start = min(takeoffs) if takeoffs else None
    mission_time = max(reached) - mission_start if all_arrived and mission_start is not None else None
    mission_landed = (max(landed) - mission_start if all_arrived and mission_start is not None
                      and all(t is not None for t in landed) else None)
    if not all_arrived and score.run.truth is not None:
        missing = [rid for rid, a in zip(score.robot_ids, arrivals) if a["arrival_t"] is None]
        notes.append(f"not every robot reached its goal ({', '.join(missing)}): mission_time_s is null")
    return mission_time, mission_landed


def _fleet_status_figures(run: RunData, per_robot: dict[str, dict], notes: list[str]) -> dict:
    """Latencies, rates and message ages over every robot's statuses (docs/metrics.md)."""
    plan_ms, predict_ms, ages = [], [], []
    ages_by_source: dict[str, list[float]] = {}
    hz_min = []
    for rid, status in run.statuses.items():
        plan_ms += [v for v in status.plan_ms if v > 0]
        predict_ms += [v for v in status.predict_ms if v > 0]
        for mode, sample in zip(status.mode, status.message_ages_ms):
            if mode in AIRBORNE_MODES:
                for source, age in sample.items():
                    ages.append(age)
                    ages_by_source.setdefault(source, []).append(age)
        if rid in per_robot and per_robot[rid].get("replan_hz_min") is not None:
            hz_min.append(per_robot[rid]["replan_hz_min"])
    if len(hz_min) < len(run.fleet.robots):
        notes.append("replan_hz_min covers only robots that reported statuses while flying "
                     f"({len(hz_min)} of {len(run.fleet.robots)})")
    entries = per_robot.values()
    return {
        "plan_ms_p50": _round(m.percentile(plan_ms, 50), 3),
        "plan_ms_p99": _round(m.percentile(plan_ms, 99), 3),
        "predict_ms_p50": _round(m.percentile(predict_ms, 50), 3),
        "predict_ms_p99": _round(m.percentile(predict_ms, 99), 3),
        "replan_hz_min": _round(min(hz_min), 3) if hz_min else None,
        "replan_hz_mean_min": _round(min((e["replan_hz_mean"] for e in entries
                                          if e.get("replan_hz_mean") is not None), default=None), 3),
        "planning_cycles_missed": sum(e.get("planning_cycles_missed") or 0 for e in entries),
        "tracking_period_ms_nominal": _round(1e3 / run.fleet.timing.tracking_rate_hz, 3),
        "tracking_period_p99_ms_max": _round(max(
            (e["tracking_period_p99_ms_max"] for e in entries if e.get("tracking_period_p99_ms_max")),
            default=0.0) or None, 3),
        "tracking_period_max_ms": _round(max(
            (e["tracking_period_max_ms"] for e in entries if e.get("tracking_period_max_ms")),
            default=0.0) or None, 3),
        "message_age_ms_p50": _round(m.percentile(ages, 50), 3),
        "message_age_ms_p99": _round(m.percentile(ages, 99), 3),
        "message_age_ms_p99_by_source": {k: _round(m.percentile(v, 99), 3) for k, v in sorted(ages_by_source.items())},
    }


def _recorder_figures(run: RunData, score: RunScore) -> dict:
    """The rejected messages and the recorder's own account."""
    duration = (run.last_log_time - run.first_log_time) \
        if run.first_log_time is not None and run.last_log_time is not None else 0.0
    return {
        "rejected_messages": (run.recorder_stats or {}).get("rejected", {}),
        "recorder": {
            "messages": sum(run.message_counts.values()),
            "dropped": (run.recorder_stats or {}).get("dropped", 0),
            "cpu_s": (run.recorder_stats or {}).get("cpu_s"),
            "log_duration_s": _round(duration, 3),
            "truth_samples": int(score.t.size),
            "log_truncated": run.truncated,
            "unreadable_records": run.unreadable,
        },
    }


def compute_metrics(run: RunData) -> tuple[dict, RunScore]:
    """Score a loaded run: ``metrics.json``'s contents (docs/metrics.md) and the series the figures draw."""
    fleet = run.fleet
    score = RunScore(run)
    notes: list[str] = []
    if run.truth is None:
        notes.append("no ground truth (wire.Truth) in the log: collisions, separations, TEB violations, "
                     "arrivals and mission time could not be scored")
    if run.truncated:
        notes.append(f"the log is cut short ({run.problem}); scored what it holds")
    rr, rh, rs = _score_contacts(score)
    per_robot: dict[str, dict] = {}
    arrivals = []
    teb_counts = []
    for r, robot in enumerate(fleet.robots):
        per_robot[robot.id], arrival, violations = _robot_entry(score, r)
        arrivals.append(arrival)
        teb_counts.append(violations)
    teb_total: int | None = sum(teb_counts)
    _add_collision_partners(score, per_robot, rr, rh, rs)
    mission_time, mission_landed = _mission_times(score, arrivals, notes)
    status_figures = _fleet_status_figures(run, per_robot, notes)
    collisions = {"robot_robot": rr["contacts"], "robot_human": rh["contacts"], "robot_static": rs["contacts"]}
    if run.truth is None:
        # Nothing was scored: say so rather than report zeros.
        collisions = {kind: None for kind in collisions}
        teb_total = None
    elif fleet.humans and not score.truth_human_ids:
        collisions["robot_human"] = None
        notes.append("the fleet has humans but the ground truth has none: robot-human contacts were not scored")
    metrics = {
        "robots": len(fleet.robots),
        "robots_at_goal": sum(1 for a in arrivals if a["arrival_t"] is not None),
        # Landed next to a pad a person blocked, within planner.landing_radius_m: not an arrival.
        "robots_landed_near_goal": sum(1 for e in per_robot.values() if e["landed_near_goal"]),
        "robots_reporting_goal": sum(1 for e in per_robot.values() if e["reported_goal_reached"]),
        "collisions": collisions,
        "min_sep_robot_robot_m": _round(rr["min_distance_m"]),
        "min_sep_robot_human_m": _round(rh["min_distance_m"]),
        "min_clearance_robot_robot_m": _round(rr["min_clearance_m"]),
        "min_clearance_robot_human_m": _round(rh["min_clearance_m"]),
        "min_clearance_robot_static_m": _round(rs["min_clearance_m"]),
        "teb_violations": teb_total,
        "mission_time_s": _round(mission_time, 3),
        "mission_time_with_landing_s": _round(mission_landed, 3),
        **status_figures,
        **_recorder_figures(run, score),
        "per_robot": per_robot,
        "notes": notes,
    }
    return metrics, score


def _add_launch(run_dir: Path, metrics: dict) -> None:
    """``scaffold launch``'s own account (deaths, restarts) as ``metrics["launch"]``, when it left one."""
    path = run_dir / "launch.json"
    if not path.exists():
        return
    try:
        launch = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(launch, dict):
            raise ValueError("not a JSON object")
    except (OSError, ValueError) as exc:
        metrics["notes"].append(f"launch.json unreadable ({exc}): the launch's failures are not in this report")
        return
    metrics["launch"] = launch


def write_report(run_dir: str | Path, *, figures: bool = True) -> dict:
    """Score ``run_dir``, write ``metrics.json`` (and the figures) there, return the metrics."""
    run_dir = Path(run_dir)
    run = load_run(run_dir)
    metrics, score = compute_metrics(run)
    _add_launch(run_dir, metrics)
    if figures:
        from scaffold_agents.record import figures as fig

        written, fig_notes = fig.write_figures(run_dir, run, score, metrics)
        metrics["figures"] = sorted(p.name for p in written)
        metrics["notes"].extend(fig_notes)
        from scaffold_agents.record.replay_animation import REPLAY_NAME, replay_animation

        animated, note = replay_animation(run_dir / REPLAY_NAME, run)
        metrics["replay"] = REPLAY_NAME if animated else None  # the top view animated (a GIF, not a figure)
        if note:
            metrics["notes"].append(note)
    (run_dir / METRICS_NAME).write_text(json.dumps(metrics, indent=2) + "\n", encoding="utf-8")
    return metrics
