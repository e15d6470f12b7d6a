"""Shared test helpers: free ports, fleet files built in code, process cleanup; the unit tier's guard."""

from __future__ import annotations

import multiprocessing.process
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import zenoh

ROOT = Path(__file__).resolve().parents[1]

# -- the tiers -------------------------------------------------------------------------------
# A test that starts an OS process (a subprocess, a multiprocessing worker) or opens a zenoh
# session must be marked `process` (markers in pyproject.toml); `make test-fast` runs the rest
# but for those marked `slow` (-m "not process and not slow"). The guard below fails an unmarked
# test that does either, in every run, so the unit tier stays what it says (it found the marked
# ones: SCAFFOLD_PROCESS_TESTS=FILE records such tests in FILE instead of failing them).
_current: list[pytest.Item] = []
_recorded: set[str] = set()


def _check_tier(what: str) -> None:
    if not _current or _current[-1].get_closest_marker("process") is not None:
        return
    item = _current[-1]
    record = os.environ.get("SCAFFOLD_PROCESS_TESTS")
    if record:
        if item.nodeid not in _recorded:
            _recorded.add(item.nodeid)
            with open(record, "a") as out:
                out.write(f"{item.nodeid}\t{what}\n")
        return
    raise RuntimeError(f"{item.nodeid} {what} but is not marked `process` (see tests/conftest.py)")


def _guarded(original, what: str):
    def call(*args, **kwargs):
        _check_tier(what)
        return original(*args, **kwargs)

    return call


def pytest_configure(config: pytest.Config) -> None:
    subprocess.Popen.__init__ = _guarded(subprocess.Popen.__init__, "starts an OS process")  # type: ignore[method-assign]
    multiprocessing.process.BaseProcess.start = _guarded(  # type: ignore[method-assign]
        multiprocessing.process.BaseProcess.start, "starts a multiprocessing worker")
    zenoh.open = _guarded(zenoh.open, "opens a zenoh session")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None):
    _current.append(item)
    try:
        yield
    finally:
        _current.pop()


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
