"""``scaffold teb --fleet F``: compute (or load from cache) the TEB and controller tables; print the bounds."""

from __future__ import annotations

import argparse
import json
import sys

from scaffold_agents.errors import UserError
from scaffold_agents.robot.fastrack.params import FastrackParams
from scaffold_agents.robot.fastrack.tracking_error_bound import SolverSettings
from scaffold_agents.robot.teb_cache import cache_path, load_or_compute
from scaffold_agents.runtime.config import load_fleet


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--fleet", required=True, metavar="FILE", help="fleet file (TOML)")
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--robot", metavar="ID", help="only this robot's type")
    which.add_argument("--type", metavar="NAME", help="only this robot type")
    parser.add_argument("--cache-dir", metavar="DIR",
                        help="cache directory "
                             "(default $SCAFFOLD_CACHE_DIR/fastrack or ~/.cache/scaffold-agents/fastrack)")
    parser.add_argument("--json", action="store_true", help="also print one JSON object as the last stdout line")


def run(args: argparse.Namespace) -> int:
    fleet = load_fleet(args.fleet)
    if args.robot:
        names = [fleet.robot(args.robot).type]
    elif args.type:
        if args.type not in fleet.robot_types:
            raise UserError(f"no robot type {args.type!r} in {args.fleet} (types: {', '.join(fleet.robot_types)})")
        names = [args.type]
    else:
        names = list(dict.fromkeys(r.type for r in fleet.robots)) or list(fleet.robot_types)
    report = {}
    for name in names:
        robot_type = fleet.robot_types[name]
        params = FastrackParams.from_robot_type(robot_type)
        path = cache_path(params, SolverSettings(), args.cache_dir)
        if not path.exists():
            print(f"computing the FaSTrack tables for robot type {name!r} (a few seconds)...", file=sys.stderr,
                  flush=True)
        try:
            solution = load_or_compute(params, cache_dir=args.cache_dir, margin_m=robot_type.teb_margin_m)
        except OSError as exc:
            raise UserError(f"cache directory {path.parent}: {exc}") from None
        teb = solution.tracking_error_bound_m
        analytic = solution.analytic_bound_m
        robots = [r.id for r in fleet.robots if r.type == name]
        print(f"robot type {name}" + (f" (robots {', '.join(robots)})" if robots else ""))
        print(f"  TEB half-widths   x {teb[0]:.4f} m   y {teb[1]:.4f} m   z {teb[2]:.4f} m")
        print(f"  analytic bound    x {analytic[0]:.4f} m   y {analytic[1]:.4f} m   z {analytic[2]:.4f} m"
              "   (continuous time, no sampling or latency)")
        if solution.loaded_from_cache:
            print(f"  loaded from cache in {solution.extra['load_s'] * 1e3:.1f} ms "
                  f"(computed in {solution.compute_s:.2f} s)")
        else:
            corrupt = solution.extra.get("cache") == "corrupt"
            note = " (the cached file was unreadable and was replaced)" if corrupt else ""
            print(f"  computed in {solution.compute_s:.2f} s{note}")
        print(f"  cache {solution.cache_path}")
        report[name] = {
            **solution.summary(),
            "load_s": solution.extra.get("load_s"),
            "robots": robots,
        }
    if args.json:
        print(json.dumps(report, separators=(",", ":")))
    return 0
