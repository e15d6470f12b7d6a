"""Small helpers shared by tests: collecting what a handler receives, and bounded waits."""

from __future__ import annotations

import threading
import time


def wait_for(predicate, timeout=10.0, period=0.01) -> bool:
    """Poll ``predicate`` until it holds or ``timeout`` seconds pass; return its last value."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(period)
    return predicate()


class Inbox:
    """Collects what a handler receives, thread-safely."""

    def __init__(self):
        self.items = []
        self.lock = threading.Lock()

    def __call__(self, item):
        with self.lock:
            self.items.append(item)

    def snapshot(self):
        with self.lock:
            return list(self.items)

    def __len__(self):
        with self.lock:
            return len(self.items)


def wait_for_line(stream, text: str, max_lines: int = 20) -> str:
    """Read lines from a child's stream until one contains ``text`` (warnings may come first)."""
    seen = []
    for _ in range(max_lines):
        line = stream.readline()
        if not line:
            break
        seen.append(line)
        if text in line:
            return line
    raise AssertionError(f"no line with {text!r} among {seen!r}")
