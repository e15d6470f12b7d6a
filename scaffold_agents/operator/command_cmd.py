"""``scaffold command --fleet F TARGET ACTION``: an operator's order to one robot or to all.

    scaffold command --fleet deploy/lab-router.toml all estop
    scaffold command --fleet deploy/lab-router.toml cf1 goto --goal 1.0,0.5,1.0

The order's checks (:func:`check_order`), who sends it (:func:`sender_and_identity`) and its
sending (:func:`send_order`) are the one Command path: the web console (scaffold_agents/console)
calls the same three.
"""

from __future__ import annotations

import argparse
import getpass
import os
import re
import time
from typing import Literal, Sequence, cast, get_args

from scaffold_agents.errors import UserError
from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.config import Fleet, load_fleet
from scaffold_agents.runtime.transport import Transport

Action = Literal["takeoff", "land", "goto", "estop"]
ACTIONS: tuple[str, ...] = get_args(Action)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--fleet", required=True, help="fleet file (TOML)")
    parser.add_argument("target", help="a robot id, or 'all'")
    parser.add_argument("action", choices=ACTIONS)
    parser.add_argument("--goal", help="x,y,z in metres (goto only; z = 0 lands on arrival)")
    parser.add_argument("--sender", help="who gives the order (default: the user name)")
    parser.add_argument("--repeat", type=int, default=3, help="send it this many times, 50 ms apart (default 3)")
    parser.add_argument("--connect", action="append", metavar="ENDPOINT", help="zenoh endpoint instead of the fleet's")
    parser.add_argument("--identity", help="certificate name on a TLS fleet (default operator-SENDER)")


def sender_and_identity(fleet: Fleet, sender: str | None, identity: str | None) -> tuple[str, str]:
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


def parse_goal(text: str) -> tuple[float, float, float]:
    """``"x,y,z"`` as three floats, or a UserError that quotes the text."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(map(_finite, values)):
        raise UserError(f"--goal {text!r}: expected three numbers x,y,z")
    return values[0], values[1], values[2]


def _finite(value: float) -> bool:
    return value == value and abs(value) != float("inf")


def check_order(fleet: Fleet, target: str, action: str,
                goal: Sequence[float] | None) -> tuple[float, float, float] | None:
    """Refuse an order the robots would refuse or never see, with a line that says why; return its goal."""
    if target != keys.ALL:
        fleet.robot(target)  # a clear error for an unknown robot
    if action not in ACTIONS:
        raise UserError(f"unknown action {action!r} (choose from {', '.join(ACTIONS)})")
    if action != "goto":
        if goal is not None:
            raise UserError("a goal (--goal) goes with goto only")
        return None
    if goal is None:
        raise UserError("goto needs a goal (--goal x,y,z)")
    if len(goal) != 3 or not all(isinstance(v, (int, float)) and _finite(float(v)) for v in goal):
        raise UserError(f"goal {list(goal)!r}: expected three finite numbers x,y,z")
    point = (float(goal[0]), float(goal[1]), float(goal[2]))
    if not fleet.arena.contains(point):
        lo, hi = fleet.arena.min, fleet.arena.max
        raise UserError(f"goal {list(point)} is outside the arena ({list(lo)} to {list(hi)})")
    return point


def send_order(transport: Transport, fleet: Fleet, target: str, action: str, sender: str,
               goal: tuple[float, float, float] | None, repeat: int = 3, interval_s: float = 0.05) -> None:
    """Put the order ``repeat`` times, ``interval_s`` apart, on the sender's command key (the first at once)."""
    if not 1 <= repeat <= 100:
        raise UserError("--repeat must be between 1 and 100")
    key = keys.command(fleet.name, target, sender)
    for seq in range(repeat):
        if seq:
            time.sleep(interval_s)
        transport.publish(key, wire.Command(target=target, action=cast(Action, action), sender=sender,
                                            t=time.time(), seq=seq,
                                            goal=None if goal is None else wire.vector3(goal)))


def run(args: argparse.Namespace) -> int:
    fleet = load_fleet(args.fleet)
    goal = check_order(fleet, args.target, args.action, parse_goal(args.goal) if args.goal else None)
    sender, identity = sender_and_identity(fleet, args.sender, args.identity or os.environ.get("SCAFFOLD_IDENTITY"))
    if not 1 <= args.repeat <= 100:
        raise UserError("--repeat must be between 1 and 100")
    transport = Transport.open(fleet.zenoh, connect=args.connect, identity=identity)
    try:
        time.sleep(0.3)  # let the robots' subscriptions reach us: the first put may otherwise go nowhere
        send_order(transport, fleet, args.target, args.action, sender, goal, args.repeat)
        time.sleep(0.05)
    finally:
        transport.close()
    print(f"sent {args.action} to {args.target} as {sender}")
    return 0
