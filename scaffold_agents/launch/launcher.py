"""``scaffold launch``: a whole fleet on localhost, one OS process per part.

Order of start: the router (if the fleet file names one), delay proxies (one
link per robot, if any delay is asked for), the recorder, the simulated lab, one
robot process per drone. Then it watches: robot statuses for progress, every
child for an unexpected death (what then: :mod:`scaffold_agents.launch.supervise`),
the clock for the timeout. The run ends when every robot whose process lives has
finished, or at the timeout. At the end it stops the robots first (they land),
then the rest, by PID, and writes ``launch.json`` and the report.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Set as AbstractSet
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import cast

from scaffold_agents.errors import UserError
from scaffold_agents.launch.processes import Child, ProcessGroup, scaffold_command, wait_crtp, wait_log_line, wait_tcp
from scaffold_agents.launch.supervise import Supervisor
from scaffold_agents.robot.mission import MISSION_ENDED
from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.config import Fleet, LinkDelay, load_fleet
from scaffold_agents.runtime.net import free_port
from scaffold_agents.runtime.transport import Received, Transport

# How long a live router or lab may take to answer. Each starts in a few seconds on a quiet
# machine; on a loaded one (two cores, a test suite beside it) the lab's imports and kernels
# took over 20 s. A child that exits is reported at once, whatever these are.
ROUTER_START_S = 30.0
LAB_START_S = 60.0
LAUNCH_NAME = "launch.json"  # what the launcher saw: outcome, deaths, restarts (metrics.json's "launch")


@dataclass
class LaunchOptions:
    fleet_path: Path
    out_dir: Path | None = None
    delay_ms: float | None = None
    jitter_ms: float | None = None
    loss: float | None = None
    timeout_s: float | None = None
    progress: bool = True
    robot_args: list[str] = field(default_factory=list)
    on_failure: str = "continue"  # or "stop" (launch/supervise.py)
    console_port: int | None = None  # the operator's web console (scaffold console) on 127.0.0.1
    foxglove_port: int | None = None  # the live Foxglove WebSocket bridge (scaffold foxglove)


@dataclass
class LaunchResult:
    run_dir: Path
    outcome: str  # "completed" | "timeout" | "child_died" | "interrupted"
    detail: str
    metrics: dict | None
    launch: dict = field(default_factory=dict)  # launch.json: failures, restarts, dead robots


def _endpoint_host_port(endpoint: str) -> tuple[str, int]:
    proto, _, address = endpoint.partition("/")
    host, _, port = address.rpartition(":")
    if proto not in ("tcp", "tls") or not host or not port.isdigit():
        raise UserError(f"the local launcher needs a tcp or tls router endpoint like tcp/127.0.0.1:7447, "
                        f"not {endpoint!r}")
    return host.strip("[]"), int(port)


def link_settings(fleet: Fleet, options: LaunchOptions) -> dict[str, LinkDelay]:
    """Per-robot link impairment: the fleet file's ``[[links]]``, overridden by the command line."""
    links = {link.robot: link for link in fleet.links}
    out: dict[str, LinkDelay] = {}
    for robot in fleet.robots:
        base = links.get(robot.id, LinkDelay(robot=robot.id))
        out[robot.id] = LinkDelay(
            robot=robot.id,
            delay_ms=base.delay_ms if options.delay_ms is None else options.delay_ms,
            jitter_ms=base.jitter_ms if options.jitter_ms is None else options.jitter_ms,
            loss=base.loss if options.loss is None else options.loss,
            control_port=base.control_port,
        )
        if out[robot.id].jitter_ms > out[robot.id].delay_ms:
            raise UserError(f"robot {robot.id}: jitter ({out[robot.id].jitter_ms} ms) cannot exceed delay "
                            f"({out[robot.id].delay_ms} ms)")
    return out


class Progress:
    """Robot statuses as the launcher sees them, and the lines it prints."""

    def __init__(self, fleet: Fleet, printing: bool) -> None:
        self.fleet = fleet
        self.printing = printing
        self.latest: dict[str, wire.Status] = {}
        self.milestones: dict[str, set[str]] = {r.id: set() for r in fleet.robots}
        self.started = time.monotonic()
        self._lock = threading.Lock()

    def elapsed(self) -> float:
        return time.monotonic() - self.started

    def say(self, text: str) -> None:
        if self.printing:
            print(f"[{self.elapsed():6.1f} s] {text}", file=sys.stderr, flush=True)

    def on_status(self, received: Received) -> None:
        status = cast(wire.Status, received.message)  # subscribed with expected=wire.Status
        if status.robot_id not in self.milestones:
            return
        with self._lock:
            self.latest[status.robot_id] = status
            seen = self.milestones[status.robot_id]
            for milestone, reached in (
                ("connected", status.mode not in ("starting", "connecting")),
                ("airborne", status.mode in ("taking_off", "flying", "holding", "landing")),
                ("at goal", status.goal_reached),
                ("landed", status.mode == "landed"),
                (status.mode, status.mode in ("estopped", "failed")),
            ):
                if reached and milestone not in seen:
                    seen.add(milestone)
                    extra = f" ({status.detail})" if status.detail and milestone in ("estopped", "failed") else ""
                    self.say(f"{status.robot_id} {milestone}{extra}")

    def done(self, dead: AbstractSet[str] = frozenset()) -> bool:
        """Every robot whose process lives has finished (and at least one lived to)."""
        with self._lock:
            live = [r.id for r in self.fleet.robots if r.id not in dead]
            return bool(live) and all(rid in self.latest and self.latest[rid].mode in MISSION_ENDED for rid in live)

    def summary(self, dead: AbstractSet[str] = frozenset()) -> str:
        with self._lock:
            parts = []
            for robot in self.fleet.robots:
                status = self.latest.get(robot.id)
                mode = "dead" if robot.id in dead else status.mode if status else "-"
                parts.append(f"{robot.id}:{mode}{'*' if status and status.goal_reached else ''}")
        return " ".join(parts)


def _prepare(group: ProcessGroup, fleet_copy: Path, progress: Progress) -> None:
    # Tables and compiled kernels first (minutes on a fresh machine, seconds once cached), so
    # that the lab, whose humans start walking at once, starts only when the robots can follow.
    prepare = group.start("prepare", [sys.executable, "-m", "scaffold_agents.robot.blocks", str(fleet_copy)])
    prepare.expected_exit = True
    progress.say("preparing FaSTrack tables and compiled kernels (cached after the first run)")
    assert prepare.proc is not None  # group.start() sets it
    try:
        prepare.proc.wait(timeout=900)
    except subprocess.TimeoutExpired:
        raise UserError("preparing the robots' tables took more than 15 minutes") from None
    if prepare.returncode() != 0:
        raise UserError(f"preparing the robots' blocks failed:\n{prepare.tail()}")


def _router_starter(group: ProcessGroup, fleet_copy: Path, endpoint: str):
    host, port = _endpoint_host_port(endpoint)

    def start() -> Child:
        router = group.start("router", scaffold_command("router", "--fleet", str(fleet_copy), "--listen", endpoint))
        if not wait_tcp(host, port, ROUTER_START_S, router):
            raise UserError(f"the zenoh router did not come up on {endpoint} within {ROUTER_START_S:g} s:\n"
                            f"{router.tail()}")
        return router
    return start


def _lab_starter(group: ProcessGroup, fleet: Fleet, fleet_copy: Path):
    def start() -> Child:
        sim = group.start("sim", scaffold_command("sim", "--fleet", str(fleet_copy)), env={"SCAFFOLD_IDENTITY": "lab"})
        for robot in fleet.robots:
            port = cast(int, robot.udp_port)  # a udp:// uri has a port (the fleet file is checked for it)
            if robot.simulated and not wait_crtp("127.0.0.1", port, LAB_START_S, sim):
                raise UserError(f"the simulated lab did not answer on {robot.uri} within {LAB_START_S:g} s:\n"
                                f"{sim.tail()}")
        return sim
    return start


def _start_delay_proxy(group: ProcessGroup, links: dict[str, LinkDelay], router_endpoint: str | None,
                       progress: Progress) -> dict[str, str]:
    """One delayed link per robot that asks for one (a delay, or a control port for delay spikes);
    returns the endpoint each such robot dials."""
    robot_connect: dict[str, str] = {}
    delayed = {rid: link for rid, link in links.items() if link.delay_ms > 0 or link.control_port is not None}
    if not delayed:
        return robot_connect
    if not router_endpoint:
        raise UserError("delay injection needs a router endpoint in the fleet file ([zenoh] router)")
    host, router_port = _endpoint_host_port(router_endpoint)
    link_args = []
    for rid, link in delayed.items():
        port = free_port()
        robot_connect[rid] = f"{router_endpoint.partition('/')[0]}/127.0.0.1:{port}"
        control = f",{link.control_port}" if link.control_port is not None else ""
        link_args += ["--link", f"127.0.0.1:{port}={host}:{router_port},{link.delay_ms:g},{link.jitter_ms:g}{control}"]
    proxy = group.start("delay_proxy", [sys.executable, "-m", "scaffold_agents.launch.delay_proxy", *link_args])
    for endpoint in robot_connect.values():
        h, p = _endpoint_host_port(endpoint)
        if not wait_tcp(h, p, 10.0, proxy):
            raise UserError(f"the delay proxy did not come up:\n{proxy.tail()}")
    progress.say("delay proxy: " + ", ".join(
        f"{rid} {link.delay_ms:g}±{link.jitter_ms:g} ms" + (f" (control port {link.control_port})"
                                                             if link.control_port is not None else "")
        for rid, link in delayed.items()))
    return robot_connect


def _start_robots(group: ProcessGroup, fleet: Fleet, fleet_copy: Path, options: LaunchOptions,
                  links: dict[str, LinkDelay], robot_connect: dict[str, str]) -> None:
    for robot in sorted(fleet.robots, key=lambda r: r.priority):
        args = ["robot", "--fleet", str(fleet_copy), "--id", robot.id, *options.robot_args]
        if robot.id in robot_connect:
            args += ["--connect", robot_connect[robot.id]]
        if links[robot.id].loss > 0:
            args += ["--loss", f"{links[robot.id].loss:g}"]
        group.start(f"robot-{robot.id}", scaffold_command(*args), env={"SCAFFOLD_IDENTITY": f"robot-{robot.id}"})


def _start_viewers(group: ProcessGroup, fleet: Fleet, fleet_copy: Path, options: LaunchOptions,
                   progress: Progress) -> None:
    """The console and the Foxglove bridge, when asked for: one process (its CPU its own), and one zenoh
    session for both when both are asked for (``scaffold console --foxglove``)."""
    from scaffold_agents.security.identities import operator_identity, operators

    ports = [p for p in (options.console_port, options.foxglove_port) if p is not None]
    if not ports:
        return
    for port in ports:
        if wait_tcp("127.0.0.1", port, 0.2):
            raise UserError(f"port {port} (--console/--foxglove): something already listens on 127.0.0.1:{port}")
    if options.console_port is not None:
        operator = operators(fleet)[0]
        extra = [] if options.foxglove_port is None else ["--foxglove", str(options.foxglove_port)]
        child = group.start("console", scaffold_command("console", "--fleet", str(fleet_copy), "--port",
                                                        str(options.console_port), "--sender", operator, *extra),
                            env={"SCAFFOLD_IDENTITY": operator_identity(operator)})
    else:
        child = group.start("foxglove", scaffold_command("foxglove", "--fleet", str(fleet_copy), "--port",
                                                         str(options.foxglove_port)),
                            env={"SCAFFOLD_IDENTITY": "monitor"})
    for port in ports:
        if not wait_tcp("127.0.0.1", port, 30.0, child):
            raise UserError(f"the {child.name} did not come up on port {port}:\n{child.tail()}")
    if options.console_port is not None:
        progress.say(f"web console on http://127.0.0.1:{options.console_port}/")
    if options.foxglove_port is not None:
        progress.say(f"Foxglove bridge on ws://127.0.0.1:{options.foxglove_port}")


def _watch(supervisor: Supervisor, progress: Progress, stop: threading.Event, timeout_s: float) -> tuple[str, str]:
    """Until every live robot has finished, the timeout, a death that ends the run, or the user."""
    deadline = time.monotonic() + timeout_s
    last_summary = time.monotonic()
    while not stop.wait(0.1):
        why = supervisor.check()
        dead = supervisor.dead_robots
        if why is not None:
            return "child_died", why
        if len(dead) == len(progress.fleet.robots):
            return "child_died", "every robot process died"
        if progress.done(dead):
            return "completed", progress.summary(dead)
        if time.monotonic() > deadline:
            return "timeout", f"mission not done after {timeout_s:g} s: {progress.summary(dead)}"
        if time.monotonic() - last_summary > 10.0:
            last_summary = time.monotonic()
            progress.say(progress.summary(dead))
    return "interrupted", "stopped by the user"


def _stop_everything(group: ProcessGroup) -> None:
    robots = [c for c in group.children if c.name.startswith("robot-")]
    for child in robots:  # robots first: SIGINT makes them land
        child.expected_exit = True
    _stop_in_parallel(group, robots, timeout_s=12.0)
    # The robots down, the lab, the recorder, the proxy and the viewers owe each other nothing; the
    # router goes last so that none of them loses its session while it closes.
    rest = ("sim", "recorder", "delay_proxy", "console", "foxglove")
    _stop_in_parallel(group, [c for c in group.children if c.name in rest], 8.0)
    _stop_in_parallel(group, [c for c in group.children if c.name == "router"], 8.0)


def run_launch(options: LaunchOptions, stop: threading.Event | None = None) -> LaunchResult:
    fleet = load_fleet(options.fleet_path)
    stop = stop or threading.Event()
    run_dir = options.out_dir or Path("runs") / f"{datetime.now():%Y%m%d-%H%M%S}-{options.fleet_path.stem}"
    run_dir.mkdir(parents=True, exist_ok=True)
    fleet_copy = run_dir / "fleet.toml"
    shutil.copyfile(options.fleet_path, fleet_copy)
    group = ProcessGroup(run_dir / "logs")
    progress = Progress(fleet, options.progress)
    supervisor = Supervisor(group, options.on_failure, progress.say, progress.elapsed, stop)
    timeout_s = options.timeout_s or fleet.timing.mission_timeout_s
    links = link_settings(fleet, options)
    tls = fleet.zenoh.tls
    if tls is not None and not (Path(tls.keys_dir) / "ca.crt").exists():
        raise UserError(f"the fleet uses TLS but {tls.keys_dir}/ca.crt does not exist: make the keys with "
                        f"scaffold keys init --fleet {options.fleet_path} --out {tls.keys_dir}")
    monitor: Transport | None = None
    outcome, detail = "interrupted", "stopped by the user"
    try:
        _prepare(group, fleet_copy, progress)
        router_endpoint = fleet.zenoh.router
        if router_endpoint:
            host, port = _endpoint_host_port(router_endpoint)
            if wait_tcp(host, port, 0.2):
                raise UserError(f"something already listens on {router_endpoint}: another fleet running? "
                                "stop it or give this fleet another [zenoh] router endpoint")
            supervisor.supervise("router", _router_starter(group, fleet_copy, router_endpoint))
            progress.say(f"router on {router_endpoint}")
        robot_connect = _start_delay_proxy(group, links, router_endpoint, progress)
        recorder = group.start("recorder",
                               scaffold_command("record", "--fleet", str(fleet_copy), "--out", str(run_dir)),
                               env={"SCAFFOLD_IDENTITY": "recorder"})
        if not wait_log_line(recorder, "recording", 20.0):
            raise UserError(f"the recorder did not start:\n{recorder.tail()}")
        supervisor.supervise("sim", _lab_starter(group, fleet, fleet_copy))
        progress.say(f"simulated lab up ({len(fleet.robots)} Crazyflies, {len(fleet.humans)} humans)")
        monitor = Transport.open(fleet.zenoh, identity="monitor")
        monitor.subscribe(keys.statuses_all(fleet.name), progress.on_status, expected=wire.Status)
        _start_viewers(group, fleet, fleet_copy, options, progress)
        _start_robots(group, fleet, fleet_copy, options, links, robot_connect)
        progress.say(f"{len(fleet.robots)} robot processes started; mission timeout {timeout_s:g} s; "
                     f"on failure: {options.on_failure}")
        outcome, detail = _watch(supervisor, progress, stop, timeout_s)
    except KeyboardInterrupt:
        outcome, detail = "interrupted", "interrupted"
    finally:
        _stop_everything(group)
        if monitor is not None:
            monitor.close()
        group.stop_all(2.0)
    progress.say(f"{outcome}: {detail.splitlines()[0] if detail else ''}")
    launch = {"outcome": outcome, **supervisor.report()}
    (run_dir / LAUNCH_NAME).write_text(json.dumps(launch, indent=2) + "\n", encoding="utf-8")
    metrics = None
    if (run_dir / "log.mcap").exists():
        from scaffold_agents.record.report import write_report

        metrics = write_report(run_dir)
    return LaunchResult(run_dir, outcome, detail, metrics, launch)


def port_of(endpoint: str) -> int:
    return _endpoint_host_port(endpoint)[1]


def _stop_in_parallel(group: ProcessGroup, children: list[Child], timeout_s: float) -> None:
    threads = [threading.Thread(target=group.stop, args=(child, timeout_s)) for child in children]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout_s + 5)
