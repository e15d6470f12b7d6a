"""``scaffold foxglove --fleet F --port P``: the fleet's scene live over Foxglove's WebSocket protocol.

Open Foxglove, "Open connection", "Foxglove WebSocket", ``ws://127.0.0.1:P``; add a 3D panel
(topics ``/scene`` and ``/tf``) and a Log panel (``/planner``). The messages are the ones the
recorder writes into log.mcap (console/foxglove_scene.py), served by foxglove-sdk's own server.
``scaffold console --foxglove P`` serves the same beside the web console, in one process.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys

from scaffold_agents.console.fleet_view import FleetView
from scaffold_agents.console.foxglove_live import FoxgloveBridge
from scaffold_agents.console.process import CpuMeter, check_duration, check_port, stopped_by_signals, wait
from scaffold_agents.errors import UserError
from scaffold_agents.runtime.config import load_fleet
from scaffold_agents.runtime.transport import Transport


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--fleet", required=True, help="fleet file (TOML)")
    parser.add_argument("--port", type=int, default=8765, help="WebSocket port on 127.0.0.1 (default 8765)")
    parser.add_argument("--rate", type=float, default=10.0, metavar="HZ", help="scene updates per second (default 10)")
    parser.add_argument("--connect", action="append", metavar="ENDPOINT", help="zenoh endpoint instead of the fleet's")
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: until Ctrl-C)")


def run(args: argparse.Namespace) -> int:
    check_port("--port", args.port)
    check_duration(args.duration)
    if not 0.5 <= args.rate <= 50:
        raise UserError("--rate must be between 0.5 and 50 Hz")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s foxglove %(name)s %(levelname)s: %(message)s")
    fleet = load_fleet(args.fleet)
    meter = CpuMeter()
    with stopped_by_signals() as stop:
        identity = os.environ.get("SCAFFOLD_IDENTITY") or "monitor"
        with Transport.open(fleet.zenoh, connect=args.connect, identity=identity) as transport:
            view = FleetView(fleet)
            view.subscribe(transport)
            with FoxgloveBridge(fleet, view, args.port, args.rate) as bridge:
                print(f"scaffold foxglove: {bridge.url} (fleet {fleet.name})", file=sys.stderr, flush=True)
                wait(stop, args.duration)
    print(meter.line("foxglove"), file=sys.stderr, flush=True)
    return 0
