"""Shared test helpers: free ports, fleet files built in code, process cleanup."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def spawn():
    """Start OS processes that are killed (by PID, with their group) when the test ends."""
    children: list[subprocess.Popen] = []

    def start(args: list[str], **kwargs) -> subprocess.Popen:
        kwargs.setdefault("start_new_session", True)
        proc = subprocess.Popen(args, **kwargs)
        children.append(proc)
        return proc

    yield start
    for proc in children:
        if proc.poll() is None:
            try:
                os.killpg(proc.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
    for proc in children:
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait(timeout=5)


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory, monkeypatch):
    # FaSTrack tables are expensive: share one cache per test session, never the user's.
    cache = tmp_path_factory.getbasetemp() / "scaffold-cache"
    monkeypatch.setenv("SCAFFOLD_CACHE_DIR", str(cache))


PYTHON = sys.executable
