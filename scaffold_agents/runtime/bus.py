"""What the robot's decision logic needs from the world, as two small interfaces.

The robot node takes a :class:`Clock` and a :class:`Bus` from outside, so the
very same logic runs in a real process (wall clock, zenoh via
:class:`~scaffold_agents.runtime.transport.Transport`) and in a faster-than-real-time
evaluation harness (simulated clock, simulated network).
"""

from __future__ import annotations

import time
from typing import Callable, Protocol

from scaffold_agents.runtime import wire
from scaffold_agents.runtime.transport import Handler


class Clock(Protocol):
    def now(self) -> float:
        """Unix seconds (the time convention of every message)."""
        ...


class WallClock:
    def now(self) -> float:
        return time.time()


class Bus(Protocol):
    def publish(self, key: str, message: wire.Message) -> None: ...

    def subscribe(self, key_expr: str, handler: Handler, *, expected: type[wire.Message] | None = None,
                  impairment=None, min_interval_s: float = 0.0): ...

    def declare_token(self, key: str): ...

    def watch_liveliness(self, key_expr: str, on_change: Callable[[str, bool], None]) -> None: ...
