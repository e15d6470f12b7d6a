"""A zenoh router for a local fleet: ``python -m scaffold_agents.launch.router --listen ENDPOINT``.

The Python zenoh package ships no ``zenohd``; a session in router mode is a real
router. It prints ``ready`` once listening and runs until SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

import zenoh

from scaffold_agents.runtime.config import Zenoh
from scaffold_agents.runtime.transport import zenoh_config


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--listen", action="append", required=True, help="endpoint, e.g. tcp/127.0.0.1:7447")
    parser.add_argument("--lease-ms", type=int, default=1000)
    args = parser.parse_args(argv)
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    settings = Zenoh(mode="router", listen=args.listen, lease_ms=args.lease_ms)
    try:
        session = zenoh.open(zenoh_config(settings))
    except zenoh.ZError as exc:
        print(f"router: cannot listen on {', '.join(args.listen)}: {exc}", file=sys.stderr)
        return 2
    print("ready", flush=True)
    try:
        while not stop.wait(0.5):
            pass
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
