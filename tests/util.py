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
