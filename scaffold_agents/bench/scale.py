"""``scaffold bench scale``: one robot's planning cycle (predict every human, then plan) as the fleet grows.

For every (humans, robots) cell of ``--humans`` x ``--robots`` (default 10, 20,
50 x 5, 10, 20) a fleet in the paper's plaza (``deploy/paper.toml``: 25 x 20 m,
its four obstacles and eleven doors): robots on a ring swapping to the
opposite side (everybody crosses the middle), humans crossing between random
doors. Then a kinematic replay, like ``scaffold bench planning``: the humans
walk (the lab's social-force crowd, reacting to the robots), every robot runs
its own unchanged :class:`~scaffold_agents.robot.planning.PlanningCycle` every
``1 / planning_rate_hz`` with the other robots' plans of the cycle before, and
flies its reference exactly. Each robot observes every human at 20 Hz (the
robot process's mocap rate for other bodies). After ``--preroll`` seconds
(beliefs form, robots take off), each cycle's CPU time is measured for
``--cycles`` cycles per robot.

``cycle_ms`` is the p50 per robot cycle; ``cycle_ms_p99`` too. Real time:
each robot process must finish a cycle within its period (100 ms at 10 Hz),
and all of them share this machine's cores with their tracking loops and
the lab, so the fleet fits when

    robots x (cycle_p50 x rate + tracking CPU per second) + lab CPU per second  <=  cores x 1 s

with the tracking-process and lab costs measured on the real-process path
(``TRACKING_MS_PER_S``, ``LAB_MS_PER_S_PER_ROBOT``). ``max_realtime_robots``
is the largest robot count meeting that for the paper's 10 humans (per humans
count in ``max_realtime_robots_by_humans``), found from the measured cells by
interpolating the per-cycle cost linearly in the robot count.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from scaffold_agents.errors import UserError
from scaffold_agents.robot.mission import MissionMode
from scaffold_agents.runtime.wire import vector3

T0 = 1_700_000_000.0
ROOT = Path(__file__).resolve().parents[2]
# CPU per second besides the planning cycles, measured with ps on `scaffold launch
# --fleet deploy/pair.toml` on this machine (docs/results.md): one `scaffold robot` process
# without its planning worker (the 100 Hz tracking loop, zenoh, cflib) about 4 s per 47 s;
# the lab, recorder and router together about 17 s per 72 s for two robots. Overridable.
TRACKING_MS_PER_S = 85.0
LAB_MS_PER_S_PER_ROBOT = 115.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--humans", default="10,20,50", help="human counts, comma separated (default 10,20,50)")
    parser.add_argument("--robots", default="5,10,20", help="robot counts, comma separated (default 5,10,20)")
    parser.add_argument("--fleet", default=str(ROOT / "deploy" / "paper.toml"), help="room (default deploy/paper.toml)")
    parser.add_argument("--cycles", type=int, default=20, help="timed cycles per robot (default 20)")
    parser.add_argument("--preroll", type=float, default=4.0, help="seconds replayed before timing (default 4)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cores", type=int, default=None, help="cores to budget for (default: this machine's)")
    parser.add_argument("--tracking-ms-per-s", type=float, default=TRACKING_MS_PER_S,
                        help="CPU ms per second of one robot process without its planner (default: measured)")
    parser.add_argument("--lab-ms-per-s-per-robot", type=float, default=LAB_MS_PER_S_PER_ROBOT,
                        help="CPU ms per second of the lab, recorder and router, per robot (default: measured)")


def _counts(text: str, what: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise UserError(f"--{what} must be whole numbers separated by commas, not {text!r}") from None
    if not values or any(v < 1 for v in values):
        raise UserError(f"--{what} needs at least one count, each >= 1")
    return values


def scale_fleet(base, robots: int, humans: int, seed: int):
    """``base`` with ``robots`` robots on a ring swapping sides and ``humans`` random door-to-door walkers."""
    from scaffold_agents.eval.scenario import random_walkers
    from scaffold_agents.runtime.config import Fleet, Robot

    (x0, y0, _), (x1, y1, _) = base.arena.min, base.arena.max
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    rx, ry = (x1 - x0) / 2 - 1.5, (y1 - y0) / 2 - 1.5
    template = base.robots[0]
    placed: list[Robot] = []

    def far(a, b) -> bool:
        return max(abs(a[0] - b[0]), abs(a[1] - b[1])) >= 1.0

    # Rings inward until everybody has a pad; each pad's goal is the antipode on its ring.
    for ring in range(4):
        ex, ey = rx - 2.5 * ring, ry - 2.5 * ring
        steps = 2 * robots
        for k in range(steps):
            if len(placed) == robots:
                break
            angle = 2 * math.pi * k / steps + ring * math.pi / steps
            start = (round(cx + ex * math.cos(angle), 3), round(cy + ey * math.sin(angle), 3), 0.0)
            goal = (round(cx - ex * math.cos(angle), 3), round(cy - ey * math.sin(angle), 3), 0.0)
            if any(o.contains(p[:2], margin=0.6) for o in base.obstacles for p in (start, goal)):
                continue
            if all(far(p, q) for r in placed for p in (start, goal) for q in (r.start, r.goal)):
                n = len(placed)
                placed.append(template.model_copy(update={
                    "id": f"r{n + 1}", "priority": n, "uri": f"udp://127.0.0.1:{20000 + n}",
                    "start": start, "goal": goal}))
    if len(placed) < robots:
        raise UserError(f"cannot place {robots} robots on rings in this room")
    fleet = base.model_copy(update={"robots": placed, "links": [],
                                    "mocap": base.mocap.model_copy(update={"occlusions": []})})
    walkers = random_walkers(fleet.model_copy(update={"humans": base.humans[:1]}), seed, count=humans)
    walkers = [w.model_copy(update={"goals": w.goals[:1]}) for w in walkers]
    return Fleet.model_validate(fleet.model_copy(update={"humans": walkers}).model_dump())


def replay(fleet, cycles: int, preroll_s: float) -> dict:
    """Every robot's planning cycle on ``fleet``, kinematically; CPU ms per timed cycle."""
    from scaffold_agents.eval.variants import planning_for
    from scaffold_agents.robot.planner.problem import PeerPlan
    from scaffold_agents.robot.planning import OwnPose, PlanningInputs
    from scaffold_agents.sim.humans import Crowd

    crowd = Crowd.from_fleet(fleet)
    robots = list(fleet.robots)
    cycle_fns = [planning_for(fleet, r.id, "scaffold") for r in robots]
    period = 1.0 / fleet.timing.planning_rate_hz
    obs_dt = fleet.prediction.time_step_s / 2
    human_dt = 0.02
    plans: list = [None] * len(robots)
    tebs: list = [None] * len(robots)
    positions = np.array([r.start for r in robots], dtype=float)
    pending: dict[str, list] = {h: [] for h in crowd.ids}
    t = T0
    next_obs = T0
    timed: list[float] = []
    by_robot: list[list[float]] = [[] for _ in robots]
    total_cycles = int(round(preroll_s / period)) + cycles
    failures = 0
    for k in range(total_cycles):
        t_cycle = T0 + k * period
        while t + 1e-9 < t_cycle:
            crowd.step(human_dt, positions)
            t += human_dt
            if t + 1e-9 >= next_obs:
                next_obs += obs_dt
                for hid, p in zip(crowd.ids, crowd.positions):
                    pending[hid].append((t, float(p[0]), float(p[1])))
        observations = {hid: list(v) for hid, v in pending.items()}
        for v in pending.values():
            v.clear()
        peers_all = [
            PeerPlan(r.id, r.priority, plans[j].trajectory, np.asarray(tebs[j]), r.body_radius_m,
                     fleet.robot_type(r.id).planner_speed_mps, plans[j].made_at, plans[j].committed_until)
            for j, r in enumerate(robots) if plans[j] is not None
        ]
        new_plans = list(plans)
        for i, robot in enumerate(robots):
            plan = plans[i]
            if plan is None:
                pos, vel = positions[i], np.zeros(3)
            else:
                pos, vel = plan.trajectory.position_at(t_cycle), plan.trajectory.velocity_at(t_cycle)
            inputs = PlanningInputs(
                t_now=t_cycle, mode=MissionMode.FLYING if plan is not None else MissionMode.GROUNDED, wants_flight=True,
                goal=robot.goal, pose=OwnPose(t_cycle - 0.005, vector3(pos), vector3(vel)), pose_age_s=0.009,
                observations=observations, peers=tuple(p for p in peers_all if p.robot_id != robot.id))
            c0 = time.thread_time()
            outputs = cycle_fns[i](inputs)
            spent_ms = (time.thread_time() - c0) * 1e3
            if k >= total_cycles - cycles:
                timed.append(spent_ms)
                by_robot[i].append(spent_ms)
            if outputs.status == "failed":
                failures += 1
            if outputs.plan is not None:
                new_plans[i] = outputs.plan
                tebs[i] = outputs.teb_m
            positions[i] = (new_plans[i].trajectory.position_at(t_cycle) if new_plans[i] is not None else positions[i])
        plans = new_plans
    return {
        "cycle_ms_p50": float(np.percentile(timed, 50)),
        "cycle_ms_p99": float(np.percentile(timed, 99)),
        "cycle_ms_mean": float(np.mean(timed)),
        "cycle_ms_p50_by_priority": [round(float(np.percentile(v, 50)), 2) for v in by_robot],
        "failed_cycles": failures,
        "airborne_robots": int(sum(1 for p in positions if p[2] > 0.5)),
    }


def run(args: argparse.Namespace) -> dict:
    from scaffold_agents.runtime.config import load_fleet

    humans_list = _counts(args.humans, "humans")
    robots_list = _counts(args.robots, "robots")
    if args.cycles < 1 or args.preroll < 0:
        raise UserError("--cycles must be >= 1 and --preroll >= 0")
    base = load_fleet(args.fleet)
    cores = args.cores or os.cpu_count() or 1
    rate = base.timing.planning_rate_hz
    started = time.monotonic()
    cells: dict[str, dict] = {}
    table: list[list[float]] = []
    table_p99: list[list[float]] = []
    for humans in humans_list:
        row, row99 = [], []
        for robots in robots_list:
            fleet = scale_fleet(base, robots, humans, args.seed)
            t0 = time.monotonic()
            cell = replay(fleet, args.cycles, args.preroll)
            cell["wall_s"] = round(time.monotonic() - t0, 1)
            cells[f"{humans}x{robots}"] = cell
            row.append(round(cell["cycle_ms_p50"], 2))
            row99.append(round(cell["cycle_ms_p99"], 2))
            print(f"bench scale: {humans} humans, {robots} robots: cycle p50 {cell['cycle_ms_p50']:.1f} ms, "
                  f"p99 {cell['cycle_ms_p99']:.1f} ms ({cell['wall_s']} s)", file=sys.stderr, flush=True)
        table.append(row)
        table_p99.append(row99)

    budget_ms = cores * 1000.0

    def fits(humans_index: int, robots: float) -> bool:
        cost = float(np.interp(robots, robots_list, table[humans_index]))
        if cost > 1000.0 / rate:
            return False
        demand = robots * (cost * rate + args.tracking_ms_per_s + args.lab_ms_per_s_per_robot)
        return demand <= budget_ms

    by_humans = {}
    for hi, humans in enumerate(humans_list):
        best = 0
        for n in range(1, max(robots_list) * 4 + 1):
            if fits(hi, n):
                best = n
        by_humans[str(humans)] = best
    paper = "10" if "10" in by_humans else str(humans_list[0])
    return {
        "humans": humans_list,
        "robots": robots_list,
        "cycle_ms": table,
        "cycle_ms_p99": table_p99,
        "cells": cells,
        "max_realtime_robots": by_humans[paper],
        "max_realtime_robots_humans": int(paper),
        "max_realtime_robots_by_humans": by_humans,
        "realtime_rule": (f"robots x (cycle_p50 x {rate:g} Hz + {args.tracking_ms_per_s:g} ms/s tracking + "
                          f"{args.lab_ms_per_s_per_robot:g} ms/s lab) <= {cores} cores x 1000 ms/s, "
                          f"and cycle_p50 <= {1000.0 / rate:g} ms"),
        "cores": cores,
        "paper_planning_ms_per_robot": 230.0,
        "paper_prediction_ms_per_human": 150.0,
        "wall_time_s": round(time.monotonic() - started, 1),
    }
