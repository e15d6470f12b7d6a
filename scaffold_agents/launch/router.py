"""``scaffold router --fleet F`` (or ``--listen ENDPOINT``): a zenoh router for a fleet.

The Python zenoh package ships no ``zenohd``; a session in router mode is a real
router. It prints ``ready`` once listening and runs until SIGINT/SIGTERM.

With ``--fleet``, it listens on the fleet file's ``[zenoh] router`` endpoint
(unless ``--listen`` is given) with the fleet's lease, and if the fleet uses
TLS it shows the ``router`` certificate, demands one from every client and
enforces the access-control rules derived from the fleet file
(:mod:`scaffold_agents.security.acl`).
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Mapping
from typing import Any

import zenoh
from pydantic import ValidationError

from scaffold_agents.errors import UserError
from scaffold_agents.runtime.config import Zenoh, is_loopback_endpoint, load_fleet
from scaffold_agents.runtime.realtime import COMMS_PRIORITY, make_realtime
from scaffold_agents.runtime.transport import zenoh_config


def _positive_int(text: str) -> int:
    # ArgumentTypeError: argparse prints this message after the flag's name and exits 2, no traceback.
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive whole number of milliseconds, got {text!r}")
    return value


def _flag_error(error: Mapping[str, Any]) -> str:
    flag = "--" + str(error["loc"][0]).replace("_", "-") if error["loc"] else "--listen"
    return f"{flag}: {error['msg'].removeprefix('Value error, ')}"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--listen", action="append", help="endpoint, e.g. tcp/127.0.0.1:7447 (repeatable)")
    parser.add_argument("--fleet", help="fleet file: its [zenoh] router endpoint, lease, TLS and access control")
    parser.add_argument("--identity", default="router",
                        help="certificate name when the fleet uses TLS (default router)")
    parser.add_argument("--lease-ms", type=_positive_int, default=None,
                        help="zenoh lease in ms (default: the fleet's, or 1000)")


def main(argv: list[str] | None = None) -> int:
    """``python -m scaffold_agents.launch.router``, kept so older service files keep working."""
    parser = argparse.ArgumentParser(prog="scaffold router", description=__doc__)
    add_arguments(parser)
    return run(parser.parse_args(argv))


def run(args: argparse.Namespace) -> int:
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    access_control = None
    try:
        if args.fleet:
            fleet = load_fleet(args.fleet)
            settings = fleet.zenoh
            listen = args.listen or ([settings.router] if settings.router else [])
            if not listen:
                raise UserError(f"{args.fleet} has no [zenoh] router endpoint: give --listen")
            if settings.tls is not None and settings.tls.access_control:
                from scaffold_agents.security.acl import access_control as fleet_access_control

                access_control = fleet_access_control(fleet)
            lease_ms = args.lease_ms or settings.lease_ms
            settings = settings.model_copy(update={"lease_ms": lease_ms})
        else:
            if not args.listen:
                raise UserError("give --listen ENDPOINT or --fleet FLEET.toml")
            listen = args.listen
            exposed = [e for e in listen if not is_loopback_endpoint(e)]
            try:
                settings = Zenoh(mode="router", listen=listen, lease_ms=args.lease_ms or 1000, insecure=bool(exposed))
            except ValidationError as exc:
                # A mistyped endpoint or lease is the user's mistake: one line, not pydantic's report.
                raise UserError("; ".join(_flag_error(e) for e in exc.errors())) from None
            if exposed:
                print(f"router: plain TCP on {', '.join(exposed)}: anyone who reaches it can publish to the "
                      f"fleet (use --fleet with a [zenoh.tls] table beyond a test network)", file=sys.stderr)
        config = zenoh_config(settings, mode="router", connect=[], listen=listen, identity=args.identity,
                              access_control=access_control)
        # Every message of the fleet, and the news of a peer's death, passes through here: on a
        # busy machine the router must not wait behind other processes (a killed robot's loss
        # reached its peers 132 ms late so, against 42 ms on a quieter one; bench faults). Set
        # before zenoh starts its threads, which inherit it; at the robots' own zenoh threads'
        # priority, below their tracking loops.
        make_realtime("zenoh router", priority=COMMS_PRIORITY)
        session = zenoh.open(config)
    except UserError as exc:
        print(f"scaffold router: error: {exc}", file=sys.stderr)
        return 2
    except zenoh.ZError as exc:
        print(f"scaffold router: error: cannot listen on {', '.join(listen)}: {exc}", file=sys.stderr)
        return 2
    tls = "TLS, access control on" if access_control else ("TLS" if settings.tls else "plain TCP")
    print(f"ready ({', '.join(listen)}, {tls})", flush=True)
    try:
        while not stop.wait(0.5):
            pass
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
