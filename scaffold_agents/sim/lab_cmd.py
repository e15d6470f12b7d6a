"""``scaffold sim --fleet F``: the simulated lab (docs/design.md section 2).

One process serves every ``udp://`` robot of the fleet as a Crazyflie that
the real cflib connects to, simulates the humans, and publishes mocap and
ground truth on Zenoh with the fleet's ``[zenoh]`` settings. It prints a
status line to stderr every ``--status-every`` seconds (with its own CPU
use) and a summary when it stops (Ctrl-C, SIGTERM, or ``--duration``).
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import time
from types import FrameType

from scaffold_agents.errors import UserError
from scaffold_agents.runtime.config import load_fleet
from scaffold_agents.runtime.realtime import make_realtime
from scaffold_agents.sim.lab import Lab
from scaffold_agents.sim.supervisor import State

log = logging.getLogger("scaffold.sim")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--fleet", required=True, metavar="FILE", help="the fleet file (TOML)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="stop after S seconds (default: run until interrupted)")
    parser.add_argument("--no-zenoh", action="store_true", help="serve the Crazyflies only: no mocap or truth on Zenoh")
    parser.add_argument("--mode", choices=["peer", "client", "router"], default=None,
                        help="override the fleet's zenoh mode")
    parser.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                        help="zenoh endpoint to connect to (repeatable; overrides the fleet file)")
    parser.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                        help="zenoh endpoint to listen on (repeatable; overrides the fleet file)")
    parser.add_argument("--status-every", type=float, default=10.0, metavar="S",
                        help="seconds between status lines on stderr (0: none)")
    parser.add_argument("--log-level", default="warning", choices=["debug", "info", "warning", "error"])


def _status_line(lab: Lab, wall_s: float, cpu_s: float) -> str:
    core = lab.core
    states = []
    for robot_id, fw in zip(core.robot_ids, core.firmwares):
        state = State(fw.supervisor.state).name.lower()
        link = next(link for link in lab.server.links if link.robot_id == robot_id)
        peer = "linked" if link.peer is not None and core.t - link.last_heard < 1.0 else "no link"
        lost = f" lost={link.stats.lost}" if link.stats.lost else ""  # an injected radio loss (sim/control.py)
        states.append(f"{robot_id} {state} z={core.drones.truth.position[fw.index, 2]:.2f} {peer}{lost}")
    published = ""
    if lab.sink is not None and hasattr(lab.sink, "published"):
        published = " poses=%d truths=%d" % (lab.sink.published["pose"], lab.sink.published["truth"])
    cpu = 100.0 * cpu_s / wall_s if wall_s > 0 else 0.0
    return (f"sim t={wall_s:.0f}s cpu={cpu:.1f}% frames={lab.mocap.frames_captured}{published} "
            f"max_lag={1000 * lab.max_lag_s:.1f}ms | " + "; ".join(states))


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=getattr(logging, args.log_level.upper()), format="%(name)s: %(message)s")
    fleet = load_fleet(args.fleet)
    if not any(r.simulated for r in fleet.robots):
        raise UserError(f"fleet file {args.fleet}: no robot has a udp:// URI, so there is nothing to simulate")
    sink = None
    if not args.no_zenoh:
        from scaffold_agents.runtime.transport import Transport
        from scaffold_agents.sim.sink import ZenohSink

        transport = Transport.open(fleet.zenoh, mode=args.mode, connect=args.connect, listen=args.listen,
                                   identity=os.environ.get("SCAFFOLD_IDENTITY") or "lab")
        sink = ZenohSink(transport, fleet)
    try:
        lab = Lab(fleet, sink=sink)
    except BaseException:
        if sink is not None:
            sink.close()
        raise

    def stop(signum: int, frame: FrameType | None) -> None:
        lab._stop.set()

    previous = {signum: signal.signal(signum, stop) for signum in (signal.SIGINT, signal.SIGTERM)}
    wall0, cpu0 = time.monotonic(), time.process_time()
    udp = ", ".join(f"{link.robot_id}@{link.address[0]}:{link.address[1]}" for link in lab.server.links)
    print(f"scaffold sim: {len(lab.core.robot_ids)} Crazyflies ({udp}), {len(lab.core.human_ids)} humans, "
          f"mocap {fleet.mocap.rate_hz:g} Hz" + ("" if sink is None else f" on zenoh ({fleet.zenoh.mode})"),
          file=sys.stderr, flush=True)
    # The lab is the world: its physics must not fall behind because the robots are busy.
    make_realtime("simulated lab")
    try:
        end = None if args.duration is None else wall0 + args.duration
        next_status = wall0 + args.status_every if args.status_every > 0 else float("inf")
        while not lab._stop.is_set():
            now = time.monotonic()
            if end is not None and now >= end:
                break
            chunk = min(next_status, end if end is not None else float("inf")) - now
            lab.run(duration_s=max(0.0, min(chunk, 3600.0)))
            now = time.monotonic()
            if now >= next_status:
                next_status += args.status_every
                print(_status_line(lab, now - wall0, time.process_time() - cpu0), file=sys.stderr, flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        wall, cpu = time.monotonic() - wall0, time.process_time() - cpu0
        print(_status_line(lab, wall, cpu), file=sys.stderr, flush=True)
        lab.close()
    return 0
