"""``scaffold console --fleet F``: the operator's web page for a running fleet, on 127.0.0.1.

    scaffold console --fleet deploy/pair.toml --port 8080     # then open http://127.0.0.1:8080/
    scaffold console --run runs/20260101-120000-pair            # replay a run: play, pause, scrub

Reads mocap, plans, statuses and the robots' liveliness over one zenoh session; its buttons send
the same Commands as ``scaffold command``, as the operator ``--sender`` (on a TLS fleet with the
certificate ``operator-<sender>``). ``--foxglove PORT`` also serves the scene to Foxglove from the
same session (console/foxglove_live.py). Stops on Ctrl-C or SIGTERM and prints its CPU time.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import sys
from pathlib import Path

from scaffold_agents.console.fleet_view import FleetView
from scaffold_agents.console.foxglove_live import FoxgloveBridge
from scaffold_agents.console.live import LiveSource
from scaffold_agents.console.orders import Orders
from scaffold_agents.console.process import HOST, CpuMeter, check_duration, check_port, stopped_by_signals, wait
from scaffold_agents.console.replay import ReplaySource
from scaffold_agents.console.web import WebServer, make_app
from scaffold_agents.errors import UserError
from scaffold_agents.operator.command_cmd import sender_and_identity
from scaffold_agents.runtime.config import load_fleet
from scaffold_agents.runtime.transport import Transport


def add_arguments(parser: argparse.ArgumentParser) -> None:
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--fleet", help="fleet file (TOML) of a running fleet")
    source.add_argument("--run", type=Path, metavar="RUN", help="replay a run folder's log.mcap (play, pause, scrub)")
    parser.add_argument("--port", type=int, default=8080, help="port on 127.0.0.1 (default 8080)")
    parser.add_argument("--foxglove", type=int, metavar="PORT",
                        help="also serve the scene to Foxglove on ws://127.0.0.1:PORT (same session)")
    parser.add_argument("--sender", help="the operator the orders are from (default: the user name)")
    parser.add_argument("--identity", help="certificate name on a TLS fleet (default operator-SENDER)")
    parser.add_argument("--connect", action="append", metavar="ENDPOINT", help="zenoh endpoint instead of the fleet's")
    parser.add_argument("--read-only", action="store_true", help="show the fleet, send no orders")
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: until Ctrl-C)")


def _check(args: argparse.Namespace) -> None:
    check_port("--port", args.port)
    if args.foxglove is not None:
        check_port("--foxglove", args.foxglove)
        if args.foxglove == args.port:
            raise UserError("--port and --foxglove need two different ports")
    check_duration(args.duration)


def _replay(args: argparse.Namespace) -> int:
    """A recorded run: no zenoh, no orders; the page gets a timeline."""
    if args.foxglove is not None:
        raise UserError("--foxglove serves a live fleet; open a run's log.mcap in Foxglove itself")
    print(f"scaffold console: reading {args.run} ...", file=sys.stderr, flush=True)
    source = ReplaySource(args.run)
    with stopped_by_signals() as stop, WebServer(make_app(source), HOST, args.port) as server:
        print(f"scaffold console: {server.url} (replay of {args.run}, {len(source.frames)} frames, "
              f"{source.times[-1] - source.times[0]:.1f} s)", file=sys.stderr, flush=True)
        wait(stop, args.duration)
    return 0


def run(args: argparse.Namespace) -> int:
    _check(args)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s console %(name)s %(levelname)s: %(message)s")
    if args.run is not None:
        return _replay(args)
    fleet = load_fleet(args.fleet)
    sender, identity = sender_and_identity(fleet, args.sender, args.identity or os.environ.get("SCAFFOLD_IDENTITY"))
    meter = CpuMeter()
    view = FleetView(fleet)
    with stopped_by_signals() as stop, contextlib.ExitStack() as resources:
        transport = resources.enter_context(Transport.open(fleet.zenoh, connect=args.connect, identity=identity))
        view.subscribe(transport)
        orders = None if args.read_only else Orders(transport, fleet, sender).order
        server = resources.enter_context(WebServer(make_app(LiveSource(fleet, view), orders), HOST, args.port))
        bridge = "" if args.foxglove is None else \
            f", Foxglove on {resources.enter_context(FoxgloveBridge(fleet, view, args.foxglove)).url}"
        print(f"scaffold console: {server.url} (fleet {fleet.name}, orders as {sender}"
              f"{', read-only' if args.read_only else ''}){bridge}", file=sys.stderr, flush=True)
        wait(stop, args.duration)
    print(meter.line("console"), file=sys.stderr, flush=True)
    return 0
