"""``scaffold mocap --fleet F --system TYPE --host H``: a real motion-capture system on Zenoh.

Every rigid body that is a robot or human of the fleet is republished as a
``wire.Pose`` on ``scaffold/<fleet>/mocap/<id>``, exactly as the simulated lab
publishes it, so nothing downstream changes. ``--system mock`` serves every
robot and human of the fleet file at its start position through the
package's own mock backend. How to point it at each system:
docs/deploy.md, "Motion capture".
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import signal
import sys
import threading

from scaffold_agents.errors import UserError
from scaffold_agents.mocap.bridge import Bridge, BridgeSettings
from scaffold_agents.mocap.geometry import FrameTransform
from scaffold_agents.mocap.naming import BodyMap, parse_map, valid_identifier
from scaffold_agents.mocap.status import status_key
from scaffold_agents.mocap.systems import SYSTEMS, backend_options, connect, parse_options
from scaffold_agents.mocap.tracker import FrameProcessor, TrackerSettings
from scaffold_agents.runtime import keys
from scaffold_agents.runtime.config import load_fleet
from scaffold_agents.runtime.transport import Transport


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--fleet", required=True, metavar="FILE", help="the fleet file (TOML)")
    parser.add_argument("--system", required=True, choices=list(SYSTEMS), metavar="TYPE",
                        help="the mocap system: " + ", ".join(SYSTEMS))
    parser.add_argument("--host", default="", metavar="H",
                        help="the mocap server's address (vrpn: host[:port]); not needed for mock")
    parser.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                        help="a backend option passed to motioncapture.connect, e.g. port_command=1510, "
                             "interface_ip=10.0.0.2 (repeatable; see docs/deploy.md)")
    parser.add_argument("--map", action="append", default=[], metavar="NAME=ID[,NAME=ID]",
                        help="rigid-body name -> robot/human id, when the mocap names differ from the fleet's "
                             "(repeatable); unmapped ids match bodies of the same name")
    parser.add_argument("--name", default="mocap", help="this bridge's name in its status key (default mocap)")
    parser.add_argument("--latency-ms", type=float, default=None,
                        help="camera exposure -> frame delivered, subtracted from the arrival time "
                             "(default: the fleet's [mocap] latency_s; 0 for mock)")
    parser.add_argument("--rate-hz", type=float, default=None,
                        help="the system's frame rate, for the status and the mock (default: [mocap] rate_hz)")
    frame = parser.add_argument_group("frame of reference (mocap -> fleet world frame)")
    frame.add_argument("--origin", default="0,0,0", metavar="X,Y,Z",
                       help="where the mocap origin lies in the fleet's frame, metres (default 0,0,0)")
    frame.add_argument("--yaw-deg", type=float, default=0.0,
                       help="the mocap x axis's heading in the fleet's frame, degrees counter-clockwise")
    frame.add_argument("--up", choices=("z", "y"), default="z",
                       help="the mocap system's vertical axis (y: Motive's default; prefer streaming Z up)")
    tuning = parser.add_argument_group("tracking")
    tuning.add_argument("--lost-after-ms", type=float, default=100.0,
                        help="report a body lost after this long out of the frames (default 100)")
    tuning.add_argument("--frozen-after-ms", type=float, default=None,
                        help="treat a bit-identical pose as not seen after this long (default 500; 0 = off; "
                             "off for mock, whose bodies never move)")
    tuning.add_argument("--velocity-window-ms", type=float, default=50.0,
                        help="least-squares velocity window (default 50)")
    tuning.add_argument("--max-speed", type=float, default=10.0,
                        help="a faster jump between frames resets the velocity estimate, m/s (default 10)")
    health = parser.add_argument_group("connection and status")
    health.add_argument("--frame-timeout", type=float, default=1.0,
                        help="no frame with a body for this long (s) = connection lost (default 1)")
    health.add_argument("--connect-timeout", type=float, default=None,
                        help="give up a connection attempt after this long (s) and retry (default 5; "
                             "vicon: none, its SDK retries by itself)")
    health.add_argument("--status-period", type=float, default=1.0, help="status every this many seconds (default 1)")
    health.add_argument("--quiet", action="store_true", help="no status line on the console (still on Zenoh)")
    health.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    net = parser.add_argument_group("zenoh (default: the fleet file's [zenoh])")
    net.add_argument("--mode", choices=("peer", "client", "router"), default=None)
    net.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                     help="connect to this endpoint, e.g. tcp/10.0.0.5:7447 (repeatable)")
    net.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                     help="listen on this endpoint (repeatable)")


def _vector(text: str, what: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise UserError(f"{what} {text!r}: expected three numbers X,Y,Z")
    return values


def _positive(value: float | None, what: str, allow_zero: bool = False) -> None:
    if value is not None and not (math.isfinite(value) and (value >= 0 if allow_zero else value > 0)):
        raise UserError(f"{what} must be {'non-negative' if allow_zero else 'positive'}, got {value}")


def build(args: argparse.Namespace, console=None) -> tuple[Bridge, Transport]:
    """Everything ``run`` starts, from the parsed arguments (raises UserError for bad input)."""
    fleet = load_fleet(args.fleet)
    system = args.system
    mock = system == "mock"
    for value, what, zero in ((args.latency_ms, "--latency-ms", True), (args.rate_hz, "--rate-hz", False),
                              (args.lost_after_ms, "--lost-after-ms", False),
                              (args.frozen_after_ms, "--frozen-after-ms", True),
                              (args.velocity_window_ms, "--velocity-window-ms", False),
                              (args.max_speed, "--max-speed", False), (args.frame_timeout, "--frame-timeout", False),
                              (args.connect_timeout, "--connect-timeout", False),
                              (args.status_period, "--status-period", False), (args.duration, "--duration", True)):
        _positive(value, what, zero)
    if not valid_identifier(args.name):
        raise UserError(f"--name {args.name!r}: must be an id (letters, digits, _ and -, starting with a letter)")
    rate_hz = args.rate_hz if args.rate_hz is not None else fleet.mocap.rate_hz
    latency_s = (args.latency_ms / 1e3) if args.latency_ms is not None else (0.0 if mock else fleet.mocap.latency_s)
    frozen_s = (args.frozen_after_ms / 1e3) if args.frozen_after_ms is not None else (0.0 if mock else 0.5)
    options = backend_options(system, args.host or None, fleet, parse_options(args.option), rate_hz)
    body_map = BodyMap.from_fleet(fleet, parse_map(args.map))
    transform = FrameTransform(_vector(args.origin, "--origin"), math.radians(args.yaw_deg), args.up)
    settings = TrackerSettings(
        source=system, latency_s=latency_s, lost_after_s=args.lost_after_ms / 1e3, frozen_after_s=frozen_s,
        drop_repeated_frames=not mock,
        velocity_window_s=args.velocity_window_ms / 1e3, max_speed_mps=args.max_speed,
    )
    processor = FrameProcessor(body_map, settings, transform, fleet.arena)
    info = SYSTEMS[system]
    bridge_settings = BridgeSettings(
        fleet=fleet.name, system=system, host=options.get("hostname", ""), name=args.name,
        expected_rate_hz=rate_hz, status_period_s=args.status_period, frame_timeout_s=args.frame_timeout,
        connect_timeout_s=args.connect_timeout if args.connect_timeout is not None else (
            math.inf if info.connect_retries else 5.0),
        reopen_in_process=not info.singleton, exclusive=info.exclusive, max_stuck_calls=info.max_stuck_calls,
    )
    transport = Transport.open(fleet.zenoh, mode=args.mode, connect=args.connect, listen=args.listen,
                               identity=os.environ.get("SCAFFOLD_IDENTITY") or "mocap")
    bridge = Bridge(processor, lambda: connect(system, options), transport, bridge_settings, console=console)
    return bridge, transport


def run(args: argparse.Namespace) -> int:
    if not logging.getLogger().handlers:
        logging.basicConfig(level=logging.INFO, format="scaffold mocap: %(message)s", stream=sys.stderr)

    def console(line: str) -> None:
        if not args.quiet:
            print(line, file=sys.stderr, flush=True)

    bridge, transport = build(args, console)
    s = bridge.settings
    print(f"scaffold mocap: {s.system} at {s.host or '-'} -> fleet {s.fleet!r}, "
          f"poses on {keys.mocap_all(s.fleet)}, status on {status_key(s.fleet, s.name)}; "
          f"bodies {bridge.processor.body_map.describe()}; declared latency "
          f"{bridge.processor.settings.latency_s * 1e3:g} ms", file=sys.stderr, flush=True)
    stop = threading.Event()
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda *_: stop.set())
    timer = None
    if args.duration is not None:
        timer = threading.Timer(args.duration, stop.set)
        timer.daemon = True
        timer.start()
    try:
        code = bridge.run(stop)
    finally:
        if timer is not None:
            timer.cancel()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        transport.close()
    if bridge.stuck_calls:
        # A thread is still inside the native library: interpreter shutdown would wait on it or
        # tear it down mid-call. Leave now; the OS reclaims the sockets.
        sys.stderr.flush()
        sys.stdout.flush()
        os._exit(code)
    return code
