"""The publishing side of ``scaffold bench messaging``: a Pose stream at a fixed rate.

Run as ``python -m scaffold_agents.bench.pose_stream --connect ENDPOINT --rate HZ --count N``.
Each Pose carries the time it was sent, so the receiver measures one-way latency
(both processes share this machine's clock).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.config import Zenoh
from scaffold_agents.runtime.transport import Transport


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--connect", required=True)
    parser.add_argument("--rate", type=float, default=100.0)
    parser.add_argument("--count", type=int, default=500)
    parser.add_argument("--fleet", default="bench")
    parser.add_argument("--warmup", type=float, default=0.5)
    args = parser.parse_args(argv)
    transport = Transport.open(Zenoh(mode="peer"), connect=[args.connect])
    key = keys.mocap(args.fleet, "cf1")
    position = np.zeros(3)
    try:
        time.sleep(args.warmup)  # let the subscriber's interest reach us
        period = 1.0 / args.rate
        next_time = time.monotonic()
        for seq in range(args.count):
            position[0] = seq * 1e-3
            transport.publish(key, wire.Pose(body="cf1", t=time.time(), position=position, seq=seq))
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
