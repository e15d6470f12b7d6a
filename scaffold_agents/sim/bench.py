"""The lab's CPU budget, measured: ``python -m scaffold_agents.sim.bench [--fleet F] [--seconds S] [--json]``.

Starts, as separate OS processes, a zenoh router, ``scaffold sim`` on a copy of
the fleet file (free UDP ports, its own router endpoint), and the load
generator (:mod:`scaffold_agents.sim.loadgen`: one cflib link per drone,
100 Hz setpoints and extpose, a 100 ms log block, mocap from Zenoh), plus an
observer here subscribed to every key of the fleet (as the recorder is).
Once every drone hovers it reads the lab process's CPU time
(``/proc/<pid>/stat``, user + system) over ``--seconds`` and reports it as a
percentage of one core, with the message rates the observer saw.

Bench module API (``add_arguments``, ``run -> dict``) so that ``scaffold bench``
can expose it.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Callable

from scaffold_agents.errors import UserError
from scaffold_agents.runtime import keys
from scaffold_agents.runtime.child_process import cpu_seconds, stop_group
from scaffold_agents.runtime.config import Zenoh, load_fleet
from scaffold_agents.runtime.net import free_port
from scaffold_agents.runtime.transport import Transport

RESERVED_UDP = range(19850, 19860)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--fleet", default=str(Path(__file__).resolve().parents[2] / "deploy" / "paper.toml"))
    parser.add_argument("--seconds", type=float, default=30.0, help="measurement window")


def _free_udp() -> int:
    import socket

    while True:
        port = free_port(socket.SOCK_DGRAM)
        if port not in RESERVED_UDP:
            return port


def _say(text: str) -> None:
    print(f"bench sim: {text}", file=sys.stderr, flush=True)


def _line_seen(stream, prefix: str) -> threading.Event:
    """An event set once a line of ``stream`` starts with ``prefix`` (read on a daemon thread)."""
    seen = threading.Event()

    def watch() -> None:
        for line in stream:
            if line.startswith(prefix):
                seen.set()
                return

    threading.Thread(target=watch, daemon=True).start()
    return seen


def _start_router(start: Callable[..., subprocess.Popen], endpoint: str) -> subprocess.Popen:
    router = start([sys.executable, "-m", "scaffold_agents.cli", "router", "--listen", endpoint],
                   stdout=subprocess.PIPE, text=True)
    # The router's first line is "ready (<endpoints>, <tls>)".
    assert router.stdout is not None  # stdout=PIPE
    if not router.stdout.readline().startswith("ready"):
        raise UserError("the zenoh router did not start")
    return router


def _start_lab(start: Callable[..., subprocess.Popen], fleet_path: Path, zenoh_args: list[str]) -> subprocess.Popen:
    """The lab, once its drones' UDP ports are open (its "scaffold sim: ..." line): the load
    generator's cflib connects at once and fails on a port not yet bound (seen on a loaded machine)."""
    lab = start([sys.executable, "-m", "scaffold_agents.cli", "sim", "--fleet", str(fleet_path),
                 "--status-every", "0", *zenoh_args], stderr=subprocess.PIPE, text=True)
    if not _line_seen(lab.stderr, "scaffold sim:").wait(60.0):
        raise UserError("the simulated lab did not come up within 60 s")
    return lab


def _fleet_on_free_ports(path: str) -> str:
    """The fleet file's text with every simulated drone on a free UDP port."""
    fleet = load_fleet(path)
    text = Path(path).read_text()
    for robot in fleet.robots:
        if robot.simulated:
            text = text.replace(f'"{robot.uri}"', f'"udp://127.0.0.1:{_free_udp()}"')
    return text


def _wait_for_hover(lab: subprocess.Popen, load: subprocess.Popen) -> None:
    """Until the load generator says ``flying``; a clear error if either process exits first or 60 s pass."""
    flying = _line_seen(load.stdout, "flying")
    deadline = time.monotonic() + 60.0
    while not flying.wait(0.2):
        for name, proc in (("lab", lab), ("load generator", load)):
            if proc.poll() is not None:
                tail = proc.stderr.read()[-800:] if proc.stderr else ""
                raise UserError(f"the {name} exited (code {proc.returncode}) before the drones flew: {tail}")
        if time.monotonic() > deadline:
            raise UserError("the load generator's drones did not take off within 60 s")


def _stop(children: list[subprocess.Popen]) -> None:
    """SIGINT each child's process group, newest first (load generator, lab, router), SIGKILL after 15 s."""
    for proc in reversed(children):
        stop_group(proc, signal.SIGINT, 15.0)


def run(args: argparse.Namespace) -> dict:
    text = _fleet_on_free_ports(args.fleet)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    children: list[subprocess.Popen] = []
    counts: Counter[str] = Counter()
    lock = threading.Lock()
    with tempfile.TemporaryDirectory(prefix="scaffold-bench-sim-") as tmp:
        fleet_path = Path(tmp) / "fleet.toml"
        fleet_path.write_text(text)
        fleet = load_fleet(fleet_path)
        zenoh_args = ["--mode", "client", "--connect", endpoint]

        def start(cmd: list[str], **kwargs) -> subprocess.Popen:
            proc = subprocess.Popen(cmd, start_new_session=True, **kwargs)
            children.append(proc)
            return proc

        try:
            _start_router(start, endpoint)
            lab = _start_lab(start, fleet_path, zenoh_args)
            observer = Transport.open(Zenoh(mode="client"), connect=[endpoint])

            def count(received) -> None:
                with lock:
                    counts[received.parsed.kind] += 1

            observer.subscribe(keys.everything(fleet.name), count)
            time.sleep(1.0)
            load = start([sys.executable, "-m", "scaffold_agents.sim.loadgen", "--fleet", str(fleet_path),
                          *zenoh_args], stdout=subprocess.PIPE, text=True)
            _say(f"{len(fleet.robots)} drones, {len(fleet.humans)} humans: waiting for the load generator to hover")
            _wait_for_hover(lab, load)
            time.sleep(2.0)
            with lock:
                before = Counter(counts)
            cpu0, load0, wall0 = cpu_seconds(lab.pid), cpu_seconds(load.pid), time.monotonic()
            _say(f"measuring the lab's CPU for {args.seconds:g} s")
            time.sleep(args.seconds)
            cpu1, load1, wall1 = cpu_seconds(lab.pid), cpu_seconds(load.pid), time.monotonic()
            with lock:
                after = Counter(counts)
            if lab.poll() is not None:
                why = lab.stderr.read()[-500:] if lab.stderr else ""
                raise UserError(f"the lab exited during the measurement: {why}")
            observer.close()
        finally:
            _stop(children)
    wall = wall1 - wall0
    rates = {kind: round((after[kind] - before[kind]) / wall, 1) for kind in after}
    return {
        "lab_cpu_percent_of_one_core": round(100.0 * (cpu1 - cpu0) / wall, 1),
        "load_generator_cpu_percent": round(100.0 * (load1 - load0) / wall, 1),
        "seconds": round(wall, 1),
        "robots": sum(r.simulated for r in fleet.robots),
        "humans": len(fleet.humans),
        "mocap_rate_hz": fleet.mocap.rate_hz,
        "physics_rate_hz": fleet.sim.physics_rate_hz,
        "observed_messages_per_s": rates,
        "cores": os.cpu_count(),
        "load_average_1min": round(os.getloadavg()[0], 2),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m scaffold_agents.sim.bench", description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        result = run(args)
    except UserError as exc:
        print(f"bench sim: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result, separators=(",", ":")))
    else:
        for key, value in result.items():
            print(f"{key}: {value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
