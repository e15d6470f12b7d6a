"""``scaffold command --fleet F TARGET ACTION``: an operator's order to one robot or to all.

    scaffold command --fleet deploy/lab-router.toml all estop
    scaffold command --fleet deploy/lab-router.toml cf1 goto --goal 1.0,0.5,1.0
"""

from __future__ import annotations

import argparse
import getpass
import os
import re
import time

from scaffold_agents.errors import UserError
from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.config import Fleet, load_fleet
from scaffold_agents.runtime.transport import Transport


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--fleet", required=True, help="fleet file (TOML)")
    parser.add_argument("target", help="a robot id, or 'all'")
    parser.add_argument("action", choices=["takeoff", "land", "goto", "estop"])
    parser.add_argument("--goal", help="x,y,z in metres (goto only; z = 0 lands on arrival)")
    parser.add_argument("--sender", help="who gives the order (default: the user name)")
    parser.add_argument("--repeat", type=int, default=3, help="send it this many times, 50 ms apart (default 3)")
    parser.add_argument("--connect", action="append", metavar="ENDPOINT", help="zenoh endpoint instead of the fleet's")
    parser.add_argument("--identity", help="certificate name on a TLS fleet (default operator-SENDER)")


def _sender_and_identity(fleet: Fleet, sender: str | None, identity: str | None) -> tuple[str, str]:
    """Who the order is from, and the certificate that proves it. On a TLS fleet the router lets
    ``operator-<name>`` put only on ``cmd/*/<name>``, so a sender that is not the certificate's name
    would be dropped unseen: refuse it here, with a line that says why."""
    if identity and identity.startswith("operator-") and sender is None:
        sender = identity.removeprefix("operator-")
    if sender is None:
        sender = re.sub(r"[^A-Za-z0-9_-]", "_", getpass.getuser())[:31] or "operator"
        if not re.match(r"^[A-Za-z]", sender):
            sender = "op_" + sender[:28]
    if not re.match(r"^[A-Za-z][A-Za-z0-9_-]{0,31}$", sender):
        raise UserError(f"--sender {sender!r}: a letter, then up to 31 letters, digits, '_' or '-'")
    identity = identity or f"operator-{sender}"
    if fleet.zenoh.tls is not None and identity != f"operator-{sender}":
        raise UserError(f"sender {sender!r} with certificate {identity!r}: on a TLS fleet a command's sender is "
                        f"the operator certificate's name (operator-{sender}); the router drops any other")
    return sender, identity


def run(args: argparse.Namespace) -> int:
    fleet = load_fleet(args.fleet)
    if args.target != keys.ALL:
        fleet.robot(args.target)  # a clear error for an unknown robot
    goal = None
    if args.action == "goto":
        if not args.goal:
            raise UserError("goto needs --goal x,y,z")
        try:
            goal = tuple(float(v) for v in args.goal.split(","))
        except ValueError:
            goal = ()
        if len(goal) != 3:
            raise UserError(f"--goal {args.goal!r}: expected three numbers x,y,z")
        if not fleet.arena.contains(goal):
            raise UserError(f"--goal {list(goal)} is outside the arena")
    elif args.goal:
        raise UserError("--goal goes with goto only")
    sender, identity = _sender_and_identity(fleet, args.sender, args.identity or os.environ.get("SCAFFOLD_IDENTITY"))
    if not 1 <= args.repeat <= 100:
        raise UserError("--repeat must be between 1 and 100")
    transport = Transport.open(fleet.zenoh, connect=args.connect, identity=identity)
    try:
        time.sleep(0.3)  # let the robots' subscriptions reach us: the first put may otherwise go nowhere
        key = keys.command(fleet.name, args.target, sender)
        for seq in range(args.repeat):
            transport.publish(key, wire.Command(target=args.target, action=args.action, sender=sender,
                                                t=time.time(), seq=seq,
                                                goal=None if goal is None else wire.vector3(goal)))
            time.sleep(0.05)
    finally:
        transport.close()
    print(f"sent {args.action} to {args.target} as {sender}")
    return 0
