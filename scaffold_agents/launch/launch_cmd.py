"""``scaffold launch --fleet F``: the fleet on localhost, one OS process per part, with delay injection."""

from __future__ import annotations

import argparse
import json
import signal
import threading
from pathlib import Path

from scaffold_agents.errors import UserError
from scaffold_agents.launch.launcher import LaunchOptions, run_launch
from scaffold_agents.launch.supervise import ON_FAILURE


def add_common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--delay", type=float, metavar="MS",
                        help="added delay on every robot's link, each direction (ms)")
    parser.add_argument("--jitter", type=float, metavar="MS", help="uniform jitter on that delay, +/- (ms)")
    parser.add_argument("--loss", type=float, metavar="P", help="probability that a message to a robot is lost")
    parser.add_argument("--out", type=Path, metavar="DIR", help="run folder (default runs/<time>-<fleet>)")
    parser.add_argument("--timeout", type=float, metavar="S", help="give up after this many seconds")
    parser.add_argument("--json", action="store_true", help="print metrics.json as the last stdout line")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    parser.add_argument("--console", type=int, nargs="?", const=8080, default=None, metavar="PORT",
                        help="serve the operator's web console on http://127.0.0.1:PORT/ (default 8080)")
    parser.add_argument("--foxglove", type=int, default=None, metavar="PORT",
                        help="serve the scene live to Foxglove on ws://127.0.0.1:PORT")
    parser.add_argument("--on-failure", choices=ON_FAILURE, default="continue",
                        help="a process dies: continue (report a dead robot, restart the router and the lab; "
                             "default) or stop the run")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--fleet", type=Path, required=True, help="fleet file (TOML)")
    add_common(parser)


def check(args: argparse.Namespace) -> None:
    for name in ("delay", "jitter", "timeout"):
        value = getattr(args, name)
        if value is not None and not value >= 0:
            raise UserError(f"--{name} must be a non-negative number")
    for name in ("console", "foxglove"):
        port = getattr(args, name)
        if port is not None and not 1 <= port <= 65535:
            raise UserError(f"--{name} {port}: a TCP port is 1..65535")
    if args.console is not None and args.console == args.foxglove:
        raise UserError("--console and --foxglove need two different ports")
    if args.loss is not None and not 0 <= args.loss < 1:
        raise UserError("--loss must be a probability in [0, 1)")
    if not args.fleet.exists():
        raise UserError(f"fleet file {args.fleet}: no such file")


def run(args: argparse.Namespace) -> int:
    check(args)
    stop = threading.Event()
    previous = signal.signal(signal.SIGTERM, lambda *_: stop.set())
    options = LaunchOptions(
        fleet_path=args.fleet, out_dir=args.out, delay_ms=args.delay, jitter_ms=args.jitter, loss=args.loss,
        timeout_s=args.timeout, progress=not args.quiet, on_failure=args.on_failure,
        console_port=args.console, foxglove_port=args.foxglove,
    )
    try:
        result = run_launch(options, stop)
    finally:
        signal.signal(signal.SIGTERM, previous)
    metrics = result.metrics or {}
    print(f"run folder: {result.run_dir}")
    print(f"outcome: {result.outcome}")
    if result.outcome != "completed":
        print(result.detail)
    for failure in result.launch.get("failures", []):
        print(f"died: {failure['process']} (pid {failure['pid']}, {failure['how']}) at {failure['t_s']:g} s")
    if result.launch.get("restarts"):
        print("restarted: " + ", ".join(f"{name} x{n}" for name, n in result.launch["restarts"].items()))
    for key in ("robots", "robots_at_goal", "collisions", "min_sep_robot_robot_m", "min_sep_robot_human_m",
                "teb_violations", "mission_time_s", "plan_ms_p50", "replan_hz_min", "replan_hz_mean_min",
                "planning_cycles_missed",
                "tracking_period_p99_ms_max", "tracking_period_max_ms", "message_age_ms_p99"):
        if key in metrics:
            print(f"{key}: {metrics[key]}")
    if args.json:
        print(json.dumps({"outcome": result.outcome, **metrics}, separators=(",", ":")))
    return 0 if result.outcome == "completed" else 1
