"""``scaffold bench teb``: the FaSTrack bound against the analytic one, its compute time, and
a closed-loop Monte Carlo that tries to push the quadcopter out of it."""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from scaffold_agents.errors import UserError
from scaffold_agents.runtime.config import load_fleet

DEFAULT_FLEET = Path(__file__).resolve().parents[2] / "deploy" / "paper.toml"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--fleet", metavar="FILE", default=None,
                        help=f"fleet file (default {DEFAULT_FLEET.name} in deploy/)")
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--robot", metavar="ID", help="use this robot's type")
    which.add_argument("--type", metavar="NAME", help="use this robot type (default: the first robot's)")
    parser.add_argument("--episodes", type=int, default=2000, help="parallel Monte Carlo episodes (default 2000)")
    parser.add_argument("--duration", type=float, default=5.0, help="seconds per episode (default 5)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--lag-model", choices=("angle", "accel"), default="angle",
                        help="plant attitude lag on the angle (default; the controller models g tan(angle)) "
                             "or exactly as modelled")
    parser.add_argument("--skip-pde", action="store_true",
                        help="skip the continuous-time game on the upwind PDE solver")


def _robot_type(args: argparse.Namespace):
    path = Path(args.fleet) if args.fleet else DEFAULT_FLEET
    if not path.exists() and not args.fleet:
        raise UserError(f"default fleet {path} not found; pass --fleet FILE")
    fleet = load_fleet(path)
    if args.robot:
        name = fleet.robot(args.robot).type
    elif args.type:
        if args.type not in fleet.robot_types:
            raise UserError(f"no robot type {args.type!r} in {path} (types: {', '.join(fleet.robot_types)})")
        name = args.type
    else:
        name = fleet.robots[0].type
    return str(path), name, fleet.robot_types[name]


def _controller_call_us(solution, actuator, rng: np.random.Generator, calls: int = 20000) -> dict:
    from scaffold_agents.robot.fastrack.controller import TrackingController

    controller = TrackingController(solution, actuator)
    teb = solution.tracking_error_bound_m
    inputs = []
    for _ in range(200):
        ref = rng.uniform(-5, 5, 3)
        inputs.append((tuple(ref + rng.uniform(-1, 1, 3) * teb), tuple(rng.uniform(-0.5, 0.5, 3)), tuple(ref),
                       tuple(rng.uniform(-0.4, 0.4, 3))))
    controller.control(*inputs[0])  # compile / load the kernel outside the timing
    batches = []
    per_batch = len(inputs)
    for _ in range(max(1, calls // per_batch)):
        start = time.perf_counter()
        for position, velocity, ref_position, ref_velocity in inputs:
            controller.control(position, velocity, ref_position, ref_velocity)
        batches.append((time.perf_counter() - start) / per_batch * 1e6)
    return {"p50": float(np.median(batches)), "p99": float(np.percentile(batches, 99))}


def run(args: argparse.Namespace) -> dict:
    from scaffold_agents.robot.fastrack.closed_loop import Plant, run_monte_carlo
    from scaffold_agents.robot.fastrack.controller import ActuatorMap
    from scaffold_agents.robot.fastrack.params import FastrackParams
    from scaffold_agents.robot.fastrack.tracking_error_bound import GROUPS, continuous_game_bound
    from scaffold_agents.robot.teb_cache import load_or_compute

    if args.episodes < 1 or args.duration <= 0:
        raise UserError("--episodes must be >= 1 and --duration > 0")
    fleet_path, type_name, robot_type = _robot_type(args)
    params = FastrackParams.from_robot_type(robot_type)
    actuator = ActuatorMap.from_robot_type(robot_type)
    print(f"teb bench: robot type {type_name!r} from {fleet_path}", file=sys.stderr, flush=True)
    with tempfile.TemporaryDirectory(prefix="teb-bench-") as empty_cache:
        print("computing the tables from an empty cache...", file=sys.stderr, flush=True)
        start = time.perf_counter()
        solution = load_or_compute(params, cache_dir=empty_cache, margin_m=robot_type.teb_margin_m)
        compute_wall_s = time.perf_counter() - start
        start = time.perf_counter()
        reloaded = load_or_compute(params, cache_dir=empty_cache, margin_m=robot_type.teb_margin_m)
        load_s = time.perf_counter() - start
        if not reloaded.loaded_from_cache or not np.array_equal(reloaded.tracking_error_bound_m,
                                                                solution.tracking_error_bound_m):
            raise RuntimeError("the cache did not give back the same solution")
    rng = np.random.default_rng(args.seed)
    print("timing the controller...", file=sys.stderr, flush=True)
    call_us = _controller_call_us(solution, actuator, rng)
    print(f"closed-loop Monte Carlo: {args.episodes} episodes x {args.duration} s...", file=sys.stderr, flush=True)
    plant = Plant.from_robot_type(robot_type, lag_model=args.lag_model)
    mc = run_monte_carlo(solution, actuator, plant, episodes=args.episodes, duration_s=args.duration, seed=args.seed)
    result = {
        "robot_type": type_name,
        "fleet": fleet_path,
        "teb_m": [round(float(x), 5) for x in solution.tracking_error_bound_m],
        "analytic_m": [round(float(x), 5) for x in solution.analytic_bound_m],
        "teb_over_analytic": [round(float(x), 4) for x in solution.tracking_error_bound_m / solution.analytic_bound_m],
        "compute_s": round(solution.compute_s, 3),
        "compute_wall_s": round(compute_wall_s, 3),
        "cache_load_s": round(load_s, 4),
        "max_error_ratio": [round(float(x), 4) for x in mc.max_error_ratio],
        "max_error_m": [round(float(x), 5) for x in mc.max_error_m],
        "max_error_ratio_by_adversary": {k: [round(float(x), 4) for x in v]
                                         for k, v in mc.max_error_ratio_by_adversary.items()},
        "mc_control_steps": mc.control_steps,
        "mc_episodes": mc.episodes,
        "mc_episode_s": round(mc.duration_s, 3),
        "mc_wall_s": round(mc.wall_s, 2),
        "mc_lag_model": args.lag_model,
        "mc_mode_fractions": {k: round(float(v), 4) for k, v in mc.mode_fractions.items()},
        "mc_max_value_over_level_m": [round(float(x), 6) for x in mc.max_value_over_level]
                                     if mc.max_value_over_level is not None else None,
        "controller_call_us_p50": round(call_us["p50"], 2),
        "controller_call_us_p99": round(call_us["p99"], 2),
        "bound_terms_m": {GROUPS[g]: {k: round(v, 5) for k, v in solution.axes[g].bound_terms.items()}
                          for g in range(2)},
        "last_period_rise_m": {GROUPS[g]: round(solution.axes[g].last_period_rise_m, 6) for g in range(2)},
        "grid_points": solution.settings.grid_points,
        "horizon_periods": {GROUPS[g]: round(solution.axes[g].horizon_s / solution.axes[g].game.worst_case_period(), 2)
                            for g in range(2)},
        "converged": all(axis.converged for axis in solution.axes),
    }
    if not args.skip_pde:
        print("continuous-time game on the upwind PDE solver (cross-check)...", file=sys.stderr, flush=True)
        pde = []
        start = time.perf_counter()
        for game in params.games():
            pde.append(continuous_game_bound(game.ideal()).bound_m)
        result["pde_continuous_teb_m"] = [round(pde[g], 5) for g in (0, 0, 1)]
        result["pde_continuous_s"] = round(time.perf_counter() - start, 2)
    return result
