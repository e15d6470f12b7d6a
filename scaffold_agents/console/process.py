"""What the console's two commands share as processes: their ports, their stop, the CPU line they end with."""

from __future__ import annotations

import contextlib
import signal
import threading
import time
from collections.abc import Iterator

from scaffold_agents.errors import UserError

HOST = "127.0.0.1"  # the console and the bridge steer and show drones: never reachable from another machine


def check_port(flag: str, port: int) -> None:
    if not 1 <= port <= 65535:
        raise UserError(f"{flag} {port}: a TCP port is 1..65535")


def check_duration(duration_s: float | None) -> None:
    if duration_s is not None and not duration_s > 0:
        raise UserError("--duration must be positive")


@contextlib.contextmanager
def stopped_by_signals() -> Iterator[threading.Event]:
    """An event that SIGINT or SIGTERM sets (what the launcher sends), the previous handlers back after."""
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def wait(stop: threading.Event, duration_s: float | None) -> None:
    """Until ``stop`` is set or ``duration_s`` has passed."""
    deadline = None if duration_s is None else time.monotonic() + duration_s
    while not stop.is_set():
        remaining = None if deadline is None else deadline - time.monotonic()
        if remaining is not None and remaining <= 0:
            return
        stop.wait(0.5 if remaining is None else min(0.5, remaining))


class CpuMeter:
    """This process's CPU time against the wall clock since it was made."""

    def __init__(self) -> None:
        self.wall0, self.cpu0 = time.monotonic(), time.process_time()

    def line(self, name: str) -> str:
        """The line a launch's log keeps of a part's cost (the console's and bridge's CPU budget)."""
        cpu_s, wall_s = time.process_time() - self.cpu0, time.monotonic() - self.wall0
        share = 100.0 * cpu_s / wall_s if wall_s > 0 else 0.0
        return f"scaffold {name}: CPU {cpu_s:.2f} s over {wall_s:.1f} s ({share:.2f} % of one core)"
