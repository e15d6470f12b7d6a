"""``scaffold bench planning``: plan time per robot on the paper's scenario, every priority rank.

A kinematic replay of the whole mission of a fleet file (default
``deploy/paper.toml``: 5 robots, 10 humans, 4 static obstacles), one
planning cycle every ``1 / planning_rate_hz``:

- humans walk their configured routes (shortest paths around the obstacles, at
  their speeds); the real predictor (``scaffold_agents.human_pred``) observes
  them every cycle (from 3 s before take-off, so beliefs have formed) and
  predicts; that cost is reported apart (``predict_ms_*``), as the issue asks;
- every robot plans with the real planner from the plan it is flying, the
  other robots' plans published the cycle before (so every peer plan is one
  cycle old), and a :class:`~scaffold_agents.human_pred.risk.CollisionRisk`
  built from the predictions; then it flies its reference exactly.

Plan time is one robot's whole cycle after the predictions exist: building the
collision-risk tables from them, turning peers' plans into obstacles, the
search and the output; wall-clock (``plan_ms_*``) and, because the machine may
be shared, the same interval in CPU time (``plan_cpu_ms_*``).

``success_rate``: cycles that produced a new plan ("ok", or "escape" when no
plan keeps human risk below P_th, which a human walking at a 0.4 m/s drone
forces); ``ok_rate``: cycles where every constraint held, P_th included;
``escape_rate``, ``failed_rate`` (rule-5 holds). How many escapes a replay has
depends on how the humans' routes meet the robots (``--humans-ahead`` shifts
them). A sample of plans is also run through the independent dense-time
checker (``checker_violations``): the hard constraints (arena, static
obstacles, higher-priority tubes) for every plan, P_th too unless the plan is
an escape.
The TEB comes from the FaSTrack block (``scaffold_agents.robot.fastrack``);
if that cannot be loaded, a stand-in of 1.25 x the closed-form bound is used
and ``teb_source`` says so.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from scaffold_agents.errors import UserError

T0 = 1_700_000_000.0
PREROLL_S = 3.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--fleet", default="deploy/paper.toml", help="fleet file (default: deploy/paper.toml)")
    parser.add_argument("--resolution", type=float, default=None, help="planner resolution in m (default: the fleet's)")
    parser.add_argument("--max-cycles", type=int, default=1200, help="stop the replay after this many cycles")
    parser.add_argument("--check-every", type=int, default=4, help="run the dense-time checker on every n-th plan")
    parser.add_argument("--humans-ahead", type=float, default=PREROLL_S,
                        help=f"seconds the humans walk (and are observed) before take-off (default {PREROLL_S})")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                        help="override a PlannerConfig field (e.g. human_hold_margin_m=0.5), repeatable")
    parser.add_argument("--no-cold-compile", action="store_true",
                        help="skip measuring the JIT compile time from an empty cache")


def _log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def _percentile(values, q: float) -> float:
    return float(np.percentile(np.asarray(values, dtype=np.float64), q)) if len(values) else float("nan")


def _teb(robot_type) -> tuple[np.ndarray, str]:
    """The tracking error bound for a robot type: FaSTrack's, or a labelled stand-in."""
    try:
        from scaffold_agents.robot.fastrack.params import FastrackParams
        from scaffold_agents.robot.teb_cache import load_or_compute

        solution = load_or_compute(FastrackParams.from_robot_type(robot_type), margin_m=robot_type.teb_margin_m)
        teb = np.asarray(solution.tracking_error_bound_m, dtype=np.float64).reshape(3)
        if np.isfinite(teb).all() and (teb > 0).all():
            return teb, "fastrack"
    except Exception as exc:  # the FaSTrack block may not be there yet: say so in the output
        _log(f"bench planning: FaSTrack TEB unavailable ({type(exc).__name__}: {exc}); "
             "using 1.25 x the closed-form bound")
    g = 9.81
    a_xy = g * math.tan(robot_type.max_tilt_rad)
    a_z = min(robot_type.thrust_max_mps2 - g, g - robot_type.thrust_min_mps2)
    v = robot_type.planner_speed_mps + robot_type.disturbance_velocity_mps
    closed = np.array([v * v / (a - robot_type.disturbance_accel_mps2) for a in (a_xy, a_xy, a_z)])
    return 1.25 * closed + robot_type.teb_margin_m, "stand-in: 1.25 x (v_p + d_v)^2 / (a_max - d_a)"


class _Walker:
    """A simulated human: the shortest path through its goals at its speed, then standing (or looping)."""

    def __init__(self, human, graph) -> None:
        points = [np.asarray(human.start, dtype=np.float64)]
        for goal in human.goals:
            path = graph.path(tuple(points[-1]), tuple(goal))
            points.extend(np.asarray(path[1:], dtype=np.float64))
        self.points = np.asarray(points)
        seg = np.linalg.norm(np.diff(self.points, axis=0), axis=1)
        self.arc = np.concatenate([[0.0], np.cumsum(seg)])
        self.speed = human.speed_mps
        self.loop = human.after_last_goal == "loop"
        self.radius = human.radius_m

    def at(self, elapsed: float) -> np.ndarray:
        s = max(0.0, elapsed) * self.speed
        if self.loop and self.arc[-1] > 0:
            s = s % self.arc[-1]
        s = min(s, self.arc[-1])
        return np.array([np.interp(s, self.arc, self.points[:, 0]), np.interp(s, self.arc, self.points[:, 1])])


def _cold_compile_seconds() -> float:
    """Compile every planner kernel from an empty numba cache, in a fresh interpreter."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        code = "from scaffold_agents.robot.planner.planner import warm_up; print(warm_up())"
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
        if out.returncode != 0:
            raise RuntimeError(out.stderr.strip().splitlines()[-1] if out.stderr else "warm-up failed")
        return float(out.stdout.strip().splitlines()[-1])


def run(args: argparse.Namespace) -> dict:
    from scaffold_agents.robot.planner.planner import warm_up
    from scaffold_agents.robot.planner.problem import PlannerConfig
    from scaffold_agents.runtime.config import load_fleet

    if not Path(args.fleet).exists():
        raise UserError(f"fleet file {args.fleet}: no such file")
    fleet = load_fleet(args.fleet)
    if args.resolution is not None and not (0.05 < args.resolution <= 2.0):
        raise UserError("--resolution must be in (0.05, 2] m")
    if args.check_every < 1 or args.max_cycles < 1:
        raise UserError("--check-every and --max-cycles must be >= 1")
    overrides: dict = {}
    if args.resolution is not None:
        overrides["resolution_m"] = args.resolution
    defaults = PlannerConfig(arena_min=(0, 0, 0), arena_max=(1, 1, 1))
    for item in args.set:
        field, sep, value = item.partition("=")
        if not sep or field not in PlannerConfig.__dataclass_fields__:
            raise UserError(f"--set {item!r}: expected FIELD=VALUE with a PlannerConfig field")
        kind = type(getattr(defaults, field))
        try:
            overrides[field] = (value.lower() in ("1", "true", "yes")) if kind is bool else kind(float(value))
        except ValueError:
            raise UserError(f"--set {item!r}: {value!r} is not a number") from None

    cold = None
    if not args.no_cold_compile:
        _log("bench planning: compiling the planner from an empty numba cache (reported as compile_cold_s) ...")
        cold = _cold_compile_seconds()
    started = time.perf_counter()
    warm_up()
    first_call = time.perf_counter() - started
    if not (0.0 <= args.humans_ahead <= 60.0):
        raise UserError("--humans-ahead must be in [0, 60] s")
    result = replay_mission(fleet, overrides, max_cycles=args.max_cycles, check_every=args.check_every, progress=True,
                            humans_ahead_s=args.humans_ahead)
    result["compile_cold_s"] = None if cold is None else round(cold, 2)
    result["first_call_s"] = round(first_call, 3)
    return result


@dataclass
class _Mission:
    """What a replay flies: the planner settings, the humans, the robots by priority, their TEBs and planners."""

    fleet: Any
    cfg: Any
    walkers: list[_Walker]
    predictors: list[Any]
    robots: list[Any]
    types: dict[str, Any]
    tebs: dict[str, np.ndarray]
    teb_source: str
    planners: dict[str, Any]
    cycle: float
    walk_start: float

    def observe(self, t: float) -> None:
        for walker, predictor in zip(self.walkers, self.predictors):
            predictor.observe(t, walker.at(t - self.walk_start))


@dataclass
class _Tally:
    """What a replay measures, cycle by cycle."""

    robots: int
    plan_ms: list[float] = field(default_factory=list)
    # the same interval in this thread's CPU time: what other processes' load cannot inflate
    cpu_ms: list[float] = field(default_factory=list)
    by_rank: list[list[float]] = field(default_factory=list)
    parts: dict[str, list[float]] = field(default_factory=lambda: {"map": [], "risk": [], "search": []})
    predict_ms: list[float] = field(default_factory=list)
    statuses: Counter[str] = field(default_factory=Counter)
    reasons: Counter[str] = field(default_factory=Counter)
    relaxed: Counter[str] = field(default_factory=Counter)
    checked: int = 0
    violations: int = 0
    violation_kinds: Counter[str] = field(default_factory=Counter)
    arrived_at: dict[str, float] = field(default_factory=dict)
    min_rr: float = math.inf
    min_rh: float = math.inf
    n_plans: int = 0

    def __post_init__(self) -> None:
        self.by_rank = [[] for _ in range(self.robots)]


def _mission(fleet, overrides: dict | None, teb_m: np.ndarray | None, humans_ahead_s: float, log) -> _Mission:
    """Build the prediction model, planners and TEBs of a fleet file's mission."""
    from scaffold_agents.human_pred.predictor import HumanPredictor
    from scaffold_agents.robot.block_settings import model_from_fleet, planner_config_from_fleet
    from scaffold_agents.robot.planner.planner import TrajectoryPlanner

    log("bench planning: building the prediction model ...")
    model = model_from_fleet(fleet)
    config = dict(human_speed_mps=max(fleet.prediction.human_speed_mps, float(model.reach_speed)))
    config.update(overrides or {})
    cfg = planner_config_from_fleet(fleet, **config)
    robots = sorted(fleet.robots, key=lambda r: r.priority)
    types = {r.id: fleet.robot_type(r.id) for r in robots}
    tebs = {}
    teb_source = ""
    for r in robots:
        if teb_m is not None:
            tebs[r.id], teb_source = np.asarray(teb_m, dtype=np.float64).reshape(3), "given"
        else:
            tebs[r.id], teb_source = _teb(types[r.id])
    return _Mission(
        fleet=fleet, cfg=cfg, walkers=[_Walker(h, model.graph) for h in fleet.humans],
        predictors=[HumanPredictor(model, h.id) for h in fleet.humans], robots=robots, types=types, tebs=tebs,
        teb_source=teb_source, planners={r.id: TrajectoryPlanner(cfg) for r in robots},
        cycle=1.0 / fleet.timing.planning_rate_hz, walk_start=T0 - humans_ahead_s)


def _plan_robot(mission: _Mission, robot, t: float, predictions: list, published: dict, previous) -> tuple:
    """One robot's planning cycle against the predictions and the peers' published plans: (request, result,
    wall ms, CPU ms)."""
    from scaffold_agents.human_pred.risk import CollisionRisk
    from scaffold_agents.robot.planner.problem import PeerPlan, PlanRequest

    robots, tebs, types = mission.robots, mission.tebs, mission.types
    tick = time.perf_counter()
    cpu_tick = time.thread_time()
    risk = CollisionRisk(predictions)
    peers = tuple(
        PeerPlan(other, next(o.priority for o in robots if o.id == other), plan.trajectory, tebs[other],
                 mission.fleet.robot(other).body_radius_m, types[other].planner_speed_mps, plan.made_at,
                 plan.committed_until)
        for other, plan in published.items() if other != robot.id
    )
    request = PlanRequest(t, np.asarray(robot.start, dtype=np.float64), np.asarray(robot.goal, dtype=np.float64),
                          types[robot.id].planner_speed_mps, tebs[robot.id], robot.body_radius_m, robot.priority,
                          peers=peers, risk=risk.probability, risk_per_human=risk.per_human, previous=previous)
    result = mission.planners[robot.id].plan(request)
    elapsed = (time.perf_counter() - tick) * 1e3
    return request, result, elapsed, (time.thread_time() - cpu_tick) * 1e3


def _count_plan(mission: _Mission, tally: _Tally, rank: int, request, result, wall_ms: float, cpu_ms: float,
                check_every: int) -> None:
    """Add one plan to the tally; every ``check_every``-th goes through the dense-time checker."""
    from scaffold_agents.robot.planner.checker import check_plan

    tally.cpu_ms.append(cpu_ms)
    tally.n_plans += 1
    tally.plan_ms.append(wall_ms)
    tally.by_rank[rank].append(wall_ms)
    tally.parts["map"].append(result.stats.map_ms)
    tally.parts["risk"].append(result.stats.risk_ms)
    tally.parts["search"].append(result.stats.search_ms)
    tally.statuses[result.status] += 1
    if result.status != "ok":
        tally.reasons[result.outcome.value] += 1
        tally.relaxed.update(result.relaxed)
    if tally.n_plans % check_every == 0 and result.status != "failed" and result.plan is not None:
        tally.checked += 1
        found = check_plan(request, result.plan, mission.cfg, check_humans="humans" not in result.relaxed,
                           check_priority="priority" not in result.relaxed)
        if found:
            tally.violations += 1
            tally.violation_kinds.update(v.kind for v in found)


def _track_separations(mission: _Mission, tally: _Tally, t: float, flying: dict) -> None:
    """What was flown during the cycle from ``t``: robot-robot and robot-human separations at ten instants."""
    robots, fleet = mission.robots, mission.fleet
    for s in range(10):
        tau = t + s * mission.cycle / 10
        refs = {r.id: flying[r.id].trajectory.position_at(tau) for r in robots}
        half = {r.id: mission.tebs[r.id] + r.body_radius_m for r in robots}
        airborne = [r.id for r in robots if refs[r.id][2] > 0.05]
        for i, a in enumerate(airborne):
            for b in airborne[i + 1:]:
                gap = float((np.abs(refs[a] - refs[b]) - half[a] - half[b]).max())
                tally.min_rr = min(tally.min_rr, gap)
            for walker in mission.walkers:
                if refs[a][2] - half[a][2] < fleet.safety.human_height_m:
                    d = float(np.linalg.norm(refs[a][:2] - walker.at(tau - mission.walk_start)))
                    tally.min_rh = min(tally.min_rh, d - walker.radius - fleet.robot(a).body_radius_m)


def replay_mission(fleet, overrides: dict | None = None, *, max_cycles: int = 1200, check_every: int = 4,
                   progress: bool = False, teb_m: np.ndarray | None = None, humans_ahead_s: float = PREROLL_S) -> dict:
    """Fly a fleet file's mission kinematically with the real predictor and planner (see the module docstring).

    ``teb_m``: use this TEB for every robot instead of asking the FaSTrack block.
    ``humans_ahead_s``: how long the humans have been walking (and observed) at take-off.
    """
    log = _log if progress else (lambda message: None)
    mission = _mission(fleet, overrides, teb_m, humans_ahead_s, log)
    robots = mission.robots
    for k in range(int(round(humans_ahead_s / mission.cycle))):
        mission.observe(mission.walk_start + k * mission.cycle)
    tally = _Tally(robots=len(robots))
    flying: dict[str, Any] = {r.id: None for r in robots}  # each robot's last plan (None before its first)
    published: dict[str, Any] = {}
    log(f"bench planning: replaying {len(robots)} robots and {len(mission.walkers)} humans "
        f"at {mission.cfg.resolution_m} m ...")
    for c in range(max_cycles):
        t = T0 + c * mission.cycle
        mission.observe(t)
        tick = time.perf_counter()
        predictions = [p.predict(t) for p in mission.predictors]
        tally.predict_ms.append((time.perf_counter() - tick) * 1e3)
        outbox = {}
        for rank, robot in enumerate(robots):
            request, result, wall_ms, cpu_ms = _plan_robot(mission, robot, t, predictions, published, flying[robot.id])
            _count_plan(mission, tally, rank, request, result, wall_ms, cpu_ms, check_every)
            flying[robot.id] = outbox[robot.id] = result.plan
        published = outbox
        _track_separations(mission, tally, t, flying)
        for r in robots:
            if r.id not in tally.arrived_at and np.allclose(flying[r.id].trajectory.position_at(t), r.goal, atol=1e-6):
                tally.arrived_at[r.id] = t - T0
        if c % 100 == 0:
            log(f"  cycle {c}: t = {t - T0:.1f} s, {len(tally.arrived_at)}/{len(robots)} robots landed, "
                f"plan p50 {_percentile(tally.plan_ms, 50):.2f} ms")
        if len(tally.arrived_at) == len(robots):
            break
    return _summary(mission, tally, humans_ahead_s)


def _summary(mission: _Mission, tally: _Tally, humans_ahead_s: float) -> dict:
    """The replay's figures (the keys ``scaffold bench planning --json`` prints)."""
    robots, statuses, n_plans = mission.robots, tally.statuses, tally.n_plans
    ok = statuses["ok"]
    return {
        "plan_ms_p50": round(_percentile(tally.plan_ms, 50), 3),
        "plan_ms_p99": round(_percentile(tally.plan_ms, 99), 3),
        "plan_ms_max": round(max(tally.plan_ms), 3),
        "plan_cpu_ms_p50": round(_percentile(tally.cpu_ms, 50), 3),
        "plan_cpu_ms_p99": round(_percentile(tally.cpu_ms, 99), 3),
        "plan_ms_p50_by_rank": [round(_percentile(v, 50), 3) for v in tally.by_rank],
        "plan_ms_p99_by_rank": [round(_percentile(v, 99), 3) for v in tally.by_rank],
        "resolution_m": mission.cfg.resolution_m,
        # success: the cycle produced a new plan (not the rule-5 hold of a failure); an escape is
        # the required answer to a start made unsafe by a human, so it counts, and is shown apart
        "success_rate": round((ok + statuses["escape"]) / n_plans, 4),
        "ok_rate": round(ok / n_plans, 4),
        "escape_rate": round(statuses["escape"] / n_plans, 4),
        "failed_rate": round(statuses["failed"] / n_plans, 4),
        "plans": n_plans,
        "statuses": dict(statuses),
        "not_ok_reasons": dict(tally.reasons),
        "escape_relaxed": dict(tally.relaxed),
        "checked": tally.checked,
        "checker_violations": tally.violations,
        "checker_violation_kinds": dict(tally.violation_kinds),
        "map_ms_p50": round(_percentile(tally.parts["map"], 50), 3),
        "risk_ms_p50": round(_percentile(tally.parts["risk"], 50), 3),
        "search_ms_p50": round(_percentile(tally.parts["search"], 50), 3),
        "search_ms_p99": round(_percentile(tally.parts["search"], 99), 3),
        "predict_ms_p50_all_humans": round(_percentile(tally.predict_ms, 50), 3),
        "robots": len(robots),
        "humans": len(mission.walkers),
        "robots_at_goal": len(tally.arrived_at),
        "mission_time_s": round(max(tally.arrived_at.values()), 2) if len(tally.arrived_at) == len(robots) else None,
        "min_sep_robot_robot_m": round(tally.min_rr, 3) if math.isfinite(tally.min_rr) else None,
        "min_sep_robot_human_m": round(tally.min_rh, 3) if math.isfinite(tally.min_rh) else None,
        "teb_m": [round(float(x), 4) for x in mission.tebs[robots[0].id]],
        "teb_source": mission.teb_source,
        "planner_speed_mps": mission.types[robots[0].id].planner_speed_mps,
        "cycle_s": mission.cycle,
        "humans_ahead_s": humans_ahead_s,
    }
