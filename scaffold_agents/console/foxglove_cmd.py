"""``scaffold foxglove --fleet F --port P``: the fleet's scene live over Foxglove's WebSocket protocol.

Open Foxglove, "Open connection", "Foxglove WebSocket", ``ws://127.0.0.1:P``; add a 3D panel
(topics ``/scene`` and ``/tf``) and a Log panel (``/planner``). The messages are the ones the
recorder writes into log.mcap (console/foxglove_scene.py), served by foxglove-sdk's own server.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
import time

import foxglove
from foxglove.channels import FrameTransformsChannel, LogChannel, SceneUpdateChannel

from scaffold_agents.console.console_cmd import check_port, cpu_line
from scaffold_agents.console.fleet_view import FleetView
from scaffold_agents.console.foxglove_scene import PLANNER_TOPIC, SCENE_TOPIC, TF_TOPIC, SceneBuilder
from scaffold_agents.errors import UserError
from scaffold_agents.runtime.config import Fleet, load_fleet
from scaffold_agents.runtime.transport import Transport

HOST = "127.0.0.1"
log = logging.getLogger("scaffold.foxglove")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--fleet", required=True, help="fleet file (TOML)")
    parser.add_argument("--port", type=int, default=8765, help="WebSocket port on 127.0.0.1 (default 8765)")
    parser.add_argument("--rate", type=float, default=10.0, metavar="HZ", help="scene updates per second (default 10)")
    parser.add_argument("--connect", action="append", metavar="ENDPOINT", help="zenoh endpoint instead of the fleet's")
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: until Ctrl-C)")


class LiveScene:
    """foxglove-sdk channels in their own context, fed from a FleetView at a fixed rate."""

    def __init__(self, fleet: Fleet, view: FleetView, context: foxglove.Context) -> None:
        self.view = view
        self.builder = SceneBuilder(fleet)
        self.scene = SceneUpdateChannel(SCENE_TOPIC, context=context)
        self.tf = FrameTransformsChannel(TF_TOPIC, context=context)
        self.planner = LogChannel(PLANNER_TOPIC, context=context)
        self.published = 0

    def publish(self) -> None:
        snapshot = self.view.snapshot(time.time())
        stamp_ns = int(snapshot.t * 1e9)
        self.scene.log(self.builder.scene(snapshot), log_time=stamp_ns)
        self.tf.log(self.builder.transforms(snapshot), log_time=stamp_ns)
        for line in self.builder.planner_logs(snapshot):
            self.planner.log(line, log_time=stamp_ns)
        self.published += 1


def _serve(scene: LiveScene, period_s: float, stop: threading.Event, deadline: float | None) -> None:
    next_at = time.monotonic()
    while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
        try:
            scene.publish()
        except Exception:  # one bad frame must not end the bridge; say so and go on
            log.exception("a scene update failed")
        next_at += period_s
        stop.wait(max(0.0, next_at - time.monotonic()))


def run(args: argparse.Namespace) -> int:
    check_port(args.port)
    if not 0.5 <= args.rate <= 50:
        raise UserError("--rate must be between 0.5 and 50 Hz")
    if args.duration is not None and not args.duration > 0:
        raise UserError("--duration must be positive")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s foxglove %(name)s %(levelname)s: %(message)s")
    fleet = load_fleet(args.fleet)
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    started_wall, started_cpu = time.monotonic(), time.process_time()
    identity = os.environ.get("SCAFFOLD_IDENTITY") or "monitor"
    context = foxglove.Context()
    try:
        with Transport.open(fleet.zenoh, connect=args.connect, identity=identity) as transport:
            view = FleetView(fleet)
            view.subscribe(transport)
            scene = LiveScene(fleet, view, context)
            try:
                server = foxglove.start_server(name=f"scaffold {fleet.name}", host=HOST, port=args.port,
                                               context=context)
            except Exception as exc:  # the sdk raises its own error types for a taken port
                raise UserError(f"cannot serve Foxglove on {HOST}:{args.port}: {exc}") from None
            try:
                print(f"scaffold foxglove: ws://{HOST}:{args.port} (fleet {fleet.name})", file=sys.stderr, flush=True)
                deadline = None if args.duration is None else time.monotonic() + args.duration
                _serve(scene, 1.0 / args.rate, stop, deadline)
            finally:
                server.stop()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    print(cpu_line("foxglove", time.process_time() - started_cpu, time.monotonic() - started_wall),
          file=sys.stderr, flush=True)
    return 0
