"""What the robot's decision logic needs from the world, as two small interfaces.

The robot node takes a :class:`Clock` and a :class:`Bus` from outside, so the
very same logic runs in a real process (wall clock, zenoh via
:class:`~scaffold_agents.runtime.transport.Transport`) and in a faster-than-real-time
evaluation harness (simulated clock, simulated network). A bus hands its
subscribers :class:`Received` messages; this module needs only the wire format
and the key layout.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Protocol

from scaffold_agents.runtime import keys, wire


@dataclass(frozen=True)
class Received:
    """A valid message as a handler sees it."""

    key: str
    parsed: keys.ParsedKey
    message: wire.AnyMessage
    received_at: float  # receiver's Unix time when it reached us (after any impairment)
    source_timestamp: float | None  # zenoh's HLC stamp (Unix s), if any


Handler = Callable[[Received], None]


class Clock(Protocol):
    def now(self) -> float:
        """Unix seconds (the time convention of every message)."""
        ...


class WallClock:
    """This machine's Unix time, as every wire stamp is: machines keep it in step (chrony or PTP)."""

    def now(self) -> float:
        return time.time()


class Bus(Protocol):
    def publish(self, key: str, message: wire.Message) -> None: ...

    def subscribe(self, key_expr: str, handler: Handler, *, expected: type[wire.Message] | None = None,
                  impairment=None, min_interval_s: float = 0.0): ...

    def declare_token(self, key: str): ...

    def watch_liveliness(self, key_expr: str, on_change: Callable[[str, bool], None]) -> None: ...
