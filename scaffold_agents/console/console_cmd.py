"""``scaffold console --fleet F``: the operator's web page for a running fleet, on 127.0.0.1.

    scaffold console --fleet deploy/pair.toml --port 8080     # then open http://127.0.0.1:8080/

Reads mocap, plans, statuses and the robots' liveliness over one zenoh session; its buttons send
the same Commands as ``scaffold command``, as the operator ``--sender`` (on a TLS fleet with the
certificate ``operator-<sender>``). Stops on Ctrl-C or SIGTERM and prints its CPU time.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
import time

from scaffold_agents.console.fleet_view import FleetView
from scaffold_agents.console.live import LiveSource
from scaffold_agents.console.orders import Orders
from scaffold_agents.console.web import WebServer, make_app
from scaffold_agents.errors import UserError
from scaffold_agents.operator.command_cmd import sender_and_identity
from scaffold_agents.runtime.config import load_fleet
from scaffold_agents.runtime.transport import Transport

HOST = "127.0.0.1"  # the console controls drones: never reachable from another machine


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--fleet", required=True, help="fleet file (TOML)")
    parser.add_argument("--port", type=int, default=8080, help="port on 127.0.0.1 (default 8080)")
    parser.add_argument("--sender", help="the operator the orders are from (default: the user name)")
    parser.add_argument("--identity", help="certificate name on a TLS fleet (default operator-SENDER)")
    parser.add_argument("--connect", action="append", metavar="ENDPOINT", help="zenoh endpoint instead of the fleet's")
    parser.add_argument("--read-only", action="store_true", help="show the fleet, send no orders")
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: until Ctrl-C)")


def check_port(port: int) -> None:
    if not 1 <= port <= 65535:
        raise UserError(f"--port {port}: a TCP port is 1..65535")


def _wait(stop: threading.Event, duration_s: float | None) -> None:
    deadline = None if duration_s is None else time.monotonic() + duration_s
    while not stop.is_set():
        remaining = None if deadline is None else deadline - time.monotonic()
        if remaining is not None and remaining <= 0:
            return
        stop.wait(0.5 if remaining is None else min(0.5, remaining))


def cpu_line(name: str, cpu_s: float, wall_s: float) -> str:
    """The line a launch greps for a part's cost (docs: the console's and bridge's CPU budget)."""
    share = 100.0 * cpu_s / wall_s if wall_s > 0 else 0.0
    return f"scaffold {name}: CPU {cpu_s:.2f} s over {wall_s:.1f} s ({share:.2f} % of one core)"


def run(args: argparse.Namespace) -> int:
    check_port(args.port)
    if args.duration is not None and not args.duration > 0:
        raise UserError("--duration must be positive")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s console %(name)s %(levelname)s: %(message)s")
    fleet = load_fleet(args.fleet)
    sender, identity = sender_and_identity(fleet, args.sender, args.identity or os.environ.get("SCAFFOLD_IDENTITY"))
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    started_wall, started_cpu = time.monotonic(), time.process_time()
    view = FleetView(fleet)
    try:
        with Transport.open(fleet.zenoh, connect=args.connect, identity=identity) as transport:
            view.subscribe(transport)
            orders = None if args.read_only else Orders(transport, fleet, sender).order
            with WebServer(make_app(LiveSource(fleet, view), orders), HOST, args.port) as server:
                print(f"scaffold console: {server.url} (fleet {fleet.name}, orders as {sender}"
                      f"{', read-only' if args.read_only else ''})", file=sys.stderr, flush=True)
                _wait(stop, args.duration)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    print(cpu_line("console", time.process_time() - started_cpu, time.monotonic() - started_wall),
          file=sys.stderr, flush=True)
    return 0
