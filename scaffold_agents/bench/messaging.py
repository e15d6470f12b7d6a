"""``scaffold bench messaging``: one-way latency of a 100 Hz Pose stream between two OS processes.

This process subscribes; a child process publishes. Latency = receive time -
the Pose's send time, the whole path: encode, zenoh, TCP on loopback, decode
and validation.

Topologies: ``peer`` (the subscriber listens on a free loopback port, the
publisher connects to it: one hop) and ``router`` (both are clients of a
router process, as in a fleet: two hops).

``--tls`` measures what mutual TLS costs: in one invocation, each topology runs
plain TCP and TLS back to back (through the router also TLS *with* the fleet's
access control, the publisher as ``lab`` and the subscriber as ``robot-cf1``),
reversing the order every other round, so all cases see the same machine load.
Throwaway certificates are made in a temporary directory.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import cast

import numpy as np

from scaffold_agents.errors import UserError
from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.config import Tls, Zenoh
from scaffold_agents.runtime.net import free_port
from scaffold_agents.runtime.transport import Received, Transport

FLEET = "bench"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--rate", type=float, default=100.0, help="messages per second (default 100)")
    parser.add_argument("--count", type=int, default=1000, help="messages to send per case and round (default 1000)")
    parser.add_argument("--tls", action="store_true",
                        help="measure plain TCP and mutual TLS side by side (through the router: TLS + access control)")
    parser.add_argument("--topology", choices=["peer", "router", "both"], default=None,
                        help="peer to peer, through a router process, or both (default: peer; both with --tls)")
    parser.add_argument("--rounds", type=int, default=1,
                        help="repeat every case this many times, interleaved (default 1)")


def _stats(latencies_s: list[float], sent: int, rejected: int) -> dict:
    ms = np.array(latencies_s) * 1e3

    def pct(q: float) -> float | None:
        return round(float(np.percentile(ms, q)), 4) if ms.size else None

    return {
        "sent": sent,
        "received": int(ms.size),
        "rejected": rejected,
        "p50_ms": pct(50),
        "p90_ms": pct(90),
        "p99_ms": pct(99),
        "max_ms": round(float(ms.max()), 4) if ms.size else None,
    }


def _bench_fleet(keys_dir: Path, endpoint: str, path: Path, access_control: bool) -> Path:
    path.write_text(f"""name = "{FLEET}"
[arena]
min = [0.0, 0.0, 0.0]
max = [4.0, 4.0, 2.0]
[[robots]]
id = "cf1"
priority = 0
uri = "udp://127.0.0.1:1"
start = [1.0, 1.0, 0.0]
goal = [3.0, 3.0, 0.0]
[zenoh]
mode = "client"
connect = ["{endpoint}"]
router = "{endpoint}"
[zenoh.tls]
keys_dir = "{keys_dir}"
access_control = {"true" if access_control else "false"}
""")
    return path


def _make_keys(folder: Path) -> Path:
    from scaffold_agents.security.certs import KeyStore

    store = KeyStore(folder / "keys")
    store.create_ca(FLEET)
    store.issue("router", hosts=["127.0.0.1", "localhost"])
    store.issue("lab")
    # In the peer topology the publisher dials the subscriber directly and checks its name.
    store.issue("robot-cf1", hosts=["127.0.0.1"])
    return store.root


class _Router:
    """A router child process (plain, or with the bench fleet's TLS and access control)."""

    def __init__(self, endpoint: str, fleet_file: Path | None) -> None:
        from scaffold_agents.launch.processes import wait_tcp

        args = [sys.executable, "-m", "scaffold_agents.cli", "router", "--listen", endpoint]
        if fleet_file is not None:
            args += ["--fleet", str(fleet_file)]
        self.proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        host, port = endpoint.split("/", 1)[1].rsplit(":", 1)
        if not wait_tcp(host, int(port), 15.0):
            self.close()
            raise UserError(f"the bench router did not come up on {endpoint}")

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def _case(args: argparse.Namespace, topology: str, keys_dir: Path | None, acl: bool,
          work: Path) -> tuple[list[float], int]:
    """One run of ``args.count`` poses; (latencies in s, rejected count)."""
    port = free_port()
    proto = "tls" if keys_dir is not None else "tcp"
    endpoint = f"{proto}/127.0.0.1:{port}"
    router = None
    if keys_dir is not None:
        settings = Zenoh(mode="client", tls=Tls(keys_dir=str(keys_dir)))
    else:
        settings = Zenoh(mode="peer")
    if topology == "router":
        fleet_file = _bench_fleet(keys_dir, endpoint, work / "fleet.toml", acl) if keys_dir is not None else None
        router = _Router(endpoint, fleet_file)
        transport = Transport.open(settings, mode="client", connect=[endpoint], listen=[], identity="robot-cf1")
        child_mode = "client"
    else:
        transport = Transport.open(settings, mode="peer", connect=[], listen=[endpoint], identity="robot-cf1")
        child_mode = "peer"
    latencies: list[float] = []
    lock = threading.Lock()

    def on_pose(received: Received) -> None:
        with lock:
            pose = cast(wire.Pose, received.message)  # a mocap key carries a Pose (the transport checks)
            latencies.append(received.received_at - pose.t)

    try:
        transport.subscribe(keys.mocap_all(FLEET), on_pose)
        print(f"messaging: {args.count} poses at {args.rate:g} Hz, {topology}, {proto}", file=sys.stderr)
        command = [sys.executable, "-m", "scaffold_agents.bench.pose_stream", "--connect", endpoint,
                   "--rate", str(args.rate), "--count", str(args.count), "--fleet", FLEET, "--mode", child_mode]
        if keys_dir is not None:
            command += ["--tls", str(keys_dir), "--identity", "lab"]
        child = subprocess.Popen(command)
        try:
            child.wait(timeout=args.count / args.rate + 30)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()
        time.sleep(0.1)
    finally:
        transport.close()
        if router is not None:
            router.close()
    with lock:
        return list(latencies), transport.rejections.total


def run(args: argparse.Namespace) -> dict:
    if args.rate <= 0 or args.count <= 0 or args.rounds <= 0:
        raise UserError("--rate, --count and --rounds must be positive")
    topology = args.topology or ("both" if args.tls else "peer")
    topologies = ["peer", "router"] if topology == "both" else [topology]
    with tempfile.TemporaryDirectory(prefix="scaffold-bench-messaging-") as tmp:
        work = Path(tmp)
        keys_dir = _make_keys(work) if args.tls else None
        runs: dict[tuple[str, str], tuple[list[float], int, int]] = {}
        for round_index in range(args.rounds):
            for top in topologies:
                cases = ["tcp"]
                if args.tls:
                    cases += ["tls", "tls_acl"] if top == "router" else ["tls"]
                if round_index % 2:
                    cases.reverse()
                for case in cases:
                    lat, rejected = _case(args, top, keys_dir if case != "tcp" else None, case == "tls_acl", work)
                    old = runs.get((top, case), ([], 0, 0))
                    runs[(top, case)] = (old[0] + lat, old[1] + rejected, old[2] + args.count)
    if not args.tls:
        lat, rejected, sent = runs[(topologies[0], "tcp")]
        return {
            **_stats(lat, sent, rejected),
            "rate_hz": args.rate,
            "topology": topologies[0],
            "transport": ("zenoh peer-to-peer" if topologies[0] == "peer" else "zenoh clients of a router process")
                         + ", tcp on loopback, shared memory off",
        }
    result: dict = {"rate_hz": args.rate, "count_per_case": args.count, "rounds": args.rounds}
    for top in topologies:
        entry: dict = {}
        for (run_top, case), (lat, rejected, sent) in runs.items():
            if run_top == top:
                entry[case] = _stats(lat, sent, rejected)
        plain = entry["tcp"]
        for case in ("tls", "tls_acl"):
            if case not in entry:
                continue
            for q in ("p50", "p90", "p99"):
                if plain[f"{q}_ms"] is not None and entry[case][f"{q}_ms"] is not None:
                    entry[f"{case}_cost_{q}_ms"] = round(entry[case][f"{q}_ms"] - plain[f"{q}_ms"], 4)
        result[top] = entry
    result["transport"] = ("loopback, shared memory off; peer: subscriber listens, publisher connects; router: "
                           "both clients of a router process; tls: mutual TLS; tls_acl: mutual TLS and the "
                           "router's access control (publisher 'lab', subscriber 'robot-cf1')")
    return result
