"""Measure the bridge end to end: ``scaffold mocap --system mock`` as an OS process, a subscriber here.

Shaped like a benchmark module (``add_arguments(parser)``, ``run(args) -> dict``) so that
``scaffold bench mocap`` can be a one-line ``scaffold_agents/bench/mocap.py`` re-export. Per
frame rate it reports: the Pose rate per body and the mock's frame rate, Poses lost between
the bridge and us (gaps in ``seq``), the age of a Pose when it reaches a subscriber
(received - t; the mock's declared latency is 0, so this is bridge + Zenoh), the bridge's own
processing time per frame (from its status), and the bridge process's CPU use.
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import threading
import time
from collections import defaultdict
from pathlib import Path
from typing import cast

import numpy as np

from scaffold_agents.errors import UserError
from scaffold_agents.mocap.status import decode_status, status_key
from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.child_process import cpu_seconds, stop_group
from scaffold_agents.runtime.config import Zenoh, load_fleet
from scaffold_agents.runtime.net import free_port
from scaffold_agents.runtime.transport import Received, Transport

DEFAULT_FLEET = Path(__file__).resolve().parents[2] / "deploy" / "paper.toml"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--fleet", default=str(DEFAULT_FLEET), help="fleet file (default deploy/paper.toml: 15 bodies)")
    parser.add_argument("--rates", default="100,250", help="mock frame rates to measure, Hz (default 100,250)")
    parser.add_argument("--seconds", type=float, default=5.0, help="measurement time per rate (default 5)")


def _measure(fleet_path: str, fleet_name: str, ids: list[str], rate: int, seconds: float) -> dict:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    transport = Transport.open(Zenoh(mode="peer"), listen=[endpoint])
    lock = threading.Lock()
    poses: dict[str, list[tuple[float, float, int]]] = defaultdict(list)
    reports = []
    measuring = threading.Event()

    def on_pose(received: Received) -> None:
        if measuring.is_set():
            m = cast(wire.Pose, received.message)  # subscribed with expected=wire.Pose
            with lock:
                poses[m.body].append((received.received_at, m.t, m.seq))

    def on_status(sample) -> None:
        try:
            reports.append(decode_status(sample.payload.to_bytes()))
        except wire.DecodeError:
            pass

    transport.subscribe(keys.mocap_all(fleet_name), on_pose, expected=wire.Pose)
    transport.session.declare_subscriber(status_key(fleet_name), on_status)
    child = subprocess.Popen(
        [sys.executable, "-m", "scaffold_agents.cli", "mocap", "--fleet", fleet_path, "--system", "mock",
         "--rate-hz", str(rate), "--mode", "peer", "--connect", endpoint, "--status-period", "1", "--quiet"],
        stderr=subprocess.DEVNULL, start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 20
        while not reports or reports[-1].state != "streaming":
            if time.monotonic() > deadline or child.poll() is not None:
                raise UserError(f"the bridge did not start streaming (exit code {child.poll()})")
            time.sleep(0.05)
        cpu_start, wall_start = cpu_seconds(child.pid), time.monotonic()
        measuring.set()
        time.sleep(seconds)
        measuring.clear()
        cpu_s, wall_s = cpu_seconds(child.pid) - cpu_start, time.monotonic() - wall_start
        time.sleep(1.1)  # one more status, covering the measurement
        status = reports[-1]
    finally:
        stop_group(child, signal.SIGTERM, 5.0)
        transport.close()
    with lock:
        series = {body: np.array(values) for body, values in poses.items()}
    ages = np.concatenate([s[:, 0] - s[:, 1] for s in series.values()]) * 1e3
    seq_gaps = sum(int(np.sum(np.diff(s[:, 2]) - 1)) for s in series.values())
    rates = [(len(s) - 1) / (s[-1, 1] - s[0, 1]) for s in series.values() if len(s) > 1]
    return {
        "rate_hz": rate,
        "bodies": len(series),
        "bodies_expected": len(ids),
        "pose_rate_hz_per_body": round(float(np.median(rates)), 2),
        "poses_received": int(sum(len(s) for s in series.values())),
        "poses_lost": seq_gaps,
        "age_ms_p50": round(float(np.percentile(ages, 50)), 3),
        "age_ms_p99": round(float(np.percentile(ages, 99)), 3),
        "age_ms_max": round(float(ages.max()), 3),
        "bridge_processing_ms_p99": round(status.processing_p99_ms, 3),
        "bridge_dropped_frames": status.dropped_frames,
        "bridge_cpu_percent": round(100 * cpu_s / wall_s, 1),
    }


def run(args: argparse.Namespace) -> dict:
    fleet = load_fleet(args.fleet)
    ids = [r.id for r in fleet.robots] + [h.id for h in fleet.humans]
    try:
        rates = [int(r) for r in args.rates.split(",") if r.strip()]
    except ValueError:
        raise UserError(f"--rates {args.rates!r}: expected integers like 100,250") from None
    if not rates or min(rates) < 1 or args.seconds <= 0:
        raise UserError("--rates must be positive integers and --seconds positive")
    results = []
    for rate in rates:
        print(f"mocap bench: {len(ids)} bodies at {rate} Hz for {args.seconds:g} s", file=sys.stderr)
        results.append(_measure(args.fleet, fleet.name, ids, rate, args.seconds))
    return {"fleet": Path(args.fleet).name, "results": results}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    add_arguments(parser)
    parser.add_argument("--json", action="store_true")
    import json

    print(json.dumps(run(parser.parse_args()), separators=(",", ":")))
