"""The console's buttons as operator commands, through the one Command path of ``scaffold command``.

A click arrives as JSON (``{"target": ..., "action": ..., "goal": [x, y] | [x, y, z]}``); anything
malformed is refused with a line that says why and nothing is sent. The checks, the command key
and the sending are :mod:`scaffold_agents.operator.command_cmd`'s own.
"""

from __future__ import annotations

import logging
import threading
from typing import Any

from scaffold_agents.errors import UserError
from scaffold_agents.operator.command_cmd import check_order, send_order
from scaffold_agents.runtime.config import Fleet
from scaffold_agents.runtime.transport import Transport

MAX_FIELD_CHARS = 64
log = logging.getLogger("scaffold.console")


class OrderError(UserError):
    """A click the console will not turn into a command."""


def _goal_of(fleet: Fleet, raw: Any) -> tuple[float, ...] | None:
    """A map click is x, y (flown at the planner's flight height); x, y, z is taken as given."""
    if raw is None:
        return None
    if not isinstance(raw, list) or len(raw) not in (2, 3) or \
            not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in raw):
        raise OrderError(f"goal {str(raw)[:MAX_FIELD_CHARS]!r}: expected [x, y] or [x, y, z] in metres")
    values = tuple(float(v) for v in raw)
    return values if len(values) == 3 else (*values, fleet.planner.flight_height_m)


def _text_field(body: dict, name: str) -> str:
    value = body.get(name)
    if not isinstance(value, str) or not value or len(value) > MAX_FIELD_CHARS:
        raise OrderError(f"{name} must be a non-empty string of at most {MAX_FIELD_CHARS} characters")
    return value


class Orders:
    """Sends the page's orders as ``sender`` over an open transport (the caller owns it)."""

    def __init__(self, transport: Transport, fleet: Fleet, sender: str, repeat: int = 3) -> None:
        self.transport = transport
        self.fleet = fleet
        self.sender = sender
        self.repeat = repeat
        self._lock = threading.Lock()  # one order at a time on the publishers
        self.sent: list[str] = []

    def order(self, body: Any) -> str:
        """Check and send one order; return what was sent, or raise OrderError/UserError saying why not."""
        if not isinstance(body, dict):
            raise OrderError("an order is a JSON object with target, action and (for goto) goal")
        unknown = set(body) - {"target", "action", "goal"}
        if unknown:
            raise OrderError(f"unknown field(s) {sorted(unknown)[:5]}")
        target, action = _text_field(body, "target"), _text_field(body, "action")
        goal = check_order(self.fleet, target, action, _goal_of(self.fleet, body.get("goal")))
        with self._lock:
            send_order(self.transport, self.fleet, target, action, self.sender, goal, self.repeat)
        text = f"{action} to {target}" + (f" at {[round(v, 2) for v in goal]}" if goal else "")
        self.sent.append(text)
        log.info("sent %s as %s", text, self.sender)  # the operator's audit trail, in the console's log
        return text
