"""``scaffold bench messaging``: one-way latency of a 100 Hz Pose stream between two OS processes.

This process subscribes (listening on a free loopback port, peer to peer);
a child process publishes. Latency = receive time - the Pose's send time, the
whole path: encode, zenoh, TCP on loopback, decode and validation.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import threading
import time

import numpy as np

from scaffold_agents.runtime import keys
from scaffold_agents.runtime.config import Zenoh
from scaffold_agents.runtime.net import free_port
from scaffold_agents.runtime.transport import Received, Transport


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--rate", type=float, default=100.0, help="messages per second (default 100)")
    parser.add_argument("--count", type=int, default=1000, help="messages to send (default 1000)")


def run(args: argparse.Namespace) -> dict:
    if args.rate <= 0 or args.count <= 0:
        from scaffold_agents.errors import UserError
        raise UserError("--rate and --count must be positive")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    transport = Transport.open(Zenoh(mode="peer"), listen=[endpoint])
    latencies: list[float] = []
    lock = threading.Lock()

    def on_pose(received: Received) -> None:
        with lock:
            latencies.append(received.received_at - received.message.t)

    transport.subscribe(keys.mocap_all("bench"), on_pose)
    print(f"messaging: {args.count} poses at {args.rate:g} Hz over {endpoint}", file=sys.stderr)
    child = subprocess.Popen(
        [sys.executable, "-m", "scaffold_agents.bench.pose_stream", "--connect", endpoint,
         "--rate", str(args.rate), "--count", str(args.count)],
    )
    try:
        child.wait(timeout=args.count / args.rate + 30)
    except subprocess.TimeoutExpired:
        child.kill()
        child.wait()
    finally:
        time.sleep(0.1)
        transport.close()
    with lock:
        ms = np.array(latencies) * 1e3
    return {
        "sent": args.count,
        "received": int(ms.size),
        "rejected": transport.rejections.total,
        "rate_hz": args.rate,
        "p50_ms": round(float(np.percentile(ms, 50)), 4) if ms.size else None,
        "p90_ms": round(float(np.percentile(ms, 90)), 4) if ms.size else None,
        "p99_ms": round(float(np.percentile(ms, 99)), 4) if ms.size else None,
        "max_ms": round(float(ms.max()), 4) if ms.size else None,
        "transport": "zenoh peer-to-peer, tcp on loopback, shared memory off",
    }
