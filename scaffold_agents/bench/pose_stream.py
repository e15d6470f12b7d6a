"""The publishing side of ``scaffold bench messaging``: a Pose stream at a fixed rate.

Run as ``python -m scaffold_agents.bench.pose_stream --connect ENDPOINT --rate HZ --count N``.
Each Pose carries the time it was sent, so the receiver measures one-way latency
(both processes share this machine's clock). ``--tls KEYS_DIR --identity NAME``
makes every link mutual TLS with that certificate; ``--mode client`` goes
through a router instead of straight to the subscriber.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.config import Tls, Zenoh
from scaffold_agents.runtime.transport import Transport


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--connect", required=True)
    parser.add_argument("--rate", type=float, default=100.0)
    parser.add_argument("--count", type=int, default=500)
    parser.add_argument("--fleet", default="bench")
    parser.add_argument("--warmup", type=float, default=0.5)
    parser.add_argument("--mode", choices=["peer", "client"], default="peer")
    parser.add_argument("--tls", metavar="KEYS_DIR", help="mutual TLS with the certificates in KEYS_DIR")
    parser.add_argument("--identity", default="lab", help="certificate name with --tls (default lab)")
    args = parser.parse_args(argv)
    settings = Zenoh(mode="client", tls=Tls(keys_dir=args.tls)) if args.tls else Zenoh(mode="peer")
    transport = Transport.open(settings, mode=args.mode, connect=[args.connect], listen=[],
                               identity=args.identity if args.tls else None)
    key = keys.mocap(args.fleet, "cf1")
    position = np.zeros(3)
    try:
        time.sleep(args.warmup)  # let the subscriber's interest reach us
        period = 1.0 / args.rate
        next_time = time.monotonic()
        for seq in range(args.count):
            position[0] = seq * 1e-3
            transport.publish(key, wire.Pose(body="cf1", t=time.time(), position=wire.vector3(position), seq=seq))
            next_time += period
            delay = next_time - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        time.sleep(0.2)
    finally:
        transport.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
