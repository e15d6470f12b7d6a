"""``scaffold robot --fleet F --id ID``: one robot, one OS process.

Threads: zenoh's callback threads feed the node; a tracking thread ticks at the
tracking rate; a planning thread ticks at the planning rate and publishes the
status; the main thread owns the drone link (connect, watch, reconnect) and
the signals (SIGINT/SIGTERM land first, then exit). How the node is run (its
start, the loops' schedule, when to land) is :mod:`scaffold_agents.robot.runner`'s,
shared with the fast-time harness; this module is the real-world wiring.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
import time

from scaffold_agents.errors import UserError
from scaffold_agents.robot.blocks import build_blocks
from scaffold_agents.robot.crazyflie_link import (
    CrazyflieLink,
    LinkError,
    TocCacheError,
    default_toc_cache_dir,
    prepare_toc_cache,
)
from scaffold_agents.robot.node import Blocks, NodeOptions, RobotNode
from scaffold_agents.robot.planning_worker import PlanningWorker, WorkerError
from scaffold_agents.robot.runner import (
    Schedule,
    bring_up,
    land_on_signal,
    missions_ended,
    planning_period_s,
    planning_step,
    tracking_period_s,
)
from scaffold_agents.runtime.bus import WallClock
from scaffold_agents.runtime.config import Fleet, load_fleet
from scaffold_agents.runtime.realtime import COMMS_PRIORITY, make_realtime
from scaffold_agents.runtime.transport import Impairment, Transport

log = logging.getLogger("scaffold.robot")

LAND_TIMEOUT_S = 20.0
RECONNECT_WITHIN_S = 5.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--fleet", required=True, help="fleet file (TOML)")
    parser.add_argument("--id", required=True, help="this robot's id in the fleet file")
    parser.add_argument("--connect", action="append", metavar="ENDPOINT",
                        help="zenoh endpoint to connect to instead of the fleet file's (repeatable)")
    parser.add_argument("--listen", action="append", metavar="ENDPOINT", help="zenoh endpoint to listen on")
    parser.add_argument("--loss", type=float, default=0.0, metavar="P",
                        help="drop this fraction of incoming messages (network impairment for tests)")
    parser.add_argument("--wait-for-takeoff", action="store_true",
                        help="stay on the pad until a takeoff or goto command arrives")
    toc = parser.add_mutually_exclusive_group()
    toc.add_argument("--toc-cache", metavar="DIR",
                     help="cflib's TOC cache, created if missing (default $SCAFFOLD_CACHE_DIR/cflib-toc, "
                          "else $XDG_CACHE_HOME or ~/.cache, /scaffold-agents/cflib-toc)")
    toc.add_argument("--no-toc-cache", action="store_true",
                     help="no TOC cache: download the TOCs at every connect")
    parser.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])


def toc_cache_from_args(args: argparse.Namespace) -> str | None:
    """The TOC cache directory to give cflib (created and checked), or None if turned off."""
    if args.no_toc_cache:
        return None
    try:
        return prepare_toc_cache(args.toc_cache or default_toc_cache_dir())
    except TocCacheError as exc:
        raise UserError(f"robot {args.id}: {exc}; choose another with --toc-cache DIR "
                        "or run without one (--no-toc-cache)") from None


# The tracking loop above every other thread of the process (see run()).
REALTIME_PRIORITY_TRACKING = 10
REALTIME_PRIORITY_THREADS = COMMS_PRIORITY


class _Loop(threading.Thread):
    """Calls ``fn`` on the runner's schedule (every ``period_s``; a tick that overruns is not made up)."""

    def __init__(self, name: str, period_s: float, fn, stop: threading.Event, realtime: bool = False) -> None:
        super().__init__(name=name, daemon=True)
        self.period_s = period_s
        self.fn = fn
        self.stop = stop
        self.realtime = realtime
        self.errors = 0

    def run(self) -> None:
        if self.realtime:
            make_realtime(f"{self.name} loop", priority=REALTIME_PRIORITY_TRACKING)
        schedule = Schedule(self.period_s, time.monotonic())
        while not self.stop.is_set():
            try:
                self.fn()
            except Exception:
                self.errors += 1
                log.exception("%s tick failed", self.name)
            schedule.ticked(time.monotonic())
            delay = schedule.next_s - time.monotonic()
            if delay > 0:
                time.sleep(delay)


class _Signals:
    """SIGINT/SIGTERM: each is counted (a second one gives up a landing) and sets ``stop``."""

    def __init__(self) -> None:
        self.stop = threading.Event()
        self.count = 0

    def install(self) -> None:
        signal.signal(signal.SIGINT, self._on_signal)
        signal.signal(signal.SIGTERM, self._on_signal)

    def _on_signal(self, signum, frame) -> None:
        self.count += 1
        self.stop.set()


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=args.log_level, format=f"%(asctime)s {args.id} %(name)s %(levelname)s: %(message)s")
    logging.getLogger("cflib").setLevel(logging.WARNING)
    fleet = load_fleet(args.fleet)
    robot = fleet.robot(args.id)
    if not 0 <= args.loss < 1:
        raise UserError("--loss must be a probability in [0, 1)")
    # Before the slow start-up below: a bad cache directory is a one-line error at once.
    toc_cache = toc_cache_from_args(args)
    log.info("cflib TOC cache: %s", toc_cache or "off")
    # Short GIL slices: the tracking thread must not wait behind the planner for long.
    sys.setswitchinterval(0.0005)
    signals = _Signals()
    signals.install()
    worker, blocks = _planning_blocks(args, fleet)
    # Every thread that can hold the GIL the tracking loop waits for (zenoh's and cflib's
    # callbacks, the planning loop) must not sit preempted behind other processes while
    # holding it: the threads created from here on inherit a real-time priority below the
    # tracking loop's. The planning worker drops it again (planning_worker.make_normal).
    make_realtime("robot process threads", priority=REALTIME_PRIORITY_THREADS)
    transport = Transport.open(fleet.zenoh, connect=args.connect, listen=args.listen,
                               identity=os.environ.get("SCAFFOLD_IDENTITY") or f"robot-{args.id}")
    link = CrazyflieLink(robot.uri, cache_dir=toc_cache)
    node = RobotNode(fleet, args.id, clock=WallClock(), bus=transport, link=link, blocks=blocks,
                     options=NodeOptions(auto_start=not args.wait_for_takeoff,
                                         impairment=Impairment(loss=args.loss) if args.loss else None))
    bring_up(node)
    try:
        return _fly(node, link, signals)
    finally:
        node.status_tick(force=True)
        node.planning_tick()  # a last plan (grounded / estopped) so peers know where we stay
        time.sleep(0.1)
        link.close()
        transport.close()
        worker.close()


def _planning_blocks(args: argparse.Namespace, fleet: Fleet) -> tuple[PlanningWorker, Blocks]:
    """The planning worker process, and the blocks that plan through it."""
    log.info("computing or loading the tracking error bound; starting the planning worker")
    try:
        worker = PlanningWorker(str(args.fleet), args.id)
    except WorkerError as exc:
        raise UserError(f"robot {args.id}: {exc}") from None
    blocks = build_blocks(fleet, args.id, planning=worker)
    log.info("TEB %s m", [round(float(v), 3) for v in blocks.tracking_error_bound_m])
    return worker, blocks


def _fly(node: RobotNode, link: CrazyflieLink, signals: _Signals) -> int:
    """Connect the drone, run the two loops until the mission fails or a signal comes (then land), stop them."""
    loops_stop = threading.Event()
    loops: list[_Loop] = []
    try:
        _connect_with_retries(link, node, signals.stop, RECONNECT_WITHIN_S * 2)
        if signals.stop.is_set():
            return 0
        loops = [_Loop("tracking", tracking_period_s(node.fleet), node.tracking_tick, loops_stop, realtime=True),
                 _Loop("planning", planning_period_s(node.fleet), lambda: planning_step(node), loops_stop)]
        for loop in loops:
            loop.start()
        exit_code = _supervise(node, link, signals.stop)
        if signals.count and land_on_signal(node):
            exit_code = _wait_for_landing(node, signals)
        return exit_code
    except LinkError as exc:
        node.mission.fail(str(exc))
        log.error("%s", exc)
        return 3
    finally:
        loops_stop.set()
        for loop in loops:
            loop.join(timeout=2.0)


def _connect_with_retries(link: CrazyflieLink, node: RobotNode, stop: threading.Event, within_s: float) -> None:
    deadline = time.monotonic() + within_s
    while not stop.is_set():
        try:
            link.connect()
            link.configure_for_mocap()
            return
        except LinkError as exc:
            if time.monotonic() > deadline:
                raise
            log.warning("%s; retrying", exc)
            node.status_tick(force=True)
            stop.wait(0.5)


def _supervise(node: RobotNode, link: CrazyflieLink, stop: threading.Event) -> int:
    """Watch the link until the mission ends or we are told to stop; reconnect a dropped link."""
    while not stop.wait(0.05):
        # A landed robot stays up, grounded and ready for new commands; only a failure ends it.
        if node.mission.mode == "failed":
            return 3
        try:
            reason = link.lost_reason
        except Exception:  # a bug here must not take the process (and the drone) down
            log.exception("checking the link failed")
            continue
        if reason is None:
            continue
        log.warning("link to %s lost (%s): reconnecting", link.uri, reason)
        lost_at = time.monotonic()
        link.close()
        while time.monotonic() - lost_at < RECONNECT_WITHIN_S and not stop.is_set():
            try:
                link.connect()
                log.info("link back after %.2f s", time.monotonic() - lost_at)
                break
            except LinkError as exc:
                log.warning("%s", exc)
        else:
            if not stop.is_set():
                node.mission.fail(f"link lost and not back within {RECONNECT_WITHIN_S:.0f} s: {reason}")
                node.status_tick(force=True)
                return 3
    return 0


def _wait_for_landing(node: RobotNode, signals: _Signals) -> int:
    """SIGINT/SIGTERM in flight began a landing where we are: wait for it (the loops keep running), then exit.

    A second signal gives up on the landing: the loops stop and the drone's
    watchdog levels it out and cuts the motors.
    """
    log.info("signal received in flight: landing before exit")
    first = signals.count
    deadline = time.monotonic() + LAND_TIMEOUT_S
    while time.monotonic() < deadline and signals.count == first:
        if missions_ended([node]):
            return 0
        time.sleep(0.05)
    log.warning("landing not finished (%s): giving up", node.mission.mode)
    return 4
