"""What this machine gives a periodic thread, measured beside a real-time test.

A shared virtual machine is not a quiet one: on this project's CI host the
hypervisor has taken 25-30 % of the CPU (``steal`` in /proc/stat) while a
launch ran, and a probe thread at the top real-time priority, doing nothing
but sleeping 10 ms at a time, then woke up to 19 ms late. No design of ours
can beat that. So a test that judges a loop's timing runs this probe beside
it, at the loop's own priority and period, and judges the loop against what
the probe got: the loop may be late only by what the machine made everyone
at its priority late, plus its own budget.

``python -m tests.punctuality --period S [--priority P]`` prints ``ticking``,
ticks until its standard input closes (or ``--max-s``), then prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
import os
import select
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
WINDOW = 1000  # periods per p99, as the robot's own PeriodStats
WINDOW_STEP = 100


@dataclass(frozen=True)
class Punctuality:
    """What the probe got: its tick periods and wake-up lateness, and the host's steal share."""

    nominal_ms: float
    period_p99_ms_max: float  # the worst p99 over sliding 1000-tick windows (as a robot reports it)
    late_p99_ms: float
    late_max_ms: float
    steal_share: float  # of all CPU time on the machine while the probe ran
    ticks: int
    realtime: bool

    @property
    def excess_ms(self) -> float:
        """How much later than nominal the machine made a punctual thread's p99 period."""
        return max(0.0, self.period_p99_ms_max - self.nominal_ms)

    @property
    def disturbed(self) -> bool:
        """The machine itself was late by more than a loop's own 2 ms budget."""
        return self.excess_ms > 2.0


class PunctualityProbe:
    """Runs the probe in its own process while the ``with`` block runs."""

    def __init__(self, period_s: float, priority: int | None = None, max_s: float = 600.0) -> None:
        self.period_s = period_s
        self.priority = priority
        self.max_s = max_s
        self.result: Punctuality | None = None

    def __enter__(self) -> "PunctualityProbe":
        args = [sys.executable, "-m", "tests.punctuality", "--period", str(self.period_s), "--max-s", str(self.max_s)]
        if self.priority is not None:
            args += ["--priority", str(self.priority)]
        self._proc = subprocess.Popen(args, cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        # Wait until it ticks: its own start (an interpreter, numpy) must not load the machine
        # inside the block it measures. Bounded: 60 s, or the probe's exit if it fails.
        ready, _, _ = select.select([self._proc.stdout], [], [], 60.0)
        if not ready or self._proc.stdout.readline().strip() != "ticking":
            self._proc.kill()
            self._proc.wait(timeout=5)
            raise RuntimeError("the punctuality probe did not start")
        return self

    def __exit__(self, *exc) -> None:
        try:
            out, _ = self._proc.communicate(input="", timeout=30)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait(timeout=5)
            raise
        fields = json.loads(out.strip().splitlines()[-1])
        self.result = Punctuality(**fields)


def _cpu_times() -> list[int]:
    with open("/proc/stat") as f:
        return [int(v) for v in f.readline().split()[1:]]


def _steal_share(before: list[int], after: list[int]) -> float:
    delta = [b - a for a, b in zip(before, after)]
    total = sum(delta[:8])
    return delta[7] / total if total > 0 else 0.0


def _windowed_p99_max(periods_ms: np.ndarray) -> float:
    if len(periods_ms) <= WINDOW:
        return float(np.percentile(periods_ms, 99)) if len(periods_ms) else 0.0
    starts = range(0, len(periods_ms) - WINDOW + 1, WINDOW_STEP)
    return max(float(np.percentile(periods_ms[s:s + WINDOW], 99)) for s in starts)


def _tick(period_s: float, stop: threading.Event, max_s: float) -> tuple[list[float], list[float]]:
    starts, lateness = [], []
    next_tick = time.monotonic()
    end = next_tick + max_s
    while not stop.is_set() and next_tick < end:
        next_tick += period_s
        delay = next_tick - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        now = time.monotonic()
        starts.append(now)
        lateness.append(now - next_tick)
        if now > next_tick + period_s:
            next_tick = now  # an overrun is not made up (as the robot's loops)
    return starts, lateness


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--period", type=float, required=True)
    parser.add_argument("--priority", type=int)
    parser.add_argument("--max-s", type=float, default=600.0)
    args = parser.parse_args()
    realtime = False
    if args.priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.priority))
            realtime = True
        except (PermissionError, OSError):
            pass
    stop = threading.Event()
    threading.Thread(target=lambda: (sys.stdin.read(), stop.set()), daemon=True).start()
    print("ticking", flush=True)
    before = _cpu_times()
    starts, lateness = _tick(args.period, stop, args.max_s)
    after = _cpu_times()
    periods_ms = np.diff(np.array(starts)) * 1e3
    late_ms = np.array(lateness or [0.0]) * 1e3
    print(json.dumps({
        "nominal_ms": args.period * 1e3,
        "period_p99_ms_max": _windowed_p99_max(periods_ms),
        "late_p99_ms": float(np.percentile(late_ms, 99)),
        "late_max_ms": float(late_ms.max()),
        "steal_share": _steal_share(before, after),
        "ticks": len(starts),
        "realtime": realtime,
    }), flush=True)


if __name__ == "__main__":
    main()
